//! The fuzz targets: what each reads, its seeds and dictionary, and what counts as a bug.
//!
//! A reader must answer every input with a value or an error of exit code 2 (a spec, data
//! or I/O error naming the file); a panic, an internal error (exit 3), a hang or unbounded
//! memory is a bug. A design read from `design.json` that validates must run, and the
//! compiled program must equal the simulator sample for sample (`==`).

use crate::engine::{signature, ExecResult, Target};
use crate::strange;
use qforge_gen::util::csvio::{self, Column};
use qforge_model::{Design, Format};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Every target, in the order of `qforge-fuzz list`.
pub fn all() -> Vec<Target> {
    vec![
        Target {
            name: "spec_toml",
            about: "spec reader, TOML bytes mutated from the examples, the corpus and the error tests",
            seeds: toml_seeds,
            dictionary: spec_dictionary,
            exec: exec_spec_toml,
            timeout: Duration::from_secs(5),
        },
        Target {
            name: "spec_json",
            about: "spec reader, JSON bytes (the TOML seeds converted) mutated",
            seeds: json_seeds,
            dictionary: spec_dictionary,
            exec: exec_spec_json,
            timeout: Duration::from_secs(5),
        },
        Target {
            name: "spec_structured",
            about: "spec reader on specs generated with `arbitrary` from the bytes (TOML or JSON): strange values in a valid shape",
            seeds: random_seeds,
            dictionary: no_dictionary,
            exec: exec_spec_structured,
            timeout: Duration::from_secs(5),
        },
        Target {
            name: "csv_real",
            about: "CSV input reader, real values",
            seeds: csv_seeds,
            dictionary: csv_dictionary,
            exec: exec_csv_real,
            timeout: Duration::from_secs(5),
        },
        Target {
            name: "csv_raw",
            about: "CSV input reader, raw integer codes (--raw)",
            seeds: csv_seeds,
            dictionary: csv_dictionary,
            exec: exec_csv_raw,
            timeout: Duration::from_secs(5),
        },
        Target {
            name: "design_json",
            about: "design.json loading and validation (model crate); a valid design runs on the simulator, the compiled program and the folded schedule, all equal",
            seeds: design_seeds_cached,
            dictionary: design_dictionary,
            exec: exec_design_json,
            timeout: Duration::from_secs(5),
        },
        Target {
            name: "design_values",
            about: "design.json edited value by value (a seed design parsed, leaves replaced, arrays shortened or grown, keys dropped), so nearly every input is JSON of a design's shape",
            seeds: random_seeds,
            dictionary: no_dictionary,
            exec: exec_design_values,
            timeout: Duration::from_secs(5),
        },
        Target {
            name: "design_flow",
            about: "the whole `qforge design` flow (float reference, every realization, word lengths, verification, report, emission) on strange but valid specs; slow, so run with a small count",
            seeds: random_seeds,
            dictionary: no_dictionary,
            exec: exec_design_flow,
            timeout: Duration::from_secs(60),
        },
    ]
}

/// The target of that name.
pub fn by_name(name: &str) -> Option<Target> {
    all().into_iter().find(|t| t.name == name)
}

fn files(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|r| {
            r.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == ext))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// The raw string literals (`r#"..."#`) of a test file that look like specs.
fn inline_specs(file: &Path) -> Vec<Vec<u8>> {
    let Ok(text) = std::fs::read_to_string(file) else {
        return Vec::new();
    };
    text.split("r#\"")
        .skip(1)
        .filter_map(|s| s.split("\"#").next())
        .filter(|s| s.contains("version") && s.contains("filter"))
        .map(|s| s.as_bytes().to_vec())
        .collect()
}

/// The spec seeds: `examples/`, `../shared/spec/examples/`, `tests/data/`, every 8th
/// corpus spec, and the specs written inline in the error tests.
pub fn toml_seeds(root: &Path) -> Vec<Vec<u8>> {
    let mut paths = files(&root.join("examples"), "toml");
    paths.extend(files(&root.join("../shared/spec/examples"), "toml"));
    paths.extend(files(&root.join("tests/data"), "toml"));
    paths.extend(
        files(&root.join("tests/data/corpus/specs"), "toml")
            .into_iter()
            .step_by(8),
    );
    let mut v: Vec<Vec<u8>> = paths.iter().filter_map(|p| std::fs::read(p).ok()).collect();
    for f in [
        "gen/tests/spec_errors.rs",
        "tests/cli_errors.rs",
        "gen/tests/freq_budget.rs",
    ] {
        v.extend(inline_specs(&root.join(f)));
    }
    v
}

