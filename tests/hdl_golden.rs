//! `hdl/<example>/` holds the generated Verilog, VHDL and C of every shared example,
//! committed so that review sees what a change did to the hardware. This test regenerates
//! them and fails on any difference. To accept a change: `QFORGE_BLESS=1 cargo test --test
//! hdl_golden`, then review `git diff hdl/`.

mod common;
use common::*;

fn regenerate(name: &str) -> Vec<(String, String)> {
    let spec_path = root().join("examples").join(format!("{name}.toml"));
    let (spec, reference) = qforge_gen::load_reference(&spec_path).unwrap();
    let outcome = qforge_gen::flow::design(&spec, &reference, &mut |_, _, _| {}).unwrap();
    let command = format!("qforge design examples/{name}.toml --out out/{name}");
    let files = qforge_gen::emit::emit_all(&outcome.solution.design, &command).unwrap();
    // The synthesizable sources and the C library; test benches and harnesses are not kept.
    files
        .into_iter()
        .filter_map(|f| {
            let file = f.path.file_name()?.to_str()?.to_string();
            let keep = [
                format!("{name}.v"),
                format!("{name}.vhd"),
                format!("{name}.c"),
                format!("{name}.h"),
            ];
            keep.contains(&file).then_some((file, f.contents))
        })
        .collect()
}

#[test]
fn committed_hdl_matches_the_generator() {
    let bless = std::env::var_os("QFORGE_BLESS").is_some();
    let mut stale = Vec::new();
    for name in example_names() {
        let files = regenerate(&name);
        assert_eq!(
            files.len(),
            4,
            "{name}: expected .v, .vhd, .c, .h, got {:?}",
            files.iter().map(|f| &f.0).collect::<Vec<_>>()
        );
        let dir = root().join("hdl").join(&name);
        for (file, contents) in files {
            let path = dir.join(&file);
            if bless {
                std::fs::create_dir_all(&dir).unwrap();
                std::fs::write(&path, &contents).unwrap();
            } else if std::fs::read_to_string(&path).ok().as_deref() != Some(contents.as_str()) {
                stale.push(path.display().to_string());
            }
        }
    }
    assert!(
        stale.is_empty(),
        "generated code differs from the committed copy (review, then bless with QFORGE_BLESS=1 cargo test --test hdl_golden):\n  {}",
        stale.join("\n  ")
    );
}
