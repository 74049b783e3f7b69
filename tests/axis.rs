//! The AXI4-Stream wrappers (`hdl/<name>_axis.{v,vhd}`) of every shared example, parallel
//! and folded, under random `tvalid`/`tready` on both sides: their self-checking benches
//! (`hdl/tb_<name>_axis.{v,vhd}`) compare every `m_axis` transfer with the design folder's
//! expected vectors (`==` on every bit) and end with PASS (exit 0) or FAIL (nonzero). Icarus
//! and GHDL run the benches; Verilator `-Wall` lints the Verilog wrapper; Yosys synthesizes
//! one. A corrupted expected vector must make both benches fail. The design folders come
//! from the shared cache of `tests/common`, so this tier only simulates.

mod common;
use common::*;
use std::path::Path;
use std::process::Command;

/// The list files of the benches: `<in> <expected> <mode>` lines (modes: 0 full rate,
/// 1 random both sides, 2 heavy backpressure). CI: a subset of the folder's vectors to keep
/// the tier short (Icarus: noise at full rate and under heavy backpressure, the step under
/// random handshakes; GHDL, slower: noise random, the step at full rate). The soak
/// (`QFORGE_AXIS_FULL=1`, scripts/soak.sh axis): every vector in every mode, both HDLs.
fn write_lists(dir: &Path, work: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let v = dir.join("vectors");
    let line = |stim: &str, mode: u32| {
        let i = v.join(format!("{stim}.in.csv"));
        assert!(i.is_file(), "{}", i.display());
        let o = v.join(format!("{stim}.out.csv"));
        format!("{} {} {mode}\n", i.display(), o.display())
    };
    let (verilog, vhdl): (String, String) = if std::env::var_os("QFORGE_AXIS_FULL").is_some() {
        let all: String = stimuli(dir)
            .iter()
            .flat_map(|s| (0..3).map(move |m| (s.clone(), m)))
            .map(|(s, m)| line(&s, m))
            .collect();
        (all.clone(), all)
    } else {
        (
            [("noise", 0), ("noise", 2), ("step", 1)]
                .iter()
                .map(|(s, m)| line(s, *m))
                .collect(),
            [("noise", 1), ("step", 0)]
                .iter()
                .map(|(s, m)| line(s, *m))
                .collect(),
        )
    };
    let (lv, lh) = (work.join("list_v.txt"), work.join("list_vhdl.txt"));
    std::fs::write(&lv, verilog).unwrap();
    std::fs::write(&lh, vhdl).unwrap();
    (lv, lh)
}

fn run(cmd: &mut Command, what: &str) -> (bool, String) {
    let o = cmd
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot run: {e}"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status.success(), text)
}

/// Runs the Verilog bench of `dir` on `list` in `work`: (exit success, output).
fn icarus(dir: &Path, name: &str, list: &Path, work: &Path) -> (bool, String) {
    icarus_core(dir, name, name, list, work)
}

/// The Verilog bench of a TDM design (the TDM core `<name>_tdm`, not the single-channel one).
fn icarus_tdm(dir: &Path, name: &str, list: &Path, work: &Path) -> (bool, String) {
    icarus_core(dir, name, &format!("{name}_tdm"), list, work)
}

/// The Verilog bench of `dir` with the core `hdl/<core>.v` under the wrapper.
fn icarus_core(dir: &Path, name: &str, core: &str, list: &Path, work: &Path) -> (bool, String) {
    let hdl = dir.join("hdl");
    let exe = work.join(format!("{core}_axis.vvp"));
    let (ok, text) = run(
        Command::new("iverilog")
            .args(["-g2005", "-o"])
            .arg(&exe)
            .arg(hdl.join(format!("{core}.v")))
            .arg(hdl.join(format!("{name}_axis.v")))
            .arg(hdl.join(format!("tb_{name}_axis.v"))),
        "iverilog",
    );
    assert!(ok, "{name}: iverilog failed:\n{text}");
    run(
        Command::new("vvp")
            .arg(&exe)
            .arg(format!("+list={}", list.display()))
            .current_dir(work),
        "vvp",
    )
}

