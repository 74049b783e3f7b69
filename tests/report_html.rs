//! `report.html` in a real browser (headless chromium, which `scripts/test-all.sh` installs):
//! it is one self-contained file (inline CSS and SVG, no scripts, no external references),
//! renders without console errors, has real tables and a glossary, and shows the summary in
//! the first screen. `qforge verify` and `qforge synth` rewrite it from `report.json`; the
//! rewrite is checked here without the tools (the same function, on a `report.json` carrying
//! their keys).

mod common;

use std::path::Path;
use std::process::Command;

/// The first screen of the checks: a 1280 x 800 window.
const SCREEN: (u32, u32) = (1280, 800);

/// Runs headless chromium on `page` with `args`; returns (stdout, stderr).
fn chromium(page: &Path, args: &[&str]) -> (String, String) {
    let size = format!("--window-size={},{}", SCREEN.0, SCREEN.1);
    let out = Command::new("chromium")
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--enable-logging=stderr",
            "--v=0",
            &size,
        ])
        .args(args)
        .arg(format!("file://{}", page.display()))
        .output()
        .expect("chromium is not installed: run scripts/test-all.sh (apt-get install chromium)");
    assert!(
        out.status.success(),
        "chromium failed on {}: {}",
        page.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The console messages (errors, uncaught exceptions, failed loads) chromium logged.
fn console_lines(stderr: &str) -> Vec<&str> {
    stderr
        .lines()
        .filter(|l| {
            l.contains(":CONSOLE") || l.contains("Uncaught") || l.contains("Failed to load")
        })
        .collect()
}

/// The page with a script that records the summary's bottom edge (CSS pixels) in
/// `data-summary-bottom`, rendered with `--dump-dom`: the value.
fn summary_bottom(html: &str, dir: &Path) -> f64 {
    let probe = dir.join("probe.html");
    let script = "<script>document.body.dataset.summaryBottom = \
                  document.getElementById('summary').getBoundingClientRect().bottom;</script>";
    std::fs::write(&probe, html.replace("</body>", &format!("{script}</body>"))).unwrap();
    let (dom, err) = chromium(&probe, &["--dump-dom"]);
    assert!(console_lines(&err).is_empty(), "{}", err);
    let key = "data-summary-bottom=\"";
    let at = dom.find(key).expect("the probe script did not run") + key.len();
    let end = dom[at..].find('"').unwrap() + at;
    dom[at..end].parse().unwrap()
}

fn check_page(dir: &Path) -> String {
    let page = dir.join("report.html");
    let html = std::fs::read_to_string(&page).unwrap();
    let report = common::read_json(&dir.join("report.json"));
    // Self-contained: no scripts, stylesheets, images or frames from elsewhere.
    for bad in ["<script", "<link", "<img", "<iframe", "src=", "url("] {
        assert!(!html.contains(bad), "report.html contains `{bad}`");
    }
    let plots = report["plots"].as_array().expect("report.json plots").len();
    assert!(plots >= 3, "{plots} plots");
    assert_eq!(
        html.matches("<svg").count(),
        plots,
        "one inline SVG per plot"
    );
    // Real tables, no Markdown left.
    assert!(html.matches("<table>").count() >= 8);
    assert!(!html.contains("|---|") && !html.contains("**"));
    // The summary first, the glossary's terms.
    let summary = html.find("id=\"summary\"").expect("summary");
    assert!(summary < html.find("<h2").unwrap());
    for term in ["deadband", "drift", "margin"] {
        assert!(
            html.contains(&format!("<dt>{term}</dt>")),
            "glossary: {term}"
        );
    }
    // Rendered by chromium: the DOM has the summary and every table, and no console error.
    let (dom, err) = chromium(&page, &["--dump-dom"]);
    assert!(
        console_lines(&err).is_empty(),
        "console: {:?}",
        console_lines(&err)
    );
    assert!(dom.contains("budget met (on every stimulus)"));
    assert_eq!(
        dom.matches("<table>").count(),
        html.matches("<table>").count()
    );
    let bottom = summary_bottom(&html, dir);
    assert!(
        bottom > 100.0 && bottom <= SCREEN.1 as f64,
        "the summary ends at {bottom} px, outside the first {} px",
        SCREEN.1
    );
    let shot = dir.join("first-screen.png");
    chromium(&page, &[&format!("--screenshot={}", shot.display())]);
    assert!(std::fs::metadata(&shot).unwrap().len() > 10_000);
    html
}

#[test]
fn report_html_renders_with_the_summary_in_the_first_screen() {
    let d = common::design_example("compensator_g4", &[]);
    check_page(&d.dir);
}

/// The console check can fail: a page with a console error and an exception is caught.
#[test]
fn console_check_sees_errors() {
    let tmp = common::tempdir();
    let page = tmp.path().join("bad.html");
    std::fs::write(
        &page,
        "<!DOCTYPE html><html><body><script>console.error('qforge-probe'); nope();</script></body></html>",
    )
    .unwrap();
    let (_, err) = chromium(&page, &["--dump-dom"]);
    let lines = console_lines(&err);
    assert!(lines.iter().any(|l| l.contains("qforge-probe")), "{err}");
    assert!(lines.iter().any(|l| l.contains("Uncaught")), "{err}");
}

/// What `qforge verify` and `qforge synth` add to `report.json` appears in `report.md` and in
/// the summary of `report.html` after the rewrite; the rest of `report.md` is unchanged.
#[test]
fn verify_and_synth_results_reach_the_report() {
    let d = common::design_example("compensator_g4", &[]);
    let md_before = std::fs::read_to_string(d.dir.join("report.md")).unwrap();
    let path = d.dir.join("report.json");
    let mut r = common::read_json(&path);
    r["cosimulation"] = serde_json::json!({
        "runs": 3, "passed": 2, "lint_warnings": 0, "notes": [],
        "backends": {
            "icarus": { "runs": 2, "passed": 2 },
            "ghdl": { "runs": 1, "passed": 0, "first_failure": "FAIL ghdl noise/gaps sample 7" }
        }
    });
    r["synthesis"] = serde_json::json!({
        "ice40": { "sb_mac16": 7, "luts": 210, "flip_flops": 57, "carries": 101,
                   "fmax_mhz": 28.87, "max_sample_rate_hz": 28.87e6, "device": "iCE40 UP5K SG48" }
    });
    std::fs::write(&path, serde_json::to_string_pretty(&r).unwrap()).unwrap();
    qforge_gen::report::render::rewrite(&d.dir).unwrap();
    let md = std::fs::read_to_string(d.dir.join("report.md")).unwrap();
    let plots_at = md_before.find("\n## Plots").unwrap();
    assert!(
        md.starts_with(&md_before[..plots_at]),
        "report.md changed before the new sections"
    );
    assert!(
        md.contains("| ghdl | 1 | 0 | FAIL ghdl noise/gaps sample 7 |"),
        "{md}"
    );
    assert!(md.contains("| iCE40 | 7 | 210 | 57 | 101 | 28.87 | 28.8700 | iCE40 UP5K SG48 |"));
    assert!(md.ends_with(&md_before[plots_at..]));
    let html = std::fs::read_to_string(d.dir.join("report.html")).unwrap();
    let summary = &html[html.find("id=\"summary\"").unwrap()..html.find("</section>").unwrap()];
    assert!(
        summary.contains(
            "<div class=\"bad\"><dt>Co-simulation</dt><dd>FAIL 2 of 3 runs: \
             <strong>ghdl 0/1</strong>, icarus 2/2</dd>"
        ),
        "{summary}"
    );
    assert!(summary.contains("<dt>iCE40 LUTs / FFs</dt><dd>210 / 57 (7 DSP)</dd>"));
    assert!(summary.contains("28.87 MHz placed on iCE40 UP5K SG48; sample rate 28.8700 MHz"));
}
