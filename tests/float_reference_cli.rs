//! `qforge simulate --float` and `qforge inspect` reproduce the independent references
//! under ../shared/spec/examples/ref on every shared example.

mod common;
use common::*;
use serde_json::Value;

#[test]
fn project_examples_equal_the_shared_ones() {
    for name in example_names() {
        let ours =
            std::fs::read_to_string(root().join("examples").join(format!("{name}.toml"))).unwrap();
        let shared =
            std::fs::read_to_string(shared_examples().join(format!("{name}.toml"))).unwrap();
        assert_eq!(
            ours, shared,
            "examples/{name}.toml differs from the shared copy"
        );
    }
}

#[test]
fn simulate_float_matches_references() {
    let dir = tempdir();
    let mut worst = 0.0f64;
    for name in example_names() {
        let spec = root().join("examples").join(format!("{name}.toml"));
        for stim in ["step", "chirp", "noise", "sine"] {
            let input = shared_examples()
                .join("ref")
                .join(&name)
                .join(format!("{stim}.in.csv"));
            let want = shared_examples()
                .join("ref")
                .join(&name)
                .join(format!("{stim}.out.csv"));
            let out = dir.path().join(format!("{name}_{stim}.csv"));
            simulate(&spec, &["--float"], &input, &out, &format!("{name}/{stim}"));
            let (h1, got) = read_csv(&out);
            let (h2, exp) = read_csv(&want);
            assert_eq!(h1, h2, "{name}/{stim} header");
            assert_eq!(got.len(), exp.len(), "{name}/{stim} rows");
            let cols = h2.len();
            for c in 0..cols {
                let peak = exp
                    .iter()
                    .map(|r| r[c].abs())
                    .fold(0.0, f64::max)
                    .max(f64::MIN_POSITIVE);
                let err = got
                    .iter()
                    .zip(&exp)
                    .map(|(g, e)| (g[c] - e[c]).abs())
                    .fold(0.0, f64::max);
                let rel = err / peak;
                worst = worst.max(rel);
                assert!(
                    rel <= 1e-9,
                    "{name}/{stim} column {c}: max error {err:e} = {rel:e} of the peak {peak:e}"
                );
            }
        }
    }
    eprintln!("worst relative error over all examples and stimuli: {worst:e}");
}

fn close(got: f64, want: f64, tol: f64) -> bool {
    (got - want).abs() <= tol * want.abs().max(1e-300) || (got - want).abs() <= 1e-300
}

fn mat(v: &Value) -> Vec<Vec<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

