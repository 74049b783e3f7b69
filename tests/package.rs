//! The packaged design folder: `qforge design` writes `<name>.core` (FuseSoC CAPI2),
//! `hdl/<name>.{sdc,xdc}`, `vectors/check.list` and `cocotb/test_<name>.py`. On a designed
//! example: `fusesoc run --target sim` (and `sim_ghdl`) reports PASS, the standalone
//! self-checking benches (Icarus and GHDL, run by hand from the folder) report PASS, the
//! cocotb test on Icarus reports PASS; with one expected sample corrupted each of them
//! reports FAIL and exits nonzero. Needs fusesoc and cocotb (scripts/test-all.sh installs
//! them from PyPI); a missing one fails the test with what to install.

mod common;
use common::*;
use std::path::Path;
use std::process::Command;

const NAME: &str = "compensator_g4";

fn run(cmd: &mut Command, what: &str) -> (bool, String) {
    let o = cmd.output().unwrap_or_else(|e| {
        panic!("{what}: cannot run ({e}); scripts/test-all.sh installs fusesoc and cocotb")
    });
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status.success(), text)
}

fn fusesoc(dir: &Path, target: &str) -> (bool, String) {
    let work = tempdir();
    run(
        Command::new("fusesoc")
            .arg("--cores-root")
            .arg(dir)
            .args(["run", "--target", target])
            .arg(format!("qforge:filter:{NAME}"))
            .current_dir(work.path()),
        "fusesoc",
    )
}

fn icarus_standalone(dir: &Path) -> (bool, String) {
    let work = tempdir();
    let exe = work.path().join("tb.vvp");
    let (ok, text) = run(
        Command::new("iverilog")
            .args(["-g2005", "-o"])
            .arg(&exe)
            .arg(format!("hdl/{NAME}.v"))
            .arg(format!("hdl/tb_{NAME}.v"))
            .current_dir(dir),
        "iverilog",
    );
    assert!(ok, "iverilog: {text}");
    run(
        Command::new("vvp")
            .arg(&exe)
            .args(["+list=vectors/check.list", "+expect"])
            .current_dir(dir),
        "vvp",
    )
}

fn ghdl_standalone(dir: &Path) -> (bool, String) {
    let work = tempdir();
    let w = format!("--workdir={}", work.path().display());
    let (ok, text) = run(
        Command::new("ghdl")
            .args(["-a", "--std=08", &w])
            .arg(format!("hdl/{NAME}.vhd"))
            .arg(format!("hdl/tb_{NAME}.vhd"))
            .current_dir(dir),
        "ghdl -a",
    );
    assert!(ok, "ghdl -a: {text}");
    // Elaborated and run in the folder, as docs/PACKAGING.md does: GHDL's LLVM and GCC
    // backends write the bench's executable into the current directory (mcode keeps it in
    // memory), and `-r` runs it from there.
    let (ok, text) = run(
        Command::new("ghdl")
            .args(["-e", "--std=08", &w, &format!("tb_{NAME}")])
            .current_dir(dir),
        "ghdl -e",
    );
    assert!(ok, "ghdl -e: {text}");
    let result = run(
        Command::new("ghdl")
            .args(["-r", "--std=08", &w, &format!("tb_{NAME}")])
            .args(["-gLIST=vectors/check.list", "-gEXPECT=true"])
            .current_dir(dir),
        "ghdl -r",
    );
    for f in [format!("tb_{NAME}"), format!("e~tb_{NAME}.o")] {
        let _ = std::fs::remove_file(dir.join(f));
    }
    result
}

fn cocotb(dir: &Path) -> (bool, String) {
    run(
        Command::new("python3")
            .arg(format!("cocotb/test_{NAME}.py"))
            .current_dir(dir),
        "python3 (cocotb)",
    )
}

fn passes(what: &str, (ok, text): (bool, String)) {
    assert!(
        ok && text.contains("PASS") && !text.contains("FAIL "),
        "{what}: expected PASS and exit 0:\n{text}"
    );
}

fn fails(what: &str, (ok, text): (bool, String)) {
    assert!(
        !ok && text.contains("FAIL") && text.contains("sample 19"),
        "{what}: expected FAIL (sample 19) and a nonzero exit:\n{text}"
    );
}

#[test]
fn design_writes_the_package_files() {
    let d = cached_design(&example_spec(NAME), &[]);
    for f in [
        format!("{NAME}.core"),
        format!("hdl/{NAME}.sdc"),
        format!("hdl/{NAME}.xdc"),
        format!("hdl/{NAME}_axis.v"),
        format!("hdl/{NAME}_axis.vhd"),
        "vectors/check.list".to_string(),
        format!("cocotb/test_{NAME}.py"),
    ] {
        assert!(d.join(&f).is_file(), "{f} missing");
    }
    // One clock in both constraint files.
    let period = |f: &str| {
        let t = std::fs::read_to_string(d.join(f)).unwrap();
        t.lines()
            .find(|l| l.starts_with("create_clock"))
            .unwrap_or_else(|| panic!("{f}: no create_clock"))
            .to_string()
    };
    assert_eq!(
        period(&format!("hdl/{NAME}.sdc")),
        period(&format!("hdl/{NAME}.xdc"))
    );
    // Every stimulus is in the check list, and the list in the core file.
    let list = std::fs::read_to_string(d.join("vectors/check.list")).unwrap();
    let core = std::fs::read_to_string(d.join(format!("{NAME}.core"))).unwrap();
    for s in stimuli(&d) {
        assert!(list.contains(&format!("vectors/{s}.in.csv vectors/{s}.out.csv")));
        assert!(core.contains(&format!("vectors/{s}.out.csv")));
    }
}

#[test]
fn fusesoc_standalone_benches_and_cocotb_pass_and_fail_on_a_corrupted_vector() {
    let d = design_example(NAME, &[]);
    passes("fusesoc run --target sim", fusesoc(&d.dir, "sim"));
    passes("fusesoc run --target sim_ghdl", fusesoc(&d.dir, "sim_ghdl"));
    passes("fusesoc run --target sim_axis", fusesoc(&d.dir, "sim_axis"));
    let (ok, text) = fusesoc(&d.dir, "lint");
    assert!(ok, "fusesoc run --target lint:\n{text}");
    passes("standalone Icarus bench", icarus_standalone(&d.dir));
    passes("standalone GHDL bench", ghdl_standalone(&d.dir));
    passes("cocotb", cocotb(&d.dir));

    // One expected sample off by one LSB: every check fails, naming the sample.
    let path = d.dir.join("vectors/step.out.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let v: i64 = lines[20].parse().unwrap();
    lines[20] = (v + 1).to_string();
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    fails("fusesoc run --target sim", fusesoc(&d.dir, "sim"));
    fails("standalone Icarus bench", icarus_standalone(&d.dir));
    fails("standalone GHDL bench", ghdl_standalone(&d.dir));
    fails("cocotb", cocotb(&d.dir));
}

/// `qforge verify` still passes on the folder (the benches' default mode is unchanged).
#[test]
fn verify_still_passes_with_the_package() {
    let d = design_example(NAME, &[]);
    assert_verify_passes(&d);
}