/// Runs the VHDL bench of `dir` on `list` in `work`: (exit success, output).
fn ghdl(dir: &Path, name: &str, list: &Path, work: &Path) -> (bool, String) {
    ghdl_core(dir, name, name, list, work)
}

/// The VHDL bench of a TDM design.
fn ghdl_tdm(dir: &Path, name: &str, list: &Path, work: &Path) -> (bool, String) {
    ghdl_core(dir, name, &format!("{name}_tdm"), list, work)
}

/// The VHDL bench of `dir` with the core `hdl/<core>.vhd` under the wrapper.
fn ghdl_core(dir: &Path, name: &str, core: &str, list: &Path, work: &Path) -> (bool, String) {
    let hdl = dir.join("hdl");
    let (ok, text) = run(
        Command::new("ghdl")
            .args(["-a", "--std=08"])
            .arg(hdl.join(format!("{core}.vhd")))
            .arg(hdl.join(format!("{name}_axis.vhd")))
            .arg(hdl.join(format!("tb_{name}_axis.vhd")))
            .current_dir(work),
        "ghdl -a",
    );
    assert!(ok, "{name}: ghdl -a failed:\n{text}");
    let (ok, text) = run(
        Command::new("ghdl")
            .args(["-e", "--std=08", &format!("tb_{name}_axis")])
            .current_dir(work),
        "ghdl -e",
    );
    assert!(ok, "{name}: ghdl -e failed:\n{text}");
    run(
        Command::new("ghdl")
            .args(["-r", "--std=08", &format!("tb_{name}_axis")])
            .arg(format!("-gLIST={}", list.display()))
            .current_dir(work),
        "ghdl -r",
    )
}

/// Both benches pass on `dir`, and Verilator lints the wrapper clean.
fn check_example(name: &str, flags: &[&str]) {
    let dir = cached_design(&example_spec(name), flags);
    let work = tempdir();
    let (list_v, list_vhdl) = write_lists(&dir, work.path());
    let what = format!("{name} {}", flags.join(" "));
    let (ok, text) = icarus(&dir, name, &list_v, work.path());
    assert!(
        ok && text.contains(&format!("PASS {name}_axis")),
        "{what}: Verilog AXI bench:\n{text}"
    );
    let (ok, text) = ghdl(&dir, name, &list_vhdl, work.path());
    assert!(
        ok && text.contains(&format!("PASS {name}_axis")),
        "{what}: VHDL AXI bench:\n{text}"
    );
    let hdl = dir.join("hdl");
    let (ok, text) = run(
        Command::new("verilator")
            .args(["--lint-only", "-Wall", "--top-module"])
            .arg(format!("{name}_axis"))
            .arg(hdl.join(format!("{name}.v")))
            .arg(hdl.join(format!("{name}_axis.v")))
            .current_dir(work.path()),
        "verilator",
    );
    assert!(ok, "{what}: verilator --lint-only -Wall:\n{text}");
}

#[test]
fn axis_wrappers_pass_random_backpressure_on_every_parallel_example() {
    for name in SHARED {
        check_example(name, &[]);
    }
}

#[test]
fn axis_wrappers_pass_random_backpressure_on_every_folded_example() {
    for name in SHARED {
        check_example(name, &FOLDED);
    }
}