#[test]
fn inspect_json_matches_meta() {
    for name in example_names() {
        let spec = root().join("examples").join(format!("{name}.toml"));
        let o = qforge(&["inspect", spec.to_str().unwrap(), "--json"]);
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let got: Value = serde_json::from_slice(&o.stdout).unwrap();
        let meta: Value = serde_json::from_str(
            &std::fs::read_to_string(shared_examples().join("ref").join(&name).join("meta.json"))
                .unwrap(),
        )
        .unwrap();
        // Discrete matrices, where the spec fixes the realization (state space and Kalman;
        // a transfer function's state space is a choice, compared by its invariants below).
        let fixed = ["state_space", "kalman"].contains(&meta["filter_type"].as_str().unwrap());
        for key in ["a", "b", "c", "d"].into_iter().filter(|_| fixed) {
            let g = mat(&got[key]);
            let w = mat(&meta["discrete"][key]);
            assert_eq!(
                (g.len(), g[0].len()),
                (w.len(), w[0].len()),
                "{name}.{key} shape"
            );
            let scale = w.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
            for (gr, wr) in g.iter().zip(&w) {
                for (gv, wv) in gr.iter().zip(wr) {
                    // Row-relative for badly scaled systems (stm32_kalman6 spans 1e-33..1e27).
                    let tol = 1e-9 * wv.abs().max(scale * 1e-30);
                    assert!(
                        (gv - wv).abs() <= tol.max(1e-9 * wv.abs()),
                        "{name}.{key}: {gv} vs {wv}"
                    );
                }
            }
        }
        let r = got["max_pole_radius"].as_f64().unwrap();
        assert!(
            close(r, meta["max_pole_radius"].as_f64().unwrap(), 1e-6),
            "{name} radius {r}"
        );
        for key in ["dc_gain", "h2_norm", "l1_norm"] {
            let g = mat(&got[key]);
            let w = mat(&meta[key]);
            // An entry that is zero up to rounding (complementary_1k's DC gain from the
            // high-passed input) is compared against the matrix's scale instead.
            let scale = w.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
            for (gr, wr) in g.iter().zip(&w) {
                for (gv, wv) in gr.iter().zip(wr) {
                    assert!(
                        close(*gv, *wv, 1e-6) || (gv - wv).abs() <= 1e-12 * scale,
                        "{name}.{key}: {gv} vs {wv}"
                    );
                }
            }
        }
        // Poles as multisets: greedy nearest matching, 1e-6 relative to the pole radius.
        let mut want: Vec<[f64; 2]> = meta["poles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
            .collect();
        let gotp: Vec<[f64; 2]> = got["poles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
            .collect();
        assert_eq!(gotp.len(), want.len(), "{name} pole count");
        for p in gotp {
            let (i, d) = want
                .iter()
                .enumerate()
                .map(|(i, w)| (i, (p[0] - w[0]).hypot(p[1] - w[1])))
                .min_by(|a, b| a.1.partial_cmp(&b.1).unwrap())
                .unwrap();
            let mag = want[i][0].hypot(want[i][1]).max(1e-12);
            assert!(
                d <= 1e-6 * mag,
                "{name}: pole {p:?} has no match within 1e-6 (nearest {:?}, distance {d:e})",
                want[i]
            );
            want.remove(i);
        }
    }
}

/// The issue-11 numerics cases (gen/tests/data/numerics, references from mpmath at 60
/// digits): `inspect --json` norms within 1e-6, poles as the references (FIR exactly 0),
/// `simulate --float` within 1e-9 of the output peak.
#[test]
fn numerics_cases_inspect_and_simulate_match_mpmath() {
    let data = root().join("gen/tests/data/numerics");
    let mut names: Vec<String> = std::fs::read_dir(&data)
        .unwrap()
        .filter_map(|e| {
            let n = e.unwrap().file_name().into_string().unwrap();
            n.strip_suffix(".ref.json").map(str::to_string)
        })
        .collect();
    names.sort();
    assert!(names.len() >= 13);
    let dir = tempdir();
    for name in names {
        let spec = data.join(format!("{name}.toml"));
        let r: Value = serde_json::from_str(
            &std::fs::read_to_string(data.join(format!("{name}.ref.json"))).unwrap(),
        )
        .unwrap();
        let o = qforge(&["inspect", spec.to_str().unwrap(), "--json"]);
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let got: Value = serde_json::from_slice(&o.stdout).unwrap();
        for key in ["h2_norm", "l1_norm"] {
            let g = got[key][0][0].as_f64().unwrap();
            let w = r[key].as_f64().unwrap();
            assert!(close(g, w, 1e-6), "{name}.{key}: {g} vs {w}");
        }
        let dc = got["dc_gain"][0][0].as_f64().unwrap();
        let wdc = r["dc_gain"].as_f64().unwrap();
        assert!(
            (dc - wdc).abs() <= 1e-9 * wdc.abs().max(r["l1_norm"].as_f64().unwrap()),
            "{name} DC {dc} vs {wdc}"
        );
        let radius = got["max_pole_radius"].as_f64().unwrap();
        let wr = r["max_pole_radius"].as_f64().unwrap();
        if name.starts_with("fir") {
            assert_eq!(radius, 0.0, "{name}");
            assert_eq!(got["poles_source"], "structure");
            assert!(got["poles"]
                .as_array()
                .unwrap()
                .iter()
                .all(|p| p[0] == 0.0 && p[1] == 0.0));
        } else if name != "triple_tf" {
            // 1 - r to 1e-9 relative: the notch's 1.05e-6 margin is exact to 1e-15.
            assert!(
                (radius - wr).abs() <= 1e-15 + 1e-9 * (1.0 - wr),
                "{name} radius {radius} vs {wr}"
            );
        }
        for stim in ["step", "noise"] {
            let input = data.join(format!("{name}.{stim}.in.csv"));
            let out = dir.path().join(format!("{name}_{stim}.csv"));
            simulate(&spec, &["--float"], &input, &out, &name);
            let (_, g) = read_csv(&out);
            let (_, w) = read_csv(&data.join(format!("{name}.{stim}.out.csv")));
            let peak = w.iter().map(|r| r[0].abs()).fold(0.0, f64::max);
            let err = g
                .iter()
                .zip(&w)
                .map(|(a, b)| (a[0] - b[0]).abs())
                .fold(0.0, f64::max);
            assert!(
                err <= 1e-9 * peak,
                "{name}/{stim}: {:e} of the peak",
                err / peak
            );
        }
    }
}

/// Designs of the issue-11 cases measured against the mpmath reference, not qforge's own:
/// the bit-true output (`qforge simulate DIR`) on the references' full-range noise stays
/// within the analytic `bound_max` at every sample and its RMS within the budget (10 %
/// allowance for a 3000-sample estimate). Before the fix, the Bessel ZOH design was
/// "verified" at ~90x its RMS budget against the true filter, and the notch could not be
/// designed at all.
#[test]
fn numerics_designs_meet_the_budget_against_mpmath() {
    let data = root().join("gen/tests/data/numerics");
    let dir = tempdir();
    for name in [
        "bessel4_zpk_zoh",
        "ellip8_tf",
        "notch10_tf",
        "repeated_zpk",
        "fir31_tf",
    ] {
        let spec = data.join(format!("{name}.toml"));
        let out = dir.path().join(name);
        let o = design_into(&spec, &out, &["--quiet"]);
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let report: Value = read_json(&out.join("report.json"));
        let budget = report["error"]["budget_rms"].as_f64().unwrap();
        let bound = report["error"]["bound_max"][0].as_f64().unwrap();
        let sim = dir.path().join(format!("{name}.bit_true.csv"));
        let input = data.join(format!("{name}.noise.in.csv"));
        simulate(&out, &[], &input, &sim, name);
        let (_, got) = read_csv(&sim);
        let (_, want) = read_csv(&data.join(format!("{name}.noise.out.csv")));
        let e: Vec<f64> = got.iter().zip(&want).map(|(g, w)| g[0] - w[0]).collect();
        let rms = (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
        let max = e.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        eprintln!(
            "{name}: {} {} DSP, RMS {rms:.3e} (budget {budget:.3e}), max {max:.3e} (bound {bound:.3e})",
            report["realization"], report["cost"]["dsp_blocks"]
        );
        assert!(
            rms <= 1.1 * budget,
            "{name}: RMS {rms:e} against the true filter, budget {budget:e}"
        );
        assert!(
            max <= bound,
            "{name}: error {max:e} above bound_max {bound:e}"
        );
    }
}
