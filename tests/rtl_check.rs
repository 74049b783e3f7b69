//! Checks of a user's own RTL (`qforge verify DIR --rtl FILE... [--top NAME]`), raw vectors
//! of any stimulus and length (`qforge vectors`), relative and absolute paths for every
//! command that takes one, and missing tools told apart from failing ones (issue 16 items
//! 3 and 4).

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs qforge in `cwd` with `env` set (`PATH` replaced when given).
fn qforge_in(cwd: &Path, args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_qforge"));
    c.args(args).current_dir(cwd);
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("run qforge")
}

fn text(o: &Output) -> String {
    format!(
        "exit {:?}\n{}{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A scratch folder under target/tmp (so a path relative to it is short and real).
fn scratch() -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix("rtlcheck-")
        .tempdir_in(env!("CARGO_TARGET_TMPDIR"))
        .unwrap()
}

/// The one-state low-pass of tests/data (designs in well under a second).
fn lp1() -> PathBuf {
    root().join("tests/data/synth_lp1.toml")
}

/// The Verilog with one coefficient's raw code changed (its last bit flipped): the first
/// `localparam signed [<msb>:0]` with a literal width (the rounding constants' widths are
/// named, `[W_ACC_<sum>-1:0]`).
fn edit_one_coefficient(v: &str) -> String {
    let mut done = false;
    let lines: Vec<String> = v
        .lines()
        .map(|l| {
            let literal_width = l
                .trim_start()
                .strip_prefix("localparam signed [")
                .is_some_and(|r| r.starts_with(|c: char| c.is_ascii_digit()));
            if done || !literal_width {
                return l.to_string();
            }
            let (code, rest) = l.split_once(';').unwrap();
            let (lhs, lit) = code.rsplit_once('\'').unwrap();
            let (radix, digits) = lit.split_at(2);
            let r = if radix == "sd" { 10 } else { 16 };
            assert!(radix == "sd" || radix == "sh", "{l}");
            let v = i128::from_str_radix(digits, r).unwrap() ^ 1;
            let digits = if r == 10 {
                v.to_string()
            } else {
                format!("{v:0w$x}", w = digits.len())
            };
            done = true;
            format!("{lhs}'{radix}{digits};{rest}")
        })
        .collect();
    assert!(done, "no coefficient localparam in the Verilog");
    lines.join("\n") + "\n"
}

#[test]
fn verify_rtl_passes_the_generated_module_and_names_the_first_mismatch_of_an_edited_one() {
    let d = design_example("compensator_g4", &[]);
    let work = scratch();
    let v = d.read("hdl/compensator_g4.v");
    std::fs::write(work.path().join("same.v"), &v).unwrap();
    let edited = edit_one_coefficient(&v);
    assert_ne!(edited, v);
    std::fs::write(work.path().join("edited.v"), &edited).unwrap();
    // Relative paths from the scratch folder (the design folder relative to it).
    let rel_dir = pathdiff(&d.dir, work.path());
    let o = qforge_in(work.path(), &["verify", &rel_dir, "--rtl", "same.v"], &[]);
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let runs = 2 * stimuli(&d.dir).len();
    assert_eq!(
        out.lines().filter(|l| l.starts_with("PASS icarus")).count(),
        runs,
        "{out}"
    );
    assert!(out.contains("on every sample"), "{out}");

    // The edited copy, absolute paths: exit 1, the first differing sample named.
    let o = qforge(&[
        "verify",
        d.arg(),
        "--rtl",
        work.path().join("edited.v").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    let at = err
        .split_once("first at sample ")
        .unwrap_or_else(|| panic!("{err}"))
        .1;
    // "<k>, port <p>: expected <e>, got <g>" -- and <e> is the model's code there.
    let (k, rest) = at.split_once(", port ").unwrap();
    let (port, rest) = rest.split_once(": expected ").unwrap();
    let (e, rest) = rest.split_once(", got ").unwrap();
    let g: i64 = rest.split_whitespace().next().unwrap().parse().unwrap();
    let (k, e): (usize, i64) = (k.parse().unwrap(), e.parse().unwrap());
    assert_ne!(e, g);
    let stim = err
        .split_once("(icarus, ")
        .unwrap()
        .1
        .split('/')
        .next()
        .unwrap();
    let (h, rows) = read_csv(&d.dir.join("vectors").join(format!("{stim}.out.csv")));
    let j = h.iter().position(|n| n == port).unwrap();
    assert_eq!(rows[k][j] as i64, e, "{err}");
    // Every run before it in the printed order passed; the named one is the first FAIL.
    let stdout = String::from_utf8_lossy(&o.stdout);
    let first_fail = stdout.lines().find(|l| l.starts_with("FAIL")).unwrap();
    assert!(
        first_fail.contains(&format!("sample {k}, port {port}: expected {e}, got {g}")),
        "{first_fail}\n{err}"
    );
}

/// The user's module is the AXI4-Stream wrapper (told by its ports): it runs in the AXI
/// bench under random `tvalid`/`tready` on every vector; the unedited wrapper and core pass,
/// a core with one coefficient changed exits 1 naming the first differing sample, the output
/// port decoded from `m_axis_tdata`'s lanes, the model's code and the module's.
#[test]
fn verify_rtl_drives_an_axi_stream_wrapper_through_the_axi_bench() {
    let name = "compensator_g4";
    let d = design_example(name, &[]);
    let work = scratch();
    let v = d.read(&format!("hdl/{name}.v"));
    let w = work.path();
    std::fs::write(w.join("core.v"), &v).unwrap();
    std::fs::write(w.join("edited.v"), edit_one_coefficient(&v)).unwrap();
    std::fs::write(w.join("axis.v"), d.read(&format!("hdl/{name}_axis.v"))).unwrap();
    let top = format!("{name}_axis");
    let rel_dir = pathdiff(&d.dir, w);
    let o = qforge_in(
        w,
        &[
            "verify", &rel_dir, "--rtl", "core.v", "axis.v", "--top", &top,
        ],
        &[],
    );
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        out.lines()
            .filter(|l| l.starts_with("PASS icarus") && l.contains("/axis"))
            .count(),
        stimuli(&d.dir).len(),
        "{out}"
    );
    let o = qforge_in(
        w,
        &[
            "verify", &rel_dir, "--rtl", "edited.v", "axis.v", "--top", &top,
        ],
        &[],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    let at = err
        .split_once("first at sample ")
        .unwrap_or_else(|| panic!("{err}"))
        .1;
    let (k, rest) = at.split_once(", port ").unwrap();
    let (port, rest) = rest.split_once(": expected ").unwrap();
    let (e, rest) = rest.split_once(", got ").unwrap();
    let g: i64 = rest.split_whitespace().next().unwrap().parse().unwrap();
    let (k, e): (usize, i64) = (k.parse().unwrap(), e.parse().unwrap());
    assert_ne!(e, g);
    let stim = err
        .split_once("(icarus, ")
        .unwrap()
        .1
        .split('/')
        .next()
        .unwrap();
    let (h, rows) = read_csv(&d.dir.join("vectors").join(format!("{stim}.out.csv")));
    let j = h.iter().position(|n| n == port).unwrap();
    assert_eq!(rows[k][j] as i64, e, "{err}");
    // Every sample before k matched in that stimulus: the core bench (the other path of
    // --rtl) names the same first sample on the same edit.
    let o = qforge_in(w, &["verify", &rel_dir, "--rtl", "edited.v"], &[]);
    let core_err = String::from_utf8_lossy(&o.stderr);
    assert!(
        core_err.contains(&format!(
            "first at sample {k}, port {port}: expected {e}, got {g}"
        )),
        "AXI: {err}\ncore: {core_err}"
    );
}

#[test]
fn verify_rtl_with_another_top_name_on_verilator_and_bad_rtl_as_failed_not_missing() {
    let d = design_example("compensator_g4", &[]);
    let work = scratch();
    let v = d
        .read("hdl/compensator_g4.v")
        .replace("module compensator_g4", "module my_filter");
    std::fs::write(work.path().join("mine.v"), v).unwrap();
    let mine = work.path().join("mine.v");
    let o = qforge(&[
        "verify",
        d.rel_arg(),
        "--rtl",
        mine.to_str().unwrap(),
        "--top",
        "my_filter",
        "--simulator",
        "verilator",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("PASS verilator"),
        "{}",
        text(&o)
    );
    // Without --top the bench finds no module `compensator_g4`: the tool failed (exit 1,
    // its own message), it is not missing.
    let o = qforge(&["verify", d.arg(), "--rtl", mine.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("iverilog failed"), "{err}");
    assert!(!err.contains("not found on PATH"), "{err}");
    // A file that is not there: bad input (exit 2), named.
    let o = qforge(&["verify", d.arg(), "--rtl", "no/such.v"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no/such.v"));
}

#[test]
fn a_missing_tool_is_reported_as_missing() {
    let d = design_example("compensator_g4", &[]);
    let empty = scratch();
    let path = empty.path().to_str().unwrap();
    let v = d.dir.join("hdl/compensator_g4.v");
    for args in [
        vec!["verify", d.arg()],
        vec!["verify", d.arg(), "--rtl", v.to_str().unwrap()],
        vec!["synth", d.arg(), "--device", "xilinx7"],
    ] {
        let o = qforge_in(&root(), &args, &[("PATH", path)]);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("not found on PATH"), "{args:?}: {err}");
        assert!(err.contains("apt-get install"), "{args:?}: {err}");
    }
}

/// `path` relative to `base` (both absolute), with `..` where needed.
fn pathdiff(path: &Path, base: &Path) -> String {
    let p: Vec<_> = path.components().collect();
    let b: Vec<_> = base.components().collect();
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut r = PathBuf::new();
    for _ in common..b.len() {
        r.push("..");
    }
    for c in &p[common..] {
        r.push(c);
    }
    r.to_str().unwrap().to_string()
}

#[test]
fn design_simulate_vectors_and_synth_take_relative_and_absolute_paths() {
    let work = scratch();
    let w = work.path();
    std::fs::create_dir_all(w.join("specs")).unwrap();
    std::fs::copy(lp1(), w.join("specs/lp1.toml")).unwrap();
    // Relative: spec, output folder, CSVs, all from the scratch folder.
    let o = qforge_in(
        w,
        &["design", "specs/lp1.toml", "--out", "out/rel", "--quiet"],
        &[],
    );
    assert!(o.status.success(), "{}", text(&o));
    // Absolute, from another working directory.
    let abs = w.join("out/abs");
    let o = qforge_in(
        &root(),
        &[
            "design",
            w.join("specs/lp1.toml").to_str().unwrap(),
            "--out",
            abs.to_str().unwrap(),
            "--quiet",
        ],
        &[],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(
        std::fs::read(w.join("out/rel/design.json")).unwrap(),
        std::fs::read(abs.join("design.json")).unwrap()
    );
    // simulate, relative and absolute: the same output.
    let o = qforge_in(
        w,
        &[
            "simulate",
            "out/rel",
            "--raw",
            "--input",
            "out/rel/vectors/noise.in.csv",
            "--output",
            "sim_rel.csv",
        ],
        &[],
    );
    assert!(o.status.success(), "{}", text(&o));
    let sim_abs = w.join("sim_abs.csv");
    let o = qforge(&[
        "simulate",
        abs.to_str().unwrap(),
        "--raw",
        "--input",
        abs.join("vectors/noise.in.csv").to_str().unwrap(),
        "--output",
        sim_abs.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let rel_out = std::fs::read(w.join("sim_rel.csv")).unwrap();
    assert_eq!(rel_out, std::fs::read(&sim_abs).unwrap());
    assert_eq!(
        rel_out,
        std::fs::read(abs.join("vectors/noise.out.csv")).unwrap()
    );
    // --float with a relative spec.
    let o = qforge_in(
        w,
        &[
            "simulate",
            "specs/lp1.toml",
            "--float",
            "--raw",
            "--input",
            "out/rel/vectors/noise.in.csv",
            "--output",
            "float.csv",
        ],
        &[],
    );
    assert!(o.status.success(), "{}", text(&o));
    // vectors and verify --rtl with relative folders.
    let o = qforge_in(
        w,
        &[
            "vectors",
            "out/rel",
            "--stimulus",
            "chirp",
            "--samples",
            "300",
            "--out",
            "v",
        ],
        &[],
    );
    assert!(o.status.success(), "{}", text(&o));
    let o = qforge_in(
        w,
        &[
            "verify",
            "out/rel",
            "--rtl",
            "out/rel/hdl/synth_lp1.v",
            "--vectors",
            "v",
        ],
        &[],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("PASS icarus           chirp/gaps"));
    // synth (Yosys' Xilinx 7 mapping only: seconds) with a relative folder.
    let o = qforge_in(w, &["synth", "out/rel", "--device", "xilinx7"], &[]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(w.join("out/rel/hdl/synth_lp1.sdc").is_file());
}

/// A first-order low-pass with its pole at `pole` (time constant `-1 / ln pole` samples).
fn slow_lp(w: &Path, pole: f64) -> PathBuf {
    let spec = format!(
        "version = 1\nname = \"slow_lp\"\nsample_rate_hz = 1e6\n\n[[input]]\nname = \"u\"\nformat = \"s16.15\"\n\n[[output]]\nname = \"y\"\nformat = \"s18.15\"\n\n[filter]\ntype = \"state_space\"\na = [[{pole}]]\nb = [[{}]]\nc = [[1.0]]\n\n[budget]\noutput_error_rms = 1e-4\n",
        1.0 - pole
    );
    let p = w.join("slow_lp.toml");
    std::fs::write(&p, spec).unwrap();
    p
}

#[test]
fn vectors_of_any_stimulus_and_length_and_defaults_that_cover_the_time_constant() {
    let work = scratch();
    let w = work.path();
    let spec = slow_lp(w, 0.999);
    let dir = w.join("slow");
    let o = qforge(&[
        "design",
        spec.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    // `qforge vectors` default: 5 time constants of the quantized pole (the float one's
    // is 999.5 samples), as it says.
    let vd = w.join("v");
    let o = qforge(&[
        "vectors",
        dir.to_str().unwrap(),
        "--stimulus",
        "step",
        "--out",
        vd.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    let tau: f64 = err
        .split_once("time constants (")
        .and_then(|(_, r)| r.split_once(" samples)"))
        .unwrap_or_else(|| panic!("{err}"))
        .0
        .parse()
        .unwrap();
    assert!((tau - 999.5).abs() < 10.0, "{err}");
    let (h, rows) = read_csv(&vd.join("step.in.csv"));
    assert_eq!(h, ["u"]);
    assert!(
        (rows.len() as f64 - 5.0 * tau).abs() <= 1.0,
        "{} {err}",
        rows.len()
    );
    // The folder's step vector holds each level for 3 time constants.
    let (_, step) = read_csv(&dir.join("vectors/step.in.csv"));
    let hold = (step.len() - 8) as f64 / 2.0;
    assert!((hold - 3.0 * tau).abs() <= 1.0, "{hold} {tau}");
    // The expected outputs are the model's: qforge simulate --raw on the same inputs.
    for stim in ["noise", "chirp", "sine", "step"] {
        let o = qforge(&[
            "vectors",
            dir.to_str().unwrap(),
            "--stimulus",
            stim,
            "--samples",
            "3000",
            "--out",
            vd.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{stim}: {}", text(&o));
        let (_, rows) = read_csv(&vd.join(format!("{stim}.in.csv")));
        assert_eq!(rows.len(), 3000, "{stim}");
        let sim = w.join(format!("{stim}.sim.csv"));
        simulate(
            &dir,
            &["--raw"],
            &vd.join(format!("{stim}.in.csv")),
            &sim,
            stim,
        );
        assert_eq!(
            std::fs::read(&sim).unwrap(),
            std::fs::read(vd.join(format!("{stim}.out.csv"))).unwrap(),
            "{stim}"
        );
    }
    // A CSV of real inputs as the stimulus; the worst cases.
    let mine = w.join("mine.csv");
    std::fs::write(&mine, "u\n0.5\n-0.25\n0.999\n1.5\n").unwrap();
    let o = qforge(&[
        "vectors",
        dir.to_str().unwrap(),
        "--stimulus",
        mine.to_str().unwrap(),
        "--out",
        vd.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let (_, rows) = read_csv(&vd.join("mine.in.csv"));
    let codes: Vec<i64> = rows.iter().map(|r| r[0] as i64).collect();
    assert_eq!(codes, [16384, -8192, 32735, 32767]);
    let o = qforge(&[
        "vectors",
        dir.to_str().unwrap(),
        "--stimulus",
        "worst",
        "--out",
        vd.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(vd.join("worst_out0_neg.out.csv").is_file());
    // All of them through the generated module on Icarus.
    let o = qforge(&[
        "verify",
        dir.to_str().unwrap(),
        "--rtl",
        dir.join("hdl/slow_lp.v").to_str().unwrap(),
        "--vectors",
        vd.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    // Bad input: zero samples, a folder that is not a design.
    let o = qforge(&[
        "vectors",
        dir.to_str().unwrap(),
        "--samples",
        "0",
        "--out",
        "x",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let o = qforge(&["vectors", w.to_str().unwrap(), "--out", "x"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
}