/// The TOML seeds as JSON (same structure), and every `.json` spec of `examples/`.
pub fn json_seeds(root: &Path) -> Vec<Vec<u8>> {
    let mut v: Vec<Vec<u8>> = toml_seeds(root)
        .iter()
        .filter_map(|t| {
            let value: toml::Value = toml::from_str(std::str::from_utf8(t).ok()?).ok()?;
            serde_json::to_vec_pretty(&value).ok()
        })
        .collect();
    v.extend(
        files(&root.join("examples"), "json")
            .iter()
            .filter_map(|p| std::fs::read(p).ok()),
    );
    v
}

/// 64 fixed random byte strings of 16 to 2048 bytes (the `arbitrary` targets read them).
pub fn random_seeds(_: &Path) -> Vec<Vec<u8>> {
    let mut r = crate::engine::Rng::new(0x5eed);
    (0..64)
        .map(|i| {
            let n = 16usize << (i % 8);
            r.bytes(n)
        })
        .collect()
}

fn no_dictionary(_: &Path) -> Vec<Vec<u8>> {
    Vec::new()
}

/// Keys and quoted values of the schema (`docs/SCHEMA.md`), and TOML/JSON punctuation.
pub fn spec_dictionary(root: &Path) -> Vec<Vec<u8>> {
    let mut v: Vec<String> = Vec::new();
    if let Ok(text) = std::fs::read_to_string(root.join("docs/SCHEMA.md")) {
        for (i, part) in text.split('`').enumerate() {
            if i % 2 == 1 && part.len() < 40 && !part.contains(' ') {
                v.push(part.to_string());
            }
        }
        for (i, part) in text.split('"').enumerate() {
            if i % 2 == 1 && part.len() < 30 && !part.contains(' ') {
                v.push(format!("\"{part}\""));
            }
        }
        for line in text.lines() {
            if let Some((k, _)) = line.split_once(" = ") {
                if !k.contains(' ') && !k.is_empty() {
                    v.push(format!("{k} = "));
                }
            }
        }
    }
    for p in [
        "[[input]]\n",
        "[[output]]\n",
        "[filter]\n",
        "[budget]\n",
        "[target]\n",
        "[[budget.response]]\n",
        "[[1.0, 2.0], [3.0]]",
        "[[0.5, 0.5]]",
        "[]",
        "[[]]",
        "\"s64.63\"",
        "\"u64.0\"",
        "\"s1.0\"",
        "\"s0.0\"",
        "\"s16.-40\"",
        "\"s16.200\"",
        "\"s65.64\"",
        "{",
        "}",
        "\"\"",
        "\"\\u0000\"",
        "\"\\ud800\"",
        "'''",
        "\"\"\"",
    ] {
        v.push(p.to_string());
    }
    v.sort();
    v.dedup();
    v.into_iter().map(String::into_bytes).collect()
}

fn spec_result(r: qforge_gen::Result<qforge_gen::spec::Spec>) -> ExecResult {
    match r {
        Ok(s) => Ok(format!("ok {}", s.filter.kind.type_name())),
        Err(e) if e.exit_code() == 2 => Ok(signature(&e.to_string())),
        Err(e) => Err(format!(
            "a reader error with exit code {}: {e}",
            e.exit_code()
        )),
    }
}

fn exec_spec_toml(b: &[u8]) -> ExecResult {
    spec_result(qforge_gen::spec::parse(
        &String::from_utf8_lossy(b),
        Path::new("fuzz.toml"),
    ))
}

fn exec_spec_json(b: &[u8]) -> ExecResult {
    spec_result(qforge_gen::spec::parse(
        &String::from_utf8_lossy(b),
        Path::new("fuzz.json"),
    ))
}

fn exec_spec_structured(b: &[u8]) -> ExecResult {
    let (text, json) = strange::spec_from_bytes(b);
    let path = if json { "strange.json" } else { "strange.toml" };
    spec_result(qforge_gen::spec::parse(&text, Path::new(path)))
}

