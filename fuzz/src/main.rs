//! `qforge-fuzz`: runs a fuzz target of qforge (see the crate docs and README "Fuzzing").

use clap::{Parser, Subcommand};
use qforge_fuzz::engine::{self, Config};
use qforge_fuzz::targets;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "qforge-fuzz",
    about = "Fuzz targets of qforge (stable toolchain, in process)"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// List the targets.
    List,
    /// Run a target (or `all`): the seeds once, then mutants.
    Run {
        /// Target name, or `all` (every target but design_flow).
        target: String,
        /// Executions (seeds included).
        #[arg(long, default_value_t = 100_000)]
        execs: u64,
        /// Seed of the mutation engine.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Where findings are written (one file per distinct finding).
        #[arg(long, default_value = "target/fuzz/findings")]
        findings: PathBuf,
        /// Time limit of one execution in seconds (default: the target's).
        #[arg(long)]
        timeout: Option<f64>,
        /// Resident memory limit in MiB.
        #[arg(long, default_value_t = 2048)]
        memory_mb: u64,
    },
    /// Print the spec that the `arbitrary` targets (spec_structured, design_flow) make of
    /// an input file (write it to a .toml or .json file and run `qforge design` on it).
    Spec {
        /// Input file.
        file: PathBuf,
        /// Print the design.json a `design_values` input stands for instead.
        #[arg(long)]
        design_values: bool,
    },
    /// Run inputs (files) through a target once each and print what happened.
    Replay {
        /// Target name.
        target: String,
        /// Input files.
        files: Vec<PathBuf>,
    },
}

fn main() -> ExitCode {
    match Cli::parse().command {
        Cmd::List => {
            for t in targets::all() {
                println!("{:<16} {}", t.name, t.about);
            }
            ExitCode::SUCCESS
        }
        Cmd::Run {
            target,
            execs,
            seed,
            findings,
            timeout,
            memory_mb,
        } => {
            let list: Vec<_> = if target == "all" {
                targets::all()
                    .into_iter()
                    .filter(|t| t.name != "design_flow")
                    .collect()
            } else {
                match targets::by_name(&target) {
                    Some(t) => vec![t],
                    None => {
                        eprintln!("error: no target `{target}` (qforge-fuzz list)");
                        return ExitCode::from(2);
                    }
                }
            };
            let mut bad = false;
            for t in &list {
                let mut cfg = Config::new(&qforge_fuzz::repo_root(), execs);
                cfg.seed = seed;
                cfg.findings = Some(findings.clone());
                cfg.timeout = timeout.map(Duration::from_secs_f64);
                cfg.memory_limit = memory_mb << 20;
                cfg.verbose = true;
                let s = engine::run(t, &cfg);
                println!(
                    "{}: {} executions in {:.1} s ({:.0}/s), {} seeds, corpus {}, {} signatures, slowest {:.3} s, {} findings",
                    s.target,
                    s.execs,
                    s.seconds,
                    s.execs as f64 / s.seconds.max(1e-9),
                    s.seeds,
                    s.corpus,
                    s.signatures,
                    s.slowest,
                    s.findings.len()
                );
                let classes: Vec<String> = s
                    .classes
                    .iter()
                    .take(if std::env::var_os("QFORGE_FUZZ_SIGNATURES").is_some() {
                        30
                    } else {
                        8
                    })
                    .map(|(c, n)| format!("{c} {n}"))
                    .collect();
                println!("  outcomes: {}", classes.join("; "));
                for f in &s.findings {
                    bad = true;
                    println!(
                        "  {}: {}{}",
                        f.kind,
                        f.message,
                        f.file
                            .as_ref()
                            .map_or(String::new(), |p| format!(" ({})", p.display()))
                    );
                }
            }
            if bad {
                ExitCode::from(1)
            } else {
                ExitCode::SUCCESS
            }
        }
        Cmd::Spec {
            file,
            design_values: true,
        } => match std::fs::read(&file).map(|b| targets::design_values_text(&b)) {
            Ok(Ok(Some(text))) => {
                println!("{text}");
                ExitCode::SUCCESS
            }
            Ok(Ok(None)) => {
                eprintln!("error: {}: no seed design", file.display());
                ExitCode::from(2)
            }
            Ok(Err(e)) => {
                eprintln!("error: {}: {e}", file.display());
                ExitCode::from(1)
            }
            Err(e) => {
                eprintln!("error: {}: {e}", file.display());
                ExitCode::from(2)
            }
        },
        Cmd::Spec { file, .. } => match std::fs::read(&file) {
            Ok(b) => {
                let (text, json) = qforge_fuzz::strange::spec_from_bytes(&b);
                eprintln!("({})", if json { "JSON" } else { "TOML" });
                println!("{text}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {}: {e}", file.display());
                ExitCode::from(2)
            }
        },
        Cmd::Replay { target, files } => {
            let Some(t) = targets::by_name(&target) else {
                eprintln!("error: no target `{target}` (qforge-fuzz list)");
                return ExitCode::from(2);
            };
            let mut bad = false;
            for f in &files {
                let input = match std::fs::read(f) {
                    Ok(b) => b,
                    Err(e) => {
                        eprintln!("error: {}: {e}", f.display());
                        return ExitCode::from(2);
                    }
                };
                match engine::run_one(&t, &input) {
                    Ok(sig) => println!("{}: ok: {sig}", f.display()),
                    Err((kind, m)) => {
                        bad = true;
                        println!("{}: {kind}: {m}", f.display());
                    }
                }
            }
            if bad {
                ExitCode::from(1)
            } else {
                ExitCode::SUCCESS
            }
        }
    }
}
