//! Shared helpers of the CLI integration tests: where things are, running `qforge`, a cache
//! of design folders that every tier reuses, and the co-simulation assertions.
//!
//! **The design cache.** `qforge design` on a shared example takes seconds, and several
//! tiers need the same folder (design_examples, hdl_golden, synth, verify_examples). [`design`]
//! runs it once per CI run: the folder is kept under `target/tmp/qforge-design-cache/`, keyed
//! by the spec's bytes, the extra `qforge design` flags and the bytes of the `qforge` binary
//! (a rebuilt binary designs afresh), and every caller gets its own copy (`qforge verify`
//! and `qforge synth` write into the folder). A folder is made in a staging directory and
//! renamed into place, so parallel test threads and test binaries never see half a folder;
//! threads of one binary asking for the same key wait for the first. The design runs as
//! `qforge design examples/<stem>.toml --out out/<stem> <flags>` in the staging directory,
//! so the provenance headers of the generated files are the README's command, the same as
//! the committed `hdl/` goldens. `QFORGE_TEST_NO_CACHE=1` designs afresh on every call.
#![allow(dead_code)]

use serde_json::Value;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `../shared/spec/examples` beside the repository (the shared regression set).
pub fn shared_examples() -> PathBuf {
    let p = root().join("../shared/spec/examples");
    assert!(
        p.is_dir(),
        "the shared regression set is missing: expected {} (a copy of shared/ beside the repository)",
        p.display()
    );
    p
}

/// The ten shared examples (the thesis' filters with independent references), sorted.
pub const SHARED: [&str; 10] = [
    "compensator_g4",
    "complementary_1k",
    "h2_fusion_dyn",
    "h2_fusion_k1k2",
    "kalman_act3",
    "kalman_act3_kalmd",
    "kalman_fusion_gmr_sg",
    "sensor_gmr8",
    "sensor_sg8",
    "stm32_kalman6",
];

/// The `qforge design` flags of the README's folded designs ("Architectures that fit").
pub const FOLDED: [&str; 4] = ["--clock-hz", "100e6", "--device", "ice40"];

/// Names of the shared examples (spec stems that have a ref/ folder).
pub fn example_names() -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(shared_examples().join("ref"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    assert!(
        v.len() >= 10,
        "expected the 10 shared examples, found {v:?}"
    );
    v
}

/// `examples/<name>.toml`.
pub fn example_spec(name: &str) -> PathBuf {
    root().join("examples").join(format!("{name}.toml"))
}

/// Runs the qforge binary.
pub fn qforge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_qforge"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run qforge")
}

/// `qforge design SPEC --out OUT FLAGS...`, run afresh (not from the design cache): for
/// the tests of the design command itself (errors, determinism, modified specs).
pub fn design_into(spec: &Path, out: &Path, flags: &[&str]) -> Output {
    let (spec, out) = (spec.to_str().unwrap(), out.to_str().unwrap());
    let mut args = vec!["design", spec, "--out", out];
    args.extend_from_slice(flags);
    qforge(&args)
}

