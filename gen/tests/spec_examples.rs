//! Every example spec of the repository loads, and equals the shared copy when present.

use qforge_gen::spec::{load, Covariance, FilterKind};
use qforge_model::Format;
use std::path::{Path, PathBuf};

const EXAMPLES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples");
const SHARED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/spec/examples");

fn specs(dir: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("examples dir")
        .map(|e| e.expect("dir entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn all_examples_load() {
    let files = specs(EXAMPLES);
    assert!(files.len() >= 10, "{files:?}");
    for f in &files {
        let s = load(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert_eq!(
            Some(s.name.as_str()),
            f.file_stem().and_then(|n| n.to_str())
        );
        assert!(!s.source.spans.is_empty());
    }
}

#[test]
fn examples_equal_shared_copies() {
    let shared = Path::new(SHARED);
    if !shared.is_dir() {
        eprintln!("{SHARED} not present; skipped");
        return;
    }
    for f in specs(EXAMPLES) {
        let name = f.file_name().expect("file name");
        let ours = std::fs::read_to_string(&f).expect("read");
        let theirs = std::fs::read_to_string(shared.join(name)).expect("shared copy exists");
        assert_eq!(ours, theirs, "{} differs from the shared copy", f.display());
    }
}

fn example(name: &str) -> qforge_gen::spec::Spec {
    load(&Path::new(EXAMPLES).join(format!("{name}.toml"))).expect("loads")
}

#[test]
fn kalman_fusion_values() {
    let s = example("kalman_fusion_gmr_sg");
    let FilterKind::Kalman(k) = &s.filter.kind else {
        panic!("not kalman")
    };
    let Covariance::Matrix(r) = &k.r else {
        panic!("r not a matrix")
    };
    assert_eq!(r.shape(), (2, 2));
    assert_eq!(r[(1, 1)], 3.79e-3);
    assert_eq!(k.q, Covariance::Scalar(5e-4));
    assert_eq!(k.e.shape(), (1, 3));
    assert_eq!(k.c.shape(), (2, 3));
    assert_eq!(k.g, k.b);
    assert_eq!(s.inputs.len(), 3);
    assert_eq!(s.source.spans.get("filter.r"), Some(&(48, 5)));
}

#[test]
fn stm32_and_h2_values() {
    let s = example("stm32_kalman6");
    assert_eq!(s.inputs[0].format, Format::s(12, 11));
    assert_eq!(s.inputs[1].format, Format::s(16, 15));
    assert!(
        matches!(&s.filter.kind, FilterKind::StateSpace { a, b, .. } if a.shape() == (6, 6) && b.shape() == (6, 2))
    );
    assert!(s.filter.discretization.is_none());

    let h = example("h2_fusion_dyn");
    assert_eq!(h.target.multiplier, (18, 27));
    assert_eq!(h.outputs[0].format, None);
    assert_eq!(h.sample_rate_hz, 500000.0);

    let c = example("compensator_g4");
    assert!(matches!(
        c.filter.discretization,
        Some(qforge_gen::spec::Discretization::Tustin { prewarp_hz: Some(p) }) if p == 1000.0
    ));
    assert_eq!(c.target, qforge_gen::spec::Target::default());
    assert!(c.description.len() > 10);
}