/// CSV seeds: the first 40 rows of the committed input CSVs (`tests/data/budgets`, the
/// shared examples' references), and a few hand-made corner files.
pub fn csv_seeds(root: &Path) -> Vec<Vec<u8>> {
    let mut paths = files(&root.join("tests/data/budgets"), "csv");
    if let Ok(r) = std::fs::read_dir(root.join("../shared/spec/examples/ref")) {
        let mut dirs: Vec<PathBuf> = r.filter_map(|e| e.ok().map(|e| e.path())).collect();
        dirs.sort();
        for d in dirs {
            paths.extend(files(&d, "csv"));
        }
    }
    let mut v: Vec<Vec<u8>> = paths
        .iter()
        .filter_map(|p| std::fs::read_to_string(p).ok())
        .map(|t| {
            let mut s: String = t.lines().take(40).collect::<Vec<_>>().join("\n");
            s.push('\n');
            s.into_bytes()
        })
        .collect();
    for s in [
        "u,y\n0,0\n",
        "u\n",
        "",
        "u,y\n1,-1\n0.5,-0.5\n",
        "u,y\r\n1,2\r\n",
        "\"u\",\"y\"\n\"1\",\"2\"\n",
        "u,y\n1\n",
        "u,y\n1,2,3\n",
        "a,b,c,d,e,f,g,h\n1,2,3,4,5,6,7,8\n",
    ] {
        v.push(s.as_bytes().to_vec());
    }
    v
}

fn csv_dictionary(_: &Path) -> Vec<Vec<u8>> {
    [
        ",",
        "\n",
        "\r\n",
        "\"",
        "u",
        "y",
        "x",
        "1e308",
        "-1e308",
        "nan",
        "inf",
        "-inf",
        "0x10",
        "1_000",
        "+1",
        "-0",
        " ",
        "\t",
        "9223372036854775807",
        "-9223372036854775808",
        "18446744073709551616",
        "0.5",
        "1e-400",
    ]
    .iter()
    .map(|s| s.as_bytes().to_vec())
    .collect()
}

/// Formats given to the CSV columns by position: the limits of the IR's word lengths.
const CSV_FORMATS: &[&str] = &[
    "s16.15", "s64.63", "u8.8", "s1.0", "s24.-8", "u64.0", "s12.40", "s2.1",
];

/// The ports of a CSV input: the names of its header row (at most 8), each with a format
/// of [`CSV_FORMATS`]; an input whose first byte is a multiple of 5 gets the ports `u`, `y`
/// instead (header mismatches).
fn csv_ports(b: &[u8]) -> Vec<Column> {
    let header = b.split(|&c| c == b'\n').next().unwrap_or_default();
    let names: Vec<String> = String::from_utf8_lossy(header)
        .split(',')
        .map(|s| s.trim().trim_matches('"').to_string())
        .filter(|s| !s.is_empty())
        .take(8)
        .collect();
    let names = if names.is_empty() || b.first().is_some_and(|c| c.is_multiple_of(5)) {
        vec!["u".to_string(), "y".to_string()]
    } else {
        names
    };
    names
        .into_iter()
        .enumerate()
        .map(|(i, name)| Column {
            name,
            format: CSV_FORMATS[i % CSV_FORMATS.len()]
                .parse::<Format>()
                .expect("a valid format"),
        })
        .collect()
}