/// `qforge simulate TARGET FLAGS... --input INPUT --output OUTPUT` (TARGET a spec with
/// `--float`, or a design folder), asserting success; `what` names the case in the failure
/// message, with qforge's stderr.
pub fn simulate(target: &Path, flags: &[&str], input: &Path, output: &Path, what: &str) {
    let mut args = vec!["simulate", target.to_str().unwrap()];
    args.extend_from_slice(flags);
    args.extend([
        "--input",
        input.to_str().unwrap(),
        "--output",
        output.to_str().unwrap(),
    ]);
    let o = qforge(&args);
    assert!(
        o.status.success(),
        "{what}: qforge {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Reads a CSV of numbers: header and rows.
pub fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
        .collect();
    (header, rows)
}

/// A fresh temporary directory.
pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

/// Reads and parses a JSON file.
pub fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

// ---------------------------------------------------------------------------------------
// The design cache

/// A design folder made by `qforge design`: the caller's own copy of the cached folder.
pub struct Designed {
    _tmp: tempfile::TempDir,
    /// The folder (`design.json`, `report.json`, `hdl/`, `c/`, `vectors/`, ...).
    pub dir: PathBuf,
    /// The spec's stem (the example name).
    pub name: String,
}

impl Designed {
    /// `report.json`.
    pub fn report(&self) -> Value {
        read_json(&self.dir.join("report.json"))
    }

    /// `design.json`.
    pub fn design_json(&self) -> Value {
        read_json(&self.dir.join("design.json"))
    }

    /// A file of the folder as text.
    pub fn read(&self, rel: &str) -> String {
        let p = self.dir.join(rel);
        std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
    }

    /// The folder as a `&str` argument.
    pub fn arg(&self) -> &str {
        self.dir.to_str().unwrap()
    }

    /// The folder relative to the repository root (where [`qforge`] runs) when it lies
    /// under it, as a user's `out/<name>` does; else absolute.
    pub fn rel_arg(&self) -> &str {
        self.dir
            .strip_prefix(root())
            .unwrap_or(&self.dir)
            .to_str()
            .unwrap()
    }
}

/// FNV-1a, 64 bits (a cache key, not a checksum against an adversary).
fn fnv1a(h: &mut u64, bytes: &[u8]) {
    for b in bytes {
        *h ^= u64::from(*b);
        *h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// The hash of the `qforge` binary's bytes, once per test process.
fn binary_key() -> &'static str {
    static KEY: OnceLock<String> = OnceLock::new();
    KEY.get_or_init(|| {
        let exe = env!("CARGO_BIN_EXE_qforge");
        let bytes = std::fs::read(exe).unwrap_or_else(|e| panic!("{exe}: {e}"));
        let mut h = FNV_OFFSET;
        fnv1a(&mut h, &bytes);
        format!("{h:016x}")
    })
}

fn cache_root() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("qforge-design-cache")
}

/// One lock per cache entry, so that threads asking for the same design wait for one run.
fn entry_lock(entry: &Path) -> Arc<Mutex<()>> {
    static LOCKS: OnceLock<Mutex<HashMap<PathBuf, Arc<Mutex<()>>>>> = OnceLock::new();
    LOCKS
        .get_or_init(Default::default)
        .lock()
        .unwrap()
        .entry(entry.to_path_buf())
        .or_default()
        .clone()
}

/// Removes the cache folders of other `qforge` binaries (stale after a rebuild), once.
fn prune_stale(bin_dir: &Path) {
    static ONCE: OnceLock<()> = OnceLock::new();
    ONCE.get_or_init(|| {
        if let Ok(rd) = std::fs::read_dir(cache_root()) {
            for e in rd.flatten() {
                if e.path() != bin_dir {
                    let _ = std::fs::remove_dir_all(e.path());
                }
            }
        }
    });
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap_or_else(|e| panic!("{}: {e}", to.display()));
    for e in std::fs::read_dir(from).unwrap_or_else(|e| panic!("{}: {e}", from.display())) {
        let e = e.unwrap();
        let (src, dst) = (e.path(), to.join(e.file_name()));
        if e.file_type().unwrap().is_dir() {
            copy_tree(&src, &dst);
        } else {
            std::fs::copy(&src, &dst).unwrap_or_else(|e| panic!("{}: {e}", src.display()));
        }
    }
}

/// Runs `qforge design` on `spec` in a staging directory `stage` as
/// `qforge design examples/<stem>.toml --out out/<stem> --quiet <flags>`; panics with the
/// output when it fails. Returns the seconds taken.
fn design_in(stage: &Path, spec: &Path, stem: &str, flags: &[&str]) -> f64 {
    let specs = stage.join("examples");
    std::fs::create_dir_all(&specs).unwrap();
    std::fs::copy(spec, specs.join(format!("{stem}.toml")))
        .unwrap_or_else(|e| panic!("{}: {e}", spec.display()));
    let rel_spec = format!("examples/{stem}.toml");
    let rel_out = format!("out/{stem}");
    let t = Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_qforge"))
        .args(["design", &rel_spec, "--out", &rel_out, "--quiet"])
        .args(flags)
        .current_dir(stage)
        .output()
        .expect("run qforge");
    assert!(
        o.status.success(),
        "qforge design {} {}: exit {:?}\n{}{}",
        spec.display(),
        flags.join(" "),
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    t.elapsed().as_secs_f64()
}

/// The cached folder of `qforge design SPEC <flags>` (made when missing). Read it only:
/// [`design`] hands out copies.
pub fn cached_design(spec: &Path, flags: &[&str]) -> PathBuf {
    let stem = spec.file_stem().unwrap().to_string_lossy().into_owned();
    let text = std::fs::read(spec).unwrap_or_else(|e| panic!("{}: {e}", spec.display()));
    let mut h = FNV_OFFSET;
    fnv1a(&mut h, flags.join("\0").as_bytes());
    fnv1a(&mut h, b"\0\0");
    fnv1a(&mut h, &text);
    let bin_dir = cache_root().join(binary_key());
    let entry = bin_dir.join(format!("{stem}-{h:016x}"));
    let folder = entry.join("out").join(&stem);
    let lock = entry_lock(&entry);
    let _held = lock.lock().unwrap_or_else(|p| p.into_inner());
    if folder.join("design.json").is_file() {
        return folder;
    }
    prune_stale(&bin_dir);
    std::fs::create_dir_all(&bin_dir).unwrap();
    let stage = tempfile::Builder::new()
        .prefix(".stage-")
        .tempdir_in(&bin_dir)
        .unwrap();
    let seconds = design_in(stage.path(), spec, &stem, flags);
    eprintln!(
        "designed {stem} {} in {seconds:.1} s (cached)",
        flags.join(" ")
    );
    // Atomic: a folder is in place whole or not at all. Another process may have won.
    let staged = stage.keep();
    if std::fs::rename(&staged, &entry).is_err() {
        let _ = std::fs::remove_dir_all(&staged);
        assert!(
            folder.join("design.json").is_file(),
            "{}: cannot put the design in place",
            entry.display()
        );
    }
    folder
}

/// `qforge design SPEC --out DIR --quiet <flags>`, from the cache: a copy of the folder in
/// a fresh temporary directory. Panics (with qforge's output) when the design fails.
pub fn design(spec: &Path, flags: &[&str]) -> Designed {
    let stem = spec.file_stem().unwrap().to_string_lossy().into_owned();
    // Under target/tmp (inside the repository unless CARGO_TARGET_DIR moves it), so that
    // `qforge verify` can be given a relative folder.
    let tmp = tempfile::Builder::new()
        .prefix("design-")
        .tempdir_in(env!("CARGO_TARGET_TMPDIR"))
        .unwrap();
    let dir = tmp.path().join(&stem);
    if std::env::var_os("QFORGE_TEST_NO_CACHE").is_some() {
        design_in(tmp.path(), spec, &stem, flags);
        copy_tree(&tmp.path().join("out").join(&stem), &dir);
    } else {
        copy_tree(&cached_design(spec, flags), &dir);
    }
    Designed {
        _tmp: tmp,
        dir,
        name: stem,
    }
}

/// [`design`] of `examples/<name>.toml`.
pub fn design_example(name: &str, flags: &[&str]) -> Designed {
    design(&example_spec(name), flags)
}

// ---------------------------------------------------------------------------------------
// Co-simulation

/// Backends `qforge verify` must pass on every vector (clang's two are added where clang
/// is installed) and the `en` modes each HDL backend runs.
pub fn backends() -> Vec<(&'static str, &'static [&'static str])> {
    const HDL: &[&str] = &["held", "gaps"];
    const C: &[&str] = &["held"];
    let mut v = vec![
        ("icarus", HDL),
        ("verilator", HDL),
        ("ghdl", HDL),
        ("gcc", C),
        ("gcc-asan-ubsan", C),
        ("rustc", C),
        ("rustc-checked", C),
    ];
    if qforge_gen::tools::cosim::tool("clang", "clang").is_ok() {
        v.push(("clang", C));
        v.push(("clang-asan-ubsan", C));
    }
    v
}

/// The stimuli of a design folder (stems of `vectors/*.in.csv`), sorted.
pub fn stimuli(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir.join("vectors"))
        .unwrap()
        .filter_map(|e| {
            let n = e.unwrap().file_name().to_string_lossy().into_owned();
            n.strip_suffix(".in.csv").map(str::to_string)
        })
        .collect();
    v.sort();
    v
}

/// `qforge verify DIR` (DIR relative to the repository, as a user types it) passes: exit 0, no `FAIL` line, and a `PASS` line for every backend
/// of [`backends`] on every vector of the folder in each of its `en` modes (the HDL
/// backends with `en` held high and pulsed with gaps); the Yosys synthesis figures are in
/// `report.json`. Returns `report.json` after verify.
pub fn assert_verify_passes(d: &Designed) -> Value {
    let name = &d.name;
    let t = Instant::now();
    let o = qforge(&["verify", d.rel_arg()]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{name}: verify exit {:?}\n{stdout}\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        !stdout.lines().any(|l| l.starts_with("FAIL")),
        "{name}:\n{stdout}"
    );
    let passed: Vec<(&str, &str)> = stdout
        .lines()
        .filter_map(|l| {
            let mut w = l.split_whitespace();
            (w.next()? == "PASS").then_some(())?;
            Some((w.next()?, w.next()?))
        })
        .collect();
    let stims = stimuli(&d.dir);
    assert!(!stims.is_empty(), "{name}: no vectors");
    for (backend, modes) in backends() {
        for s in &stims {
            for m in modes {
                let run = format!("{s}/{m}");
                assert!(
                    passed.contains(&(backend, run.as_str())),
                    "{name}: no passing {backend} run on {run}:\n{stdout}"
                );
            }
        }
    }
    let r = d.report();
    assert!(
        r["synthesis"]["generic"]["cells"].as_u64().unwrap_or(0) > 0,
        "{name}: synthesis figures missing"
    );
    assert!(r["synthesis"]["generic"]["multipliers"].is_u64());
    eprintln!(
        "{name}: verify {:.1} s, {} runs pass",
        t.elapsed().as_secs_f64(),
        passed.len()
    );
    r
}
