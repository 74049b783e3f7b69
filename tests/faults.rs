//! Faults around the output folders: a `design`, `verify`, `synth` or `explore` killed with
//! SIGKILL mid-run never leaves a folder that looks complete (the previous complete folder
//! stays, or there is none); a read-only or full output location is a clear error naming
//! the path (exit 2, no panic, nothing left behind); two `design` runs into one folder at
//! once leave one complete design, byte for byte one of the two.

mod common;
use common::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const A: &str = "tests/data/synth_lp1.toml";
const B: &str = "tests/data/q15_biquad.toml";

fn spawn(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_qforge"))
        .args(args)
        .current_dir(root())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run qforge")
}

/// Every file under `dir` (relative path -> bytes).
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut m = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                m.insert(
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    m
}

/// The hidden staging folders beside `out`.
fn staging(out: &Path) -> Vec<String> {
    let name = out.file_name().unwrap().to_string_lossy().into_owned();
    let mut v: Vec<String> = std::fs::read_dir(out.parent().unwrap())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|f| f.starts_with(&format!(".{name}.")))
        .collect();
    v.sort();
    v
}

/// Kills `child` with SIGKILL as soon as its staging folder beside `out` appears (the
/// moment it writes the folder), or after `limit`; true if it was still running.
fn kill_when_staging(child: &mut Child, out: &Path, limit: Duration) -> bool {
    let t = Instant::now();
    while t.elapsed() < limit {
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        if staging(out).iter().any(|s| s.contains(".partial-")) {
            break;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    let running = child.try_wait().unwrap().is_none();
    child.kill().unwrap();
    child.wait().unwrap();
    running
}

fn design_into(spec: &str, out: &Path) {
    let o = qforge(&["design", spec, "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(
        o.status.success(),
        "design {spec}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn a_design_killed_while_it_writes_leaves_the_previous_folder_whole() {
    let t = tempdir();
    let out = t.path().join("out");
    design_into(A, &out);
    let before = snapshot(&out);
    assert!(before.contains_key(Path::new("design.json")));
    let mut killed_while_writing = 0;
    for _ in 0..3 {
        let mut c = spawn(&["design", B, "--out", out.to_str().unwrap(), "--quiet"]);
        if kill_when_staging(&mut c, &out, Duration::from_secs(120)) {
            killed_while_writing += 1;
            // The half-written staging folder is hidden; the folder is the old design.
            assert_eq!(
                snapshot(&out),
                before,
                "the killed run changed {}",
                out.display()
            );
        }
    }
    assert!(killed_while_writing > 0, "no run was killed while writing");
    // Killed at any moment, repeatedly: the folder is always one complete design.
    let after_a = before;
    design_into(B, &out);
    let after_b = snapshot(&out);
    assert!(
        staging(&out).is_empty(),
        "stale staging left: {:?}",
        staging(&out)
    );
    for ms in [5u64, 40, 120, 300, 700] {
        let spec = if ms % 2 == 0 { A } else { B };
        let mut c = spawn(&["design", spec, "--out", out.to_str().unwrap(), "--quiet"]);
        std::thread::sleep(Duration::from_millis(ms));
        let _ = c.kill();
        c.wait().unwrap();
        let now = snapshot(&out);
        assert!(
            now == after_a || now == after_b,
            "after a kill at {ms} ms, {} is neither complete design",
            out.display()
        );
    }
}

#[test]
fn a_killed_verify_or_synth_leaves_the_design_folder_as_it_was() {
    let t = tempdir();
    let out = t.path().join("out");
    design_into(A, &out);
    let before = snapshot(&out);
    for (cmd, wait_ms) in [("verify", 1500u64), ("synth", 1000)] {
        let mut c = spawn(&[cmd, out.to_str().unwrap()]);
        std::thread::sleep(Duration::from_millis(wait_ms));
        assert!(
            c.try_wait().unwrap().is_none(),
            "qforge {cmd} finished within {wait_ms} ms: nothing was interrupted"
        );
        c.kill().unwrap();
        c.wait().unwrap();
        assert_eq!(snapshot(&out), before, "a killed {cmd} changed the folder");
    }
}

#[test]
fn a_killed_explore_leaves_no_folder_and_a_finished_one_is_whole() {
    let t = tempdir();
    let out = t.path().join("sweep");
    let args = [
        "explore",
        A,
        "--out",
        out.to_str().unwrap(),
        "--points",
        "40",
        "--quiet",
    ];
    // Killed the moment it starts writing (its staging folder appears), or mid-sweep after
    // 2 s; no fixed sleep, which a faster design turns into a finished run.
    let mut c = spawn(&args);
    assert!(
        kill_when_staging(&mut c, &out, Duration::from_secs(2)),
        "explore finished before it could be killed"
    );
    assert!(!out.exists(), "a killed explore left {}", out.display());
    // A batch (a folder of specs) is staged whole as well.
    let specs = t.path().join("specs");
    std::fs::create_dir(&specs).unwrap();
    for s in [A, B] {
        let p = root().join(s);
        std::fs::copy(&p, specs.join(p.file_name().unwrap())).unwrap();
    }
    let batch = t.path().join("batch");
    let bargs = [
        "explore",
        specs.to_str().unwrap(),
        "--out",
        batch.to_str().unwrap(),
        "--points",
        "20",
        "--quiet",
    ];
    let mut c = spawn(&bargs);
    // Kill once the first spec's sweep (either spec: the batch's order is its own) is in
    // the staging folder, while the second is still sweeping.
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(120) && c.try_wait().unwrap().is_none() {
        let first_done = staging(&batch).iter().any(|s| {
            ["synth_lp1", "q15_biquad"]
                .iter()
                .any(|n| t.path().join(s).join(n).join("sweep.json").is_file())
        });
        if first_done {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(
        c.try_wait().unwrap().is_none(),
        "the batch finished before it could be killed"
    );
    c.kill().unwrap();
    c.wait().unwrap();
    assert!(!batch.exists(), "a killed batch left {}", batch.display());
    let o = qforge(&bargs);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "summary.md",
        "summary.csv",
        "synth_lp1/sweep.json",
        "q15_biquad/pareto.csv",
    ] {
        assert!(batch.join(f).is_file(), "{f} missing");
    }
    assert!(staging(&batch).is_empty(), "{:?}", staging(&batch));
}

/// A tmpfs mounted at `dir` (root only), unmounted on drop.
struct Mount(PathBuf);
impl Mount {
    fn tmpfs(dir: &Path, options: &str) -> Option<Mount> {
        std::fs::create_dir_all(dir).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", options, "tmpfs"])
            .arg(dir)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Mount(dir.to_path_buf()))
    }
}
impl Drop for Mount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

/// Runs `qforge design A --out out` through `sh -c PREFIX`, expecting a clear error.
fn design_fails_clearly(out: &Path, prefix: &str, want: &[&str]) {
    let o = Command::new("sh")
        .arg("-c")
        .arg(format!("{prefix} exec \"$0\" \"$@\""))
        .arg(env!("CARGO_BIN_EXE_qforge"))
        .args(["design", A, "--out", out.to_str().unwrap(), "--quiet"])
        .current_dir(root())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&out.display().to_string()),
        "the path is not named: {err}"
    );
    assert!(
        want.iter().any(|w| err.contains(w)),
        "expected one of {want:?}: {err}"
    );
    assert!(
        !err.contains("panic") && !err.contains("internal error"),
        "{err}"
    );
    assert!(!out.exists(), "{} was left behind", out.display());
    assert!(staging(out).is_empty(), "staging left: {:?}", staging(out));
}

#[test]
fn a_read_only_output_location_is_a_clear_error() {
    let t = tempdir();
    let ro = t.path().join("ro");
    // Root ignores permission bits: a read-only tmpfs then; chmod otherwise.
    let _m = if is_root() {
        Some(Mount::tmpfs(&ro, "ro,size=1m").expect("mount a read-only tmpfs (root)"))
    } else {
        std::fs::create_dir(&ro).unwrap();
        Command::new("chmod").arg("555").arg(&ro).status().unwrap();
        None
    };
    design_fails_clearly(
        &ro.join("out"),
        "",
        &["Read-only file system", "Permission denied"],
    );
}

#[test]
fn a_full_output_location_is_a_clear_error_and_leaves_nothing() {
    let t = tempdir();
    // Files may not grow past 16 blocks (EFBIG where SIGXFSZ is ignored): works anywhere.
    let small = t.path().join("small");
    std::fs::create_dir(&small).unwrap();
    design_fails_clearly(
        &small.join("out"),
        "trap '' XFSZ; ulimit -f 16;",
        &["File too large"],
    );
    // A full file system (root: a 24 KiB tmpfs): ENOSPC while the folder is written.
    if is_root() {
        let full = t.path().join("full");
        let _m = Mount::tmpfs(&full, "size=24k").expect("mount a small tmpfs (root)");
        design_fails_clearly(&full.join("out"), "", &["No space left on device"]);
        assert_eq!(
            std::fs::read_dir(&full).unwrap().count(),
            0,
            "files left on the full disk"
        );
    }
}

#[test]
fn an_existing_file_or_foreign_folder_is_not_replaced() {
    let t = tempdir();
    let file = t.path().join("file");
    std::fs::write(&file, "keep").unwrap();
    let o = qforge(&["design", A, "--out", file.to_str().unwrap(), "--quiet"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("exists and is not a folder"), "{err}");
    let foreign = t.path().join("mine");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "keep").unwrap();
    let o = qforge(&["design", A, "--out", foreign.to_str().unwrap(), "--quiet"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("is not an earlier qforge output (no design.json)"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(foreign.join("notes.txt")).unwrap(),
        "keep"
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep");
}

#[test]
fn two_designs_into_one_folder_at_once_leave_one_complete_design() {
    let t = tempdir();
    let out = t.path().join("out");
    // The reference folders, made one at a time into the same path (same headers).
    design_into(A, &out);
    let ref_a = snapshot(&out);
    design_into(B, &out);
    let ref_b = snapshot(&out);
    assert_ne!(ref_a, ref_b);
    for round in 0..3 {
        let (first, second) = if round % 2 == 0 { (A, B) } else { (B, A) };
        let mut c1 = spawn(&["design", first, "--out", out.to_str().unwrap(), "--quiet"]);
        let mut c2 = spawn(&["design", second, "--out", out.to_str().unwrap(), "--quiet"]);
        let (s1, s2) = (c1.wait().unwrap(), c2.wait().unwrap());
        let mut e = String::new();
        for c in [&mut c1, &mut c2] {
            use std::io::Read;
            c.stderr.take().unwrap().read_to_string(&mut e).unwrap();
        }
        assert!(s1.success() && s2.success(), "round {round}: {e}");
        let now = snapshot(&out);
        assert!(
            now == ref_a || now == ref_b,
            "round {round}: {} is a mix of the two designs",
            out.display()
        );
        assert!(
            staging(&out).is_empty(),
            "round {round}: {:?}",
            staging(&out)
        );
    }
}