fn scratch_csv() -> PathBuf {
    let base = if Path::new("/dev/shm").is_dir() {
        PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    let id = format!("{:?}", std::thread::current().id())
        .chars()
        .filter(char::is_ascii_digit)
        .collect::<String>();
    base.join(format!("qforge-fuzz-{}-{id}.csv", std::process::id()))
}

fn exec_csv(b: &[u8], raw: bool) -> ExecResult {
    let path = scratch_csv();
    std::fs::write(&path, b).map_err(|e| format!("{}: {e}", path.display()))?;
    let ports = csv_ports(b);
    let r = csvio::read_inputs(&path, &ports, raw);
    let _ = std::fs::remove_file(&path);
    match r {
        Ok(t) => {
            if t.codes.len() != t.samples * ports.len() {
                return Err(format!(
                    "{} codes for {} samples of {} ports",
                    t.codes.len(),
                    t.samples,
                    ports.len()
                ));
            }
            for (k, c) in t.codes.iter().enumerate() {
                let f = ports[k % ports.len()].format;
                if !f.contains(*c as i128) {
                    return Err(format!(
                        "code {c} outside {f} in column {}",
                        k % ports.len()
                    ));
                }
            }
            Ok(format!("ok {}", t.samples.min(3)))
        }
        Err(e) if e.exit_code() == 2 => Ok(signature(&e.to_string())),
        Err(e) => Err(format!(
            "a reader error with exit code {}: {e}",
            e.exit_code()
        )),
    }
}

fn exec_csv_real(b: &[u8]) -> ExecResult {
    exec_csv(b, false)
}

fn exec_csv_raw(b: &[u8]) -> ExecResult {
    exec_csv(b, true)
}

/// Specs whose designs seed `design_json`: small ones, so the seeds take about a second.
const DESIGN_SEED_SPECS: &[&str] = &[
    "tests/data/synth_lp1.toml",
    "tests/data/q15_biquad.toml",
    "tests/data/freq_fir15.toml",
    "examples/complementary_1k.toml",
];

/// `design.json` seeds: a few designs made now (parallel, and folded on 1 and 2 units).
pub fn design_seeds(root: &Path) -> Vec<Vec<u8>> {
    let mut v = Vec::new();
    for s in DESIGN_SEED_SPECS {
        let Ok((spec, r)) = qforge_gen::load_reference(&root.join(s)) else {
            continue;
        };
        let Ok(o) = qforge_gen::flow::design(&spec, &r, &mut |_, _, _| {}) else {
            continue;
        };
        let d = &o.solution.design;
        v.push(d.to_json().into_bytes());
        for units in [1, 2] {
            let f = qforge_gen::arch::fold::fold(d, units);
            v.push(f.to_json().into_bytes());
        }
    }
    v
}

fn design_dictionary(root: &Path) -> Vec<Vec<u8>> {
    let mut v: Vec<String> = Vec::new();
    for s in design_seeds_cached(root) {
        for (i, part) in String::from_utf8_lossy(&s).split('"').enumerate() {
            if i % 2 == 1 && part.len() < 30 {
                v.push(format!("\"{part}\""));
            }
        }
    }
    for p in [
        "null",
        "true",
        "[]",
        "{}",
        "-1",
        "4294967296",
        "128",
        "129",
        "{\"State\": 0}",
    ] {
        v.push(p.to_string());
    }
    v.sort();
    v.dedup();
    v.into_iter().map(String::into_bytes).collect()
}

/// [`design_seeds`], made once per process.
pub fn design_seeds_cached(root: &Path) -> Vec<Vec<u8>> {
    static CACHE: std::sync::OnceLock<Vec<Vec<u8>>> = std::sync::OnceLock::new();
    CACHE.get_or_init(|| design_seeds(root)).clone()
}

fn exec_design_json(b: &[u8]) -> ExecResult {
    let d = match Design::from_json(&String::from_utf8_lossy(b)) {
        Ok(d) => d,
        Err(e) => return Ok(signature(&e.to_string())),
    };
    run_design(&d)?;
    Ok(format!(
        "valid {} {} {}",
        d.architecture(),
        d.states.len().min(4),
        d.sums.len().min(8)
    ))
}

/// A validated design must run: the simulator, the compiled program and (folded) the
/// schedule's register-level execution agree on 48 samples of full-range noise, and every
/// backend renders it.
fn run_design(d: &Design) -> Result<(), String> {
    let formats: Vec<Format> = d.inputs.iter().map(|p| p.format).collect();
    let codes = qforge_gen::check::measure::uniform_noise(&formats, 48, 7);
    let mut sim = qforge_model::Simulator::new(d)
        .map_err(|e| format!("simulator refuses a validated design: {e}"))?;
    let want = sim.run(&codes).map_err(|e| format!("simulator: {e}"))?;
    let mut comp = d
        .compile()
        .map_err(|e| format!("compile refuses a validated design: {e}"))?;
    let mut got = vec![0i64; want.len()];
    comp.process(&codes, &mut got)
        .map_err(|e| format!("compiled: {e}"))?;
    if got != want {
        return Err("the compiled program differs from the simulator".into());
    }
    if let Some(s) = &d.schedule {
        if qforge_model::run_folded(d, s, &codes) != want {
            return Err("the folded schedule differs from the simulator".into());
        }
    }
    match qforge_gen::emit::emit_all(d, "qforge-fuzz") {
        // A name no backend can use is refused with a clear error (exit 2).
        Err(e) if e.exit_code() != 2 => Err(format!("emit: exit code {}: {e}", e.exit_code())),
        _ => Ok(()),
    }
}

/// Values a mutated leaf may take: limits of the IR's integer fields and of `i64`/`f64`, and
/// the shapes an editor leaves behind.
fn extreme_value(pick: u8) -> serde_json::Value {
    use serde_json::json;
    match pick % 16 {
        0 => json!(0),
        1 => json!(-1),
        2 => json!(1),
        3 => json!(63),
        4 => json!(64),
        5 => json!(127),
        6 => json!(128),
        7 => json!(u32::MAX),
        8 => json!(i64::MAX),
        9 => json!(i64::MIN),
        10 => json!(1.5),
        11 => json!(-1e300),
        12 => json!(null),
        13 => json!(""),
        14 => json!([]),
        _ => json!({}),
    }
}

/// The leaves and containers of `v`, as JSON pointers, in document order.
fn json_paths(v: &serde_json::Value, at: String, out: &mut Vec<String>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                let p = format!("{at}/{}", k.replace('~', "~0").replace('/', "~1"));
                out.push(p.clone());
                json_paths(x, p, out);
            }
        }
        serde_json::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                let p = format!("{at}/{i}");
                out.push(p.clone());
                json_paths(x, p, out);
            }
        }
        _ => {}
    }
}