/// One wrong expected sample: both benches print FAIL and exit nonzero.
#[test]
fn axis_benches_fail_on_a_corrupted_expected_vector() {
    let name = "compensator_g4";
    let d = design_example(name, &[]);
    let path = d.dir.join("vectors/step.out.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let v: i64 = lines[20].parse().unwrap();
    lines[20] = (v + 1).to_string();
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    let work = tempdir();
    let (list_v, list_vhdl) = write_lists(&d.dir, work.path());
    for (hdl, (ok, text)) in [
        ("Verilog", icarus(&d.dir, name, &list_v, work.path())),
        ("VHDL", ghdl(&d.dir, name, &list_vhdl, work.path())),
    ] {
        assert!(!ok, "{hdl}: the bench passed a corrupted vector:\n{text}");
        assert!(
            text.contains("FAIL") && text.contains("sample 19") && !text.contains("PASS"),
            "{hdl}: {text}"
        );
    }
}

/// The TDM wrapper of `name` designed with `--channels C`: channel `k` replays the stimulus
/// `stims[k % len]` (the design folder's vectors; the expected rows are the model run on
/// that channel alone, C independent filters), the rows interleaved in a random order
/// (`qforge_gen::emit::axis::interleave`, not round-robin: runs of one channel, every
/// transition). CI: `limit` rows per channel, Icarus under random handshakes on both sides
/// (modes 1 and 2) and at full rate, GHDL under random handshakes; Verilator `-Wall` lints
/// the TDM core and wrapper. `QFORGE_AXIS_FULL`: every row, every mode, both HDLs.
fn check_tdm(name: &str, channels: u32, stims: &[&str], limit: usize) {
    let c = channels.to_string();
    let dir = cached_design(&example_spec(name), &["--channels", &c]);
    let full = std::env::var_os("QFORGE_AXIS_FULL").is_some();
    let limit = if full { usize::MAX } else { limit };
    let v = dir.join("vectors");
    let ch: Vec<_> = (0..channels as usize)
        .map(|k| {
            let s = stims[k % stims.len()];
            let read =
                |ext: &str| std::fs::read_to_string(v.join(format!("{s}.{ext}.csv"))).unwrap();
            qforge_gen::emit::axis::ChannelVectors {
                inputs: read("in"),
                outputs: read("out"),
            }
        })
        .collect();
    let work = tempdir();
    let (i, o) =
        qforge_gen::emit::axis::interleave(&ch, limit, 0x5eed + u64::from(channels)).unwrap();
    let (fi, fo) = (
        work.path().join("tdm.in.csv"),
        work.path().join("tdm.out.csv"),
    );
    std::fs::write(&fi, &i).unwrap();
    std::fs::write(&fo, &o).unwrap();
    let line = |m: u32| format!("{} {} {m}\n", fi.display(), fo.display());
    let modes_v: &[u32] = if full { &[0, 1, 2] } else { &[1, 2, 0] };
    let modes_h: &[u32] = if full { &[0, 1, 2] } else { &[1] };
    let (lv, lh) = (
        work.path().join("list_v.txt"),
        work.path().join("list_vhdl.txt"),
    );
    std::fs::write(&lv, modes_v.iter().map(|&m| line(m)).collect::<String>()).unwrap();
    std::fs::write(&lh, modes_h.iter().map(|&m| line(m)).collect::<String>()).unwrap();
    let what = format!("{name} --channels {channels}");
    let (ok, text) = icarus_tdm(&dir, name, &lv, work.path());
    assert!(
        ok && text.contains(&format!("PASS {name}_axis")),
        "{what}: Verilog TDM bench:\n{text}"
    );
    let (ok, text) = ghdl_tdm(&dir, name, &lh, work.path());
    assert!(
        ok && text.contains(&format!("PASS {name}_axis")),
        "{what}: VHDL TDM bench:\n{text}"
    );
    let hdl = dir.join("hdl");
    let (ok, text) = run(
        Command::new("verilator")
            .args(["--lint-only", "-Wall", "--top-module"])
            .arg(format!("{name}_axis"))
            .arg(hdl.join(format!("{name}_tdm.v")))
            .arg(hdl.join(format!("{name}_axis.v")))
            .current_dir(work.path()),
        "verilator",
    );
    assert!(ok, "{what}: verilator --lint-only -Wall:\n{text}");
    // A bench that cannot tell the channels apart would pass this too: swap two channels'
    // labels in the expected rows only, and both must fail.
    let swapped: String = o
        .lines()
        .map(|r| match r.split_once(',') {
            Some(("0", rest)) => format!("1,{rest}\n"),
            Some(("1", rest)) => format!("0,{rest}\n"),
            _ => format!("{r}\n"),
        })
        .collect();
    std::fs::write(&fo, swapped).unwrap();
    let bad = work.path().join("list_bad.txt");
    std::fs::write(&bad, line(1)).unwrap();
    for (hdl, (ok, text)) in [
        ("Verilog", icarus_tdm(&dir, name, &bad, work.path())),
        ("VHDL", ghdl_tdm(&dir, name, &bad, work.path())),
    ] {
        assert!(
            !ok && text.contains("FAIL") && text.contains("tuser"),
            "{what}: {hdl} bench passed swapped channels:\n{text}"
        );
    }
}

/// TDM: one parallel core serving C channels, channels interleaved at random, every output
/// `==` the model run per channel (a SISO example with 3 channels, a two-input one with 2).
#[test]
fn tdm_wrappers_serve_interleaved_channels_bit_exact() {
    check_tdm("compensator_g4", 3, &["noise", "step", "chirp"], 120);
    check_tdm("complementary_1k", 2, &["noise", "step"], 80);
}

/// TDM asks for the parallel core: a folded request is refused before anything is designed,
/// with exit 2 and no folder.
#[test]
fn tdm_with_the_folded_architecture_is_refused() {
    let work = tempdir();
    let out = work.path().join("d");
    let spec = example_spec("compensator_g4");
    let o = qforge(&[
        "design",
        spec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--channels",
        "2",
        "--architecture",
        "folded",
        "--quiet",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("target.channels = 2") && err.contains("folded"),
        "{err}"
    );
    assert!(!out.exists());
    let o = qforge(&[
        "design",
        spec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--channels",
        "0",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--channels 0"));
    // The spec field: out of range, and folded asked in the spec.
    let text = std::fs::read_to_string(&spec).unwrap();
    for (target, needle) in [
        ("[target]\nchannels = 0\n", "target.channels"),
        (
            "[target]\nchannels = 4\narchitecture = \"folded\"\n",
            "target.channels = 4",
        ),
    ] {
        let s = work.path().join("tdm.toml");
        std::fs::write(&s, format!("{text}\n{target}")).unwrap();
        let o = qforge(&[
            "design",
            s.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{target}: {err}");
        assert!(err.contains(needle), "{target}: {err}");
        assert!(!out.exists());
    }
}

/// Yosys synthesizes the wrapper of a parallel and a folded core.
#[test]
fn axis_wrapper_synthesizes_with_yosys() {
    let name = "compensator_g4";
    for flags in [&[][..], &FOLDED[..]] {
        let dir = cached_design(&example_spec(name), flags);
        let hdl = dir.join("hdl");
        let script = format!(
            "read_verilog {} {}; synth -top {name}_axis; check -assert",
            hdl.join(format!("{name}.v")).display(),
            hdl.join(format!("{name}_axis.v")).display()
        );
        let (ok, text) = run(Command::new("yosys").args(["-q", "-p", &script]), "yosys");
        assert!(ok, "{name} {flags:?}: yosys:\n{text}");
    }
    // The TDM core and wrapper: the channel memories synthesize.
    let dir = cached_design(&example_spec(name), &["--channels", "3"]);
    let hdl = dir.join("hdl");
    let script = format!(
        "read_verilog {} {}; synth -top {name}_axis; check -assert",
        hdl.join(format!("{name}_tdm.v")).display(),
        hdl.join(format!("{name}_axis.v")).display()
    );
    let (ok, text) = run(Command::new("yosys").args(["-q", "-p", &script]), "yosys");
    assert!(ok, "{name} --channels 3: yosys:\n{text}");
}