/// A number of the same kind as `v` (integers stay integers): the limits of the IR's integer
/// fields, of `i64` and of `f64`.
fn extreme_number(v: &serde_json::Value, pick: u8) -> serde_json::Value {
    use serde_json::json;
    if v.is_f64() {
        return [
            json!(0.0),
            json!(-0.0),
            json!(1e-300),
            json!(-1e300),
            json!(0.5),
        ][usize::from(pick) % 5]
            .clone();
    }
    [
        json!(0),
        json!(-1),
        json!(1),
        json!(31),
        json!(32),
        json!(63),
        json!(64),
        json!(127),
        json!(128),
        json!(255),
        json!(256),
        json!(65535),
        json!(u32::MAX),
        json!(i64::MAX),
        json!(i64::MIN),
    ][usize::from(pick) % 15]
        .clone()
}

/// One edit of the value at `path`, chosen by `op` and `arg`. Most edits keep the value's
/// type (a number stays a number, a string becomes another string of the document), so the
/// edited text still deserializes and reaches validation; one in eight changes its type.
fn edit_value(doc: &mut serde_json::Value, path: &str, op: u8, arg: u8) {
    use serde_json::Value;
    // A value of the same type found elsewhere in the document (a wrong but well-formed
    // reference, name, format or sum).
    let same_type = |doc: &Value, v: &Value| -> Option<Value> {
        let mut all = Vec::new();
        json_paths(doc, String::new(), &mut all);
        // Objects of the same keys (a port for a port, a term for a term), arrays whose
        // first elements are of one type, scalars of one type.
        let shape = |x: &Value| -> String {
            match x {
                Value::Object(m) => m.keys().cloned().collect::<Vec<_>>().join(","),
                Value::Array(a) => format!("[{:?}", a.first().map(std::mem::discriminant)),
                _ => format!("{:?}", std::mem::discriminant(x)),
            }
        };
        let want = shape(v);
        let cands: Vec<&Value> = all
            .iter()
            .filter_map(|p| doc.pointer(p))
            .filter(|x| *x != v && std::mem::discriminant(*x) == std::mem::discriminant(v))
            .filter(|x| shape(x) == want)
            .collect();
        (!cands.is_empty()).then(|| cands[usize::from(arg) * 7 % cands.len()].clone())
    };
    let Some(cur) = doc.pointer(path).cloned() else {
        return;
    };
    let new = match (op % 8, &cur) {
        // A small step of an integer (the off-by-one an editor makes).
        (0..=2, Value::Number(n)) if n.is_i64() || n.is_u64() => {
            let i = n.as_i64().unwrap_or(i64::MAX);
            Some(Value::from(i.saturating_add(i64::from(arg % 5) - 2)))
        }
        (0..=3, Value::Number(_)) => Some(extreme_number(&cur, arg)),
        (0..=3, Value::Bool(b)) => Some(Value::Bool(!b)),
        (0..=3, _) => same_type(doc, &cur),
        // Arrays: drop, duplicate or swap elements; objects: drop a key.
        (4, Value::Array(a)) if !a.is_empty() => {
            let mut a = a.clone();
            a.remove(usize::from(arg) % a.len());
            Some(Value::Array(a))
        }
        (5, Value::Array(a)) if !a.is_empty() => {
            let mut a = a.clone();
            a.push(a[usize::from(arg) % a.len()].clone());
            Some(Value::Array(a))
        }
        (6, Value::Array(a)) if a.len() > 1 => {
            let mut a = a.clone();
            let n = a.len();
            let i = usize::from(arg) % n;
            a.swap(i, (i + 1) % n);
            Some(Value::Array(a))
        }
        (6, Value::Object(m)) if !m.is_empty() => {
            let mut m = m.clone();
            let k = m.keys().nth(usize::from(arg) % m.len()).cloned();
            if let Some(k) = k {
                m.remove(&k);
            }
            Some(Value::Object(m))
        }
        (4..=6, _) => same_type(doc, &cur),
        _ => Some(extreme_value(arg)),
    };
    if let (Some(new), Some(v)) = (new, doc.pointer_mut(path)) {
        *v = new;
    }
}

/// `design.json` edited at the value level: the first byte picks a seed design and the
/// number of edits, each following group of four bytes one edit (where, which, with what), so the input stays JSON
/// of a design's shape and reaches validation and the models instead of the JSON parser.
fn exec_design_values(b: &[u8]) -> ExecResult {
    match design_values_text(b)? {
        Some(text) => exec_design_json(text.as_bytes()),
        None => Ok("no-seed".into()),
    }
}

/// The design.json text a `design_values` input stands for (`None`: no seed design).
pub fn design_values_text(b: &[u8]) -> Result<Option<String>, String> {
    let seeds = design_seeds_cached(&crate::repo_root());
    if seeds.is_empty() || b.is_empty() {
        return Ok(None);
    }
    // The low six bits pick the seed, the high two the number of edits (1 to 4: each edit
    // has a fair chance to make the design invalid, so few edits reach the models more).
    let seed = &seeds[usize::from(b[0] & 63) % seeds.len()];
    let edits = 1 + usize::from(b[0] >> 6);
    let Ok(mut doc) = serde_json::from_slice::<serde_json::Value>(seed) else {
        return Err("a seed design is not JSON".into());
    };
    for e in b[1..].chunks_exact(4).take(edits) {
        let mut paths = Vec::new();
        json_paths(&doc, String::new(), &mut paths);
        if paths.is_empty() {
            break;
        }
        let at = (usize::from(e[0]) << 8 | usize::from(e[1])) % paths.len();
        edit_value(&mut doc, &paths[at], e[2], e[3]);
    }
    Ok(Some(doc.to_string()))
}

fn exec_design_flow(b: &[u8]) -> ExecResult {
    let (text, json) = strange::spec_from_bytes(b);
    let path = Path::new(if json { "strange.json" } else { "strange.toml" });
    let spec = match qforge_gen::spec::parse(&text, path) {
        Ok(s) => s,
        Err(e) if e.exit_code() == 2 => {
            return Ok(format!("refused-spec {}", signature(&e.to_string())))
        }
        Err(e) => return Err(format!("spec: exit code {}: {e}", e.exit_code())),
    };
    let reference = match qforge_gen::reference::float_reference::float_reference(&spec) {
        Ok(r) => r,
        Err(e) if e.exit_code() == 2 => {
            return Ok(format!("refused-reference {}", signature(&e.to_string())))
        }
        Err(e) => return Err(format!("float reference: exit code {}: {e}", e.exit_code())),
    };
    let o = match qforge_gen::flow::design(&spec, &reference, &mut |_, _, _| {}) {
        Ok(o) => o,
        Err(e) if e.exit_code() == 2 => {
            return Ok(format!("refused-design {}", signature(&e.to_string())))
        }
        Err(qforge_gen::Error::CheckFailed(m)) => return Ok(format!("not-met {}", signature(&m))),
        Err(e) => {
            return Err(format!(
                "design: exit code {}: {e}\nspec:\n{text}",
                e.exit_code()
            ))
        }
    };
    let report = qforge_gen::report::design_folder::build(&spec, &o);
    let d = &o.solution.design;
    d.validate()
        .map_err(|e| format!("the designed IR does not validate: {e}"))?;
    let back = Design::from_json(&d.to_json())
        .map_err(|e| format!("design.json does not load back: {e}"))?;
    if back.to_json() != d.to_json() {
        return Err("design.json does not round-trip".into());
    }
    run_design(d)?;
    let _ = qforge_gen::report::design_folder::markdown(&report, &o);
    Ok(format!(
        "designed {} {} {}",
        report.realization, report.architecture, report.verified
    ))
}
