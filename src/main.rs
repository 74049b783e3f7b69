//! `qforge`: float filter designs to bit-exact fixed-point hardware.
//!
//! A thin command line over `qforge-gen` and `qforge-model`. Only this file decides exit
//! codes: 0 success, 1 a failed check, 2 bad input, usage or an impossible budget.

use clap::{Parser, Subcommand};
use qforge_gen::{Error, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "qforge",
    version,
    about = "Float filter designs to bit-exact fixed-point hardware (spec -> quantized datapath -> bit-true model)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Validate a spec file (TOML or JSON) and its float design; nothing else.
    Check {
        /// The spec file.
        spec: PathBuf,
        /// Print the result (or the error) as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Show the discrete float reference: matrices, poles, DC gain, H2 and L1 norms.
    Inspect {
        /// The spec file.
        spec: PathBuf,
        /// Print one JSON object (keys a, b, c, d, poles, max_pole_radius, dc_gain, h2_norm, l1_norm, ...).
        #[arg(long)]
        json: bool,
    },
    /// Run the float reference of a spec (--float), or the bit-true model of a design folder, on a CSV.
    Simulate {
        /// A spec file (with --float) or a design folder written by `qforge design`.
        path: PathBuf,
        /// Run the float reference of the spec.
        #[arg(long)]
        float: bool,
        /// Input CSV: a header row of input port names, one row per sample.
        #[arg(long)]
        input: PathBuf,
        /// Output CSV to write (output port columns in spec order).
        #[arg(long)]
        output: PathBuf,
        /// Raw integer codes instead of real values (inputs; and outputs of the bit-true model).
        #[arg(long)]
        raw: bool,
    },
    /// Design the quantized datapath of a spec: writes DIR/design.json, report.json, report.md, vectors/.
    Design {
        /// The spec file.
        spec: PathBuf,
        /// Output folder (replaced as a whole when the design is complete).
        #[arg(long)]
        out: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Print the time of each design phase to stderr (never written to the folder).
        #[arg(long)]
        timings: bool,
        /// The FPGA clock in Hz (sets `target.clock_hz`): with it, `auto` may fold the
        /// datapath onto shared multiply-accumulate units.
        #[arg(long)]
        clock_hz: Option<f64>,
        /// Device family of the estimate (sets `target.device`; the schedule is planned
        /// for the smaller of --clock-hz and the family's measured planning fmax).
        #[arg(long, value_enum)]
        device: Option<qforge_gen::spec::Device>,
        /// The architecture (sets `target.architecture`; default `auto`).
        #[arg(long, value_enum)]
        architecture: Option<qforge_gen::spec::ArchitectureRequest>,
        /// The most DSP blocks the design may use (sets `target.dsp_blocks`).
        #[arg(long)]
        dsp_blocks: Option<u32>,
        /// Channels of the AXI4-Stream wrapper (sets `target.channels`): one parallel core
        /// serves C independent filters, the channel id in `tuser` (TDM).
        #[arg(long)]
        channels: Option<u32>,
        /// Then place and route the design (`qforge synth` on the device family) and, when
        /// the placed fmax differs from the clock it was planned for, re-plan once for the
        /// measured fmax, design again and place again; the report says so.
        #[arg(long)]
        synth: bool,
        /// Worker threads (0: one per core, at most 4); the design does not depend on it.
        #[arg(long, default_value_t = 0)]
        jobs: usize,
        /// Leave out the delta-operator realizations (delta_modal, delta_balanced,
        /// delta_sos, offered for poles near z = 1), to measure what they save.
        #[arg(long)]
        no_delta: bool,
    },
    /// Sweep the RMS budget: cost against bit-true error, optimized vs uniform (DIR/pareto.csv,
    /// pareto.svg, sensitivity.csv); a folder of specs gives one sub-folder each and a summary.
    Explore {
        /// A spec file or a folder of specs; with --merge, the shard folders to join.
        #[arg(required = true)]
        paths: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Explicit RMS budgets (comma separated) instead of the log-spaced default.
        #[arg(long, value_delimiter = ',')]
        budgets: Option<Vec<f64>>,
        /// Log-spaced budget points from 1/16 to 16 times the spec's budget.
        #[arg(long, default_value_t = qforge_gen::explore::sweep::DEFAULT_POINTS)]
        points: usize,
        /// Worker threads (0: one per core); the results do not depend on it.
        #[arg(long, default_value_t = 0)]
        jobs: usize,
        /// Run only every N-th point starting at K (K from 0), e.g. `--shard 1/3`.
        #[arg(long)]
        shard: Option<String>,
        /// Join the shard folders given as PATHS into one sweep in --out.
        #[arg(long)]
        merge: bool,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Run every backend (Icarus, Verilator, GHDL, gcc/clang) on every vector of a design folder and compare with the bit-true model.
    Verify {
        /// A design folder written by `qforge design`.
        dir: PathBuf,
        /// Your own Verilog files instead of the generated code: the module (same ports as
        /// the generated core, docs/FIXED_POINT.md) runs in the design's test bench on one
        /// simulator, every vector, both `en` modes; a top with the AXI4-Stream wrapper's
        /// ports (`--top <name>_axis`, docs/PACKAGING.md) runs in the AXI bench under random
        /// tvalid/tready instead; exit 1 on a mismatch.
        #[arg(long, num_args = 1.., value_name = "FILE")]
        rtl: Vec<PathBuf>,
        /// The top module of --rtl [default: the design's name].
        #[arg(long, requires = "rtl")]
        top: Option<String>,
        /// The simulator of --rtl.
        #[arg(long, value_enum, default_value = "icarus", requires = "rtl")]
        simulator: qforge_gen::tools::cosim::verilog::Simulator,
        /// The vectors of --rtl (`*.in.csv` with `*.out.csv`, e.g. from `qforge vectors`)
        /// [default: DIR/vectors].
        #[arg(long, requires = "rtl")]
        vectors: Option<PathBuf>,
    },
    /// Write raw test vectors of one stimulus and any length (inputs and the bit-true
    /// model's expected outputs, the format the generated benches read).
    Vectors {
        /// A design folder written by `qforge design`.
        dir: PathBuf,
        /// noise, chirp, sine (at the peak gain), step, worst (every sign-matched worst
        /// case), or a CSV of inputs (real values; raw codes with --raw).
        #[arg(long, default_value = "noise")]
        stimulus: String,
        /// Samples [default: 5 of the design's slowest time constants, at least 1024, at
        /// most 2^20].
        #[arg(long)]
        samples: Option<usize>,
        /// The input CSV of `--stimulus FILE` holds raw integer codes.
        #[arg(long)]
        raw: bool,
        /// Output folder (created; files of the same names replaced).
        #[arg(long)]
        out: PathBuf,
    },
    /// Measure the bit-true model's speed (the simulator and the compiled program, checked
    /// equal) on N samples of full-range noise (no file I/O timed).
    Bench {
        /// A design folder written by `qforge design`.
        dir: PathBuf,
        /// Samples to run.
        #[arg(long, default_value_t = 1 << 20)]
        samples: usize,
        /// Print `{"samples_per_second": ...}`.
        #[arg(long)]
        json: bool,
        /// Also time, in the same run, the emitted Rust (built with `rustc -O`), Verilator
        /// (parallel designs, when installed) and the hand-written i64 loop (the benchmark
        /// design `bench6` only), as ratios to the compiled program.
        #[arg(long)]
        compare: bool,
    },
    /// Synthesis figures of a design folder's Verilog: Yosys cell counts (iCE40 with and
    /// without DSPs, Xilinx 7 series), nextpnr-ice40 fmax of the core on an UP5K; writes
    /// hdl/<name>_ice40_top.v, hdl/<name>.sdc and report.json `synthesis`.
    Synth {
        /// A design folder written by `qforge design`.
        dir: PathBuf,
        /// Device family, or `all`.
        #[arg(long, value_enum, default_value = "all")]
        device: qforge_gen::tools::synth::Devices,
        /// Print the figures as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Noise and resolution of recorded signals: Welch PSD, cumulative noise, RMS and ±3σ
    /// resolution versus bandwidth, SNR at a tone, variability of a measured transfer function.
    Analyze {
        /// CSV with a header row, one numeric column per signal.
        #[arg(long)]
        input: PathBuf,
        /// Sample rate in Hz.
        #[arg(long)]
        rate: f64,
        /// Sensitivity S in signal units per metre (resolution = noise / S).
        #[arg(long, default_value_t = 1.0)]
        sensitivity: f64,
        /// Samples per Welch segment (Hann window).
        #[arg(long, default_value_t = qforge_gen::lab::psd_analysis::DEFAULT_SEGMENT)]
        segment: usize,
        /// Segments averaged (fewer, with a note, when the data is shorter).
        #[arg(long, default_value_t = qforge_gen::lab::psd_analysis::DEFAULT_AVERAGES)]
        averages: usize,
        /// Overlap of consecutive segments, a fraction in [0, 1).
        #[arg(long, default_value_t = qforge_gen::lab::psd_analysis::DEFAULT_OVERLAP)]
        overlap: f64,
        /// Test-tone frequency (Hz) for the SNR.
        #[arg(long)]
        tone: Option<f64>,
        /// A band LO HI (Hz): band resolution, the SNR's noise band, the variability band.
        #[arg(long, num_args = 2, value_names = ["LO", "HI"])]
        band: Option<Vec<f64>>,
        /// Two columns IN OUT of a measured transfer function (H = Pxy/Pxx), for its variability.
        #[arg(long, num_args = 2, value_names = ["IN", "OUT"])]
        transfer: Option<Vec<String>>,
        /// Only these columns (comma separated; default all).
        #[arg(long, value_delimiter = ',')]
        columns: Option<Vec<String>>,
        /// Output folder: psd.csv, resolution.csv, summary.json, SVG plots.
        #[arg(long)]
        out: PathBuf,
    },
    /// The thesis' two-sensor fusion end to end: simulated GMR and strain-gauge sensors, the
    /// fusion filter designed and run bit-true, resolution per sensor and fused.
    FusionDemo {
        /// Output folder: table.md, result.json, analysis/, design/.
        #[arg(long)]
        out: PathBuf,
        /// The fusion filter spec (two inputs, one output) [default: examples/h2_fusion_k1k2.toml].
        #[arg(long)]
        spec: Option<PathBuf>,
        /// Samples simulated.
        #[arg(long, default_value_t = 1 << 20)]
        samples: usize,
        /// Seed of the sensor noises.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Sensor model: `ideal` (y = x + N w, plant 3.36) or `dynamic` (y = S x + N w, models 3.47).
        #[arg(long, default_value = "ideal")]
        sensors: String,
        /// Trajectory amplitude in model units.
        #[arg(long, default_value_t = 0.05)]
        amplitude: f64,
        /// Samples per Welch segment of the analysis.
        #[arg(long, default_value_t = 20_000)]
        segment: usize,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let json = matches!(
        cli.command,
        Command::Check { json: true, .. } | Command::Inspect { json: true, .. }
    );
    // A panic is a qforge bug: it exits 3 with the internal-error message (the panic's
    // location is already on stderr from the default hook).
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(cli.command)))
        .unwrap_or_else(|payload| Err(Error::Internal(panic_message(payload.as_ref()))));
    match outcome {
        Ok(code) => code,
        Err(e) => {
            if json {
                println!("{}", error_json(&e));
            } else {
                eprintln!("error: {e}");
            }
            ExitCode::from(e.exit_code() as u8)
        }
    }
}

/// The text of a panic payload (`panic!` with a literal or a formatted message).
fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    match (
        payload.downcast_ref::<&str>(),
        payload.downcast_ref::<String>(),
    ) {
        (Some(s), _) => format!("panic: {s}"),
        (_, Some(s)) => format!("panic: {s}"),
        _ => "panic".to_string(),
    }
}

fn error_json(e: &Error) -> String {
    let err = match e.diagnostic() {
        Some(d) => serde_json::to_value(d).unwrap_or_default(),
        None => serde_json::json!({ "message": e.to_string() }),
    };
    serde_json::json!({ "ok": false, "exit_code": e.exit_code(), "error": err }).to_string()
}

/// Runs one command: each arm hands its arguments to the command's function.
fn run(cmd: Command) -> Result<ExitCode> {
    match cmd {
        Command::Check { spec, json } => check(&spec, json),
        Command::Inspect { spec, json } => inspect(&spec, json),
        Command::Simulate {
            path,
            float,
            input,
            output,
            raw,
        } => simulate(&path, float, &input, &output, raw),
        Command::Design {
            spec,
            out,
            quiet,
            timings,
            clock_hz,
            device,
            architecture,
            dsp_blocks,
            channels,
            synth,
            jobs,
            no_delta,
        } => {
            qforge_gen::flow::set_jobs(jobs);
            qforge_gen::realize::structures::set_delta_forms(!no_delta);
            design(
                &spec,
                &out,
                quiet,
                timings,
                &TargetArgs {
                    clock_hz,
                    device,
                    architecture,
                    dsp_blocks,
                    channels,
                },
                synth,
            )
        }
        Command::Bench {
            dir,
            samples,
            json,
            compare,
        } => bench(&dir, samples, json, compare),
        Command::Verify {
            dir,
            rtl,
            top,
            simulator,
            vectors,
        } if !rtl.is_empty() => verify_rtl(
            &dir,
            &qforge_gen::tools::cosim::verilog::Rtl {
                files: rtl,
                top,
                vectors,
            },
            simulator,
        ),
        Command::Verify { dir, .. } => verify(&dir),
        Command::Vectors {
            dir,
            stimulus,
            samples,
            raw,
            out,
        } => vectors(&dir, &stimulus, samples, raw, &out),
        Command::Synth { dir, device, json } => synth(&dir, device, json),
        Command::Explore {
            paths,
            out,
            budgets,
            points,
            jobs,
            shard,
            merge,
            quiet,
        } => explore(
            &paths,
            &out,
            merge,
            shard.as_deref(),
            ExploreArgs {
                budgets,
                points,
                jobs,
                shard: None,
                quiet,
            },
        ),
        Command::Analyze {
            input,
            rate,
            sensitivity,
            segment,
            averages,
            overlap,
            tone,
            band,
            transfer,
            columns,
            out,
        } => {
            use qforge_gen::lab::psd_analysis::{AnalyzeOptions, WelchOptions};
            let opts = AnalyzeOptions {
                rate,
                sensitivity,
                welch: WelchOptions {
                    segment,
                    averages,
                    overlap,
                },
                tone,
                band: band.map(|b| (b[0], b[1])),
                transfer: transfer.map(|t| (t[0].clone(), t[1].clone())),
                columns,
            };
            analyze(&input, &opts, &out)
        }
        Command::FusionDemo {
            out,
            spec,
            samples,
            seed,
            sensors,
            amplitude,
            segment,
        } => {
            let spec = spec.unwrap_or_else(default_fusion_spec);
            let mut o = qforge_gen::lab::fusion_demo::DemoOptions::new(spec);
            o.samples = samples;
            o.seed = seed;
            o.amplitude = amplitude;
            o.welch.segment = segment;
            o.sensors = parse_sensors(&sensors)?;
            fusion_demo(&o, &out)
        }
    }
}

/// `qforge check`: the spec and its float design, validated.
fn check(spec: &Path, json: bool) -> Result<ExitCode> {
    let (s, r) = qforge_gen::load_reference(spec)?;
    let radius = r.ss.max_pole_radius().unwrap_or(f64::NAN);
    if json {
        let v = serde_json::json!({
            "ok": true,
            "file": spec.display().to_string(),
            "name": s.name,
            "filter_type": s.filter.kind.type_name(),
            "n_states": r.ss.n_states(),
            "max_pole_radius": radius,
        });
        println!("{v}");
    } else {
        println!(
            "{}: ok: `{}` ({}), {} states, {} inputs, {} outputs, max pole radius {:.9}",
            spec.display(),
            s.name,
            s.filter.kind.type_name(),
            r.ss.n_states(),
            s.inputs.len(),
            s.outputs.len(),
            radius
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `qforge inspect`: the discrete float reference.
fn inspect(spec: &Path, json: bool) -> Result<ExitCode> {
    let (s, r) = qforge_gen::load_float_reference(spec)?;
    let i = qforge_gen::analyze::inspect::inspect(&s, &r)?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&i)
                .map_err(|e| Error::Internal(format!("inspection serialization: {e}")))?
        );
    } else {
        print!("{}", qforge_gen::analyze::inspect::render_text(&i));
    }
    Ok(ExitCode::SUCCESS)
}

/// `qforge simulate`: the float reference of a spec (`--float`) or the bit-true model of
/// a design folder on a CSV of inputs.
fn simulate(path: &Path, float: bool, input: &Path, output: &Path, raw: bool) -> Result<ExitCode> {
    let summary = if float {
        if path.is_dir() {
            return Err(Error::Usage(format!(
                "{}: --float runs the float reference of a spec file; give the spec, or drop --float to run the design's bit-true model",
                path.display()
            )));
        }
        let (s, r) = qforge_gen::load_float_reference(path)?;
        qforge_gen::check::simulate::float(&s, &r, input, output, raw)?
    } else {
        if !is_design_dir(path) {
            return Err(Error::Usage(format!(
                "{}: not a design folder (no design.json); to run the float reference of a spec pass --float, or create a design with `qforge design SPEC --out DIR`",
                path.display()
            )));
        }
        let d = qforge_gen::check::simulate::load_design(path)?;
        qforge_gen::check::simulate::bit_true(&d, input, output, raw)?
    };
    let sat: Vec<String> = summary
        .saturated_inputs
        .iter()
        .filter(|(_, n)| *n > 0)
        .map(|(p, n)| format!("{p}: {n}"))
        .collect();
    eprintln!(
        "{} samples -> {}; inputs saturated on conversion: {}{}",
        summary.samples,
        output.display(),
        if sat.is_empty() {
            "none".to_string()
        } else {
            sat.join(", ")
        },
        if float {
            String::new()
        } else {
            format!("; datapath overflow events: {}", summary.overflow_events)
        }
    );
    Ok(ExitCode::SUCCESS)
}

/// `qforge explore`: merge shard folders (`--merge`), or sweep one spec or a folder of
/// specs; `shard` is the unparsed `--shard K/N`.
fn explore(
    paths: &[PathBuf],
    out: &Path,
    merge: bool,
    shard: Option<&str>,
    mut args: ExploreArgs,
) -> Result<ExitCode> {
    if merge {
        let sweep = qforge_gen::explore::sweep::merge(paths)?;
        qforge_gen::explore::sweep::write_dir(out, &sweep)?;
        println!(
            "{}: merged {} folders, {} points -> {}/pareto.csv",
            sweep.name,
            paths.len(),
            sweep.budgets.len(),
            out.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let [path] = paths else {
        return Err(Error::Usage(
            "explore: give one spec file or one folder of specs (or --merge DIR1 DIR2 ...)".into(),
        ));
    };
    args.shard = shard
        .map(qforge_gen::explore::sweep::Shard::parse)
        .transpose()?;
    if path.is_dir() {
        explore_batch(path, out, &args)
    } else {
        explore_one(path, out, out, &args).map(|_| ExitCode::SUCCESS)
    }
}

/// `qforge analyze`: Welch PSD, resolution and transfer-function variability of a CSV.
fn analyze(
    input: &Path,
    opts: &qforge_gen::lab::psd_analysis::AnalyzeOptions,
    out: &Path,
) -> Result<ExitCode> {
    use qforge_gen::lab::psd_analysis;
    let summary = psd_analysis::analyze_file(input, opts, out)?;
    print!("{}", psd_analysis::render_text(&summary));
    Ok(ExitCode::SUCCESS)
}

/// `--sensors ideal|dynamic`.
fn parse_sensors(s: &str) -> Result<qforge_gen::lab::fusion_demo::SensorModel> {
    use qforge_gen::lab::fusion_demo::SensorModel;
    match s {
        "ideal" => Ok(SensorModel::Ideal),
        "dynamic" => Ok(SensorModel::Dynamic),
        other => Err(Error::Usage(format!(
            "--sensors {other}: use `ideal` or `dynamic`"
        ))),
    }
}

/// `qforge fusion-demo`: the thesis' two-sensor fusion end to end.
fn fusion_demo(o: &qforge_gen::lab::fusion_demo::DemoOptions, out: &Path) -> Result<ExitCode> {
    use qforge_gen::lab::fusion_demo;
    let r = fusion_demo::run(o, out)?;
    print!("{}", fusion_demo::render_table(&r));
    println!(
        "wrote {}/{{table.md, result.json, analysis/, design/}}",
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// `qforge design` options that set `[target]` fields from the command line.
struct TargetArgs {
    clock_hz: Option<f64>,
    device: Option<qforge_gen::spec::Device>,
    architecture: Option<qforge_gen::spec::ArchitectureRequest>,
    dsp_blocks: Option<u32>,
    channels: Option<u32>,
}

impl TargetArgs {
    /// Applies the options to a spec's target (the command line wins over the spec).
    fn apply(&self, t: &mut qforge_gen::spec::Target) -> Result<()> {
        if let Some(f) = self.clock_hz {
            if !(f.is_finite() && f > 0.0) {
                return Err(Error::Usage(format!(
                    "--clock-hz {f}: give the FPGA clock in Hz as a positive number, e.g. 100e6"
                )));
            }
            t.clock_hz = Some(f);
        }
        if let Some(dev) = self.device {
            if t.device != Some(dev) {
                t.multiplier = dev.multiplier();
            }
            t.device = Some(dev);
        }
        if let Some(a) = self.architecture {
            t.architecture = a;
        }
        if let Some(n) = self.dsp_blocks {
            if n == 0 {
                return Err(Error::Usage(
                    "--dsp-blocks 0: give the most DSP blocks the design may use, at least 1"
                        .into(),
                ));
            }
            t.dsp_blocks = Some(n);
        }
        if let Some(c) = self.channels {
            if !(1..=qforge_gen::spec::MAX_CHANNELS).contains(&c) {
                return Err(Error::Usage(format!(
                    "--channels {c}: give the channels one core serves (TDM), 1 to {}",
                    qforge_gen::spec::MAX_CHANNELS
                )));
            }
            t.channels = c;
        }
        Ok(())
    }

    /// The options as they were given, for the header of generated files.
    fn command_line(&self) -> String {
        let mut s = String::new();
        if let Some(f) = self.clock_hz {
            s.push_str(&format!(" --clock-hz {f:e}"));
        }
        if let Some(d) = &self.device {
            s.push_str(&format!(" --device {d}"));
        }
        if let Some(a) = &self.architecture {
            s.push_str(&format!(" --architecture {}", a.name()));
        }
        if let Some(n) = self.dsp_blocks {
            s.push_str(&format!(" --dsp-blocks {n}"));
        }
        if let Some(c) = self.channels {
            s.push_str(&format!(" --channels {c}"));
        }
        s
    }
}

fn design(
    spec: &Path,
    out: &Path,
    quiet: bool,
    timings: bool,
    targs: &TargetArgs,
    synth: bool,
) -> Result<ExitCode> {
    let mut clock = qforge_gen::flow::Clock::new();
    let (mut s, r) = qforge_gen::load_reference(spec)?;
    clock.lap("float reference (read, discretize)");
    targs.apply(&mut s.target)?;
    let family = if synth {
        Some(qforge_gen::tools::synth::placed_family(&s.target)?)
    } else {
        None
    };
    let run = DesignRun {
        spec,
        out,
        quiet,
        timings,
        targs,
        synth,
    };
    let once = |s: &qforge_gen::spec::Spec, clock: &mut qforge_gen::flow::Clock| {
        design_once(&run, clock, s, &r)
    };
    let mut report = once(&s, &mut clock)?;
    if let Some(family) = family.filter(|_| report.verified) {
        use qforge_gen::tools::synth::{self as sy, Devices};
        let placed = synth_and_print(out, Devices::One(family))?;
        let planned = report.architecture_choice.schedule_clock_hz;
        match sy::replan(&s.target, planned, &placed) {
            Some(m) => {
                println!("  re-planning once: {}", m.source);
                s.target.measured_fmax = Some(m);
                report = once(&s, &mut clock)?;
                if report.verified {
                    let again = synth_and_print(out, Devices::One(family))?;
                    sy::record_replan(out, planned, &placed, Some(&again))?;
                    synth_problems(&again)?;
                }
            }
            None => {
                sy::record_replan(out, planned, &placed, None)?;
                println!("  {}", sy::no_replan_reason(planned, &placed));
                synth_problems(&placed)?;
            }
        }
    }
    if report.verified {
        println!("  budget met on every stimulus");
        Ok(ExitCode::SUCCESS)
    } else {
        Err(Error::CheckFailed(format!(
            "{}: budget not met in bit-true verification (see {}/report.md): {}",
            spec.display(),
            out.display(),
            report.violations.join("; ")
        )))
    }
}

/// One design run: designs, writes the folder, prints the summary; returns the report.
#[allow(clippy::too_many_arguments)]
/// The options of one `qforge design` run (both passes of `--synth` share them).
struct DesignRun<'a> {
    spec: &'a Path,
    out: &'a Path,
    quiet: bool,
    timings: bool,
    targs: &'a TargetArgs,
    synth: bool,
}

fn design_once(
    run: &DesignRun<'_>,
    clock: &mut qforge_gen::flow::Clock,
    s: &qforge_gen::spec::Spec,
    r: &qforge_gen::reference::float_reference::FloatReference,
) -> Result<qforge_gen::report::design_folder::Report> {
    let DesignRun {
        spec,
        out,
        quiet,
        timings,
        targs,
        synth,
    } = *run;
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(1)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} [{elapsed}] {bar:30} {pos}/{len} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut progress = |i: usize, n: usize, msg: &str| {
        bar.set_length(n as u64);
        bar.set_position(i as u64);
        bar.set_message(msg.to_string());
    };
    clock.restart();
    let outcome = qforge_gen::flow::design(s, r, &mut progress);
    bar.finish_and_clear();
    let outcome = outcome?;
    clock.restart(); // flow::design timed its own phases
    let report = qforge_gen::report::design_folder::build(s, &outcome);
    let command = format!(
        "qforge design {} --out {}{}{}",
        spec.display(),
        out.display(),
        targs.command_line(),
        if synth { " --synth" } else { "" }
    );
    qforge_gen::report::design_folder::write_dir(out, s, &outcome, &report, &command)?;
    clock.lap("emission (report, plots, vectors, HDL, C)");
    if timings {
        print_timings(
            clock
                .phases
                .iter()
                .take(1)
                .chain(&outcome.timings)
                .chain(clock.phases.iter().skip(1)),
        );
    }
    // Keep only the float reference's phase for a second (re-planned) run.
    clock.phases.truncate(1);
    let e = &report.error;
    println!(
        "{}: {} realization, {} DSP blocks ({} multipliers), {} coefficient bits, {} state bits; uniform {}-bit baseline: {} DSP blocks",
        report.name,
        report.realization,
        report.cost.dsp_blocks,
        report.cost.multipliers,
        report.cost.coefficient_bits,
        report.cost.state_bits,
        report.baseline_uniform.word_length.unwrap_or(0),
        report.baseline_uniform.dsp_blocks
    );
    for (i, o) in report.outputs.iter().enumerate() {
        println!(
            "  {} {}: RMS error predicted {:.3e}, measured {:.3e} (budget {:.3e}); max measured {:.3e}, bound {:.3e}; DC error {:.3e}",
            o.name, o.format, e.predicted_rms[i], e.measured_rms[i], e.budget_rms, e.measured_max[i], e.bound_max[i], e.dc_error[i]
        );
    }
    for why in &e.prediction_unreliable {
        println!("  prediction unreliable: {why}");
    }
    println!(
        "  architecture {}: {} ({} clock(s) per sample, latency {})",
        report.architecture,
        report.architecture_choice.reason,
        report.clocks_per_sample,
        report.latency
    );
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    println!(
        "  wrote {}/{{design.json, report.json, report.md, vectors/}}",
        out.display()
    );
    Ok(report)
}

/// `qforge design --timings`: one line per phase on stderr, then the total.
fn print_timings<'a>(phases: impl Iterator<Item = &'a qforge_gen::flow::PhaseTime>) {
    let (mut wall, mut cpu) = (0.0, Some(0.0));
    eprintln!("design phases: wall s, CPU s (user + system, all threads)");
    for p in phases {
        wall += p.wall_s;
        cpu = cpu.zip(p.cpu_s).map(|(a, b)| a + b);
        let c = p.cpu_s.map_or("-".to_string(), |c| format!("{c:.2}"));
        eprintln!("  {:<48} {:>8.3} {:>8}", p.phase, p.wall_s, c);
    }
    let c = cpu.map_or("-".to_string(), |c| format!("{c:.2}"));
    eprintln!("  {:<48} {:>8.3} {:>8}", "total", wall, c);
}

struct ExploreArgs {
    budgets: Option<Vec<f64>>,
    points: usize,
    jobs: usize,
    shard: Option<qforge_gen::explore::sweep::Shard>,
    quiet: bool,
}

/// Explores one spec into `out` (`shown`: the folder's name once in place).
fn explore_one(
    spec: &Path,
    out: &Path,
    shown: &Path,
    a: &ExploreArgs,
) -> Result<qforge_gen::explore::sweep::Sweep> {
    use qforge_gen::explore::sweep;
    let (s, r) = qforge_gen::load_reference(spec)?;
    let budgets = a
        .budgets
        .clone()
        .unwrap_or_else(|| sweep::default_budgets(s.budget.output_error_rms, a.points));
    let bar = if a.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(1)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed}] {bar:30} {pos}/{len} points, ETA {eta} {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(s.name.clone());
    let done = |i: usize, n: usize| {
        bar.set_length(n as u64);
        bar.set_position(i as u64);
    };
    let t = std::time::Instant::now();
    let sweep = sweep::explore(&s, &r, &budgets, a.shard, a.jobs, &done);
    bar.finish_and_clear();
    let sweep = sweep?;
    sweep::write_dir(out, &sweep)?;
    println!(
        "{}: {} points{} in {:.1} s -> {}/{{pareto.csv, pareto.svg, sensitivity.csv}}",
        sweep.name,
        sweep.rows.len() / 2,
        a.shard.map_or(String::new(), |k| format!(
            " (shard {}/{})",
            k.index, k.count
        )),
        t.elapsed().as_secs_f64(),
        shown.display()
    );
    let o = |v: Option<u64>| v.map_or("-".to_string(), |x| x.to_string());
    let e = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.3e}"));
    for row in &sweep.rows {
        println!(
            "  budget {:.3e} {:<9} {:<11} {:<12} DSP {:>3} coef bits {:>4} state bits {:>4} predicted {} measured {}",
            row.budget_rms,
            row.kind,
            row.status,
            row.realization,
            o(row.dsp_blocks),
            o(row.coefficient_bits),
            o(row.state_bits),
            e(row.predicted_rms),
            e(row.measured_rms)
        );
    }
    Ok(sweep)
}

fn explore_batch(dir: &Path, out: &Path, a: &ExploreArgs) -> Result<ExitCode> {
    let mut specs: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.extension().is_some_and(|e| e == "toml" || e == "json"))
        .collect();
    specs.sort();
    if specs.is_empty() {
        return Err(Error::Usage(format!(
            "{}: no spec files (*.toml, *.json) in this folder",
            dir.display()
        )));
    }
    let mut rows = Vec::new();
    // The whole batch is staged and swapped in at the end (no half batch after a failure).
    qforge_gen::util::outdir::write_folder(out, "summary.md", |tmp| {
        for spec in &specs {
            let stem = spec
                .file_stem()
                .map_or("spec".into(), |s| s.to_string_lossy().into_owned());
            let sweep = explore_one(spec, &tmp.join(&stem), &out.join(&stem), a)?;
            rows.push(qforge_gen::explore::sweep::summary(&sweep));
        }
        qforge_gen::explore::sweep::write_summary(tmp, &rows)
    })?;
    println!(
        "{} specs -> {}/summary.md, summary.csv",
        rows.len(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn verify(dir: &Path) -> Result<ExitCode> {
    use qforge_gen::tools::cosim::all;
    let d = qforge_gen::check::simulate::load_design(dir)?;
    let v = all::verify_dir(dir, &d)?;
    for r in &v.results {
        println!("{}", all::line(r));
    }
    if v.lint_warnings.is_empty() {
        println!("PASS verilator-lint     -Wall: no warnings");
    }
    for w in &v.lint_warnings {
        println!("FAIL verilator-lint     {w}");
    }
    if let Some(s) = &v.synthesis_generic {
        println!(
            "PASS yosys              synth + check -assert: {} cells, {} multipliers",
            s.cells, s.multipliers
        );
    }
    if let Some(a) = &v.arm_size {
        println!(
            "PASS arm-none-eabi-gcc  Cortex-M4 -O2: text {} B, data {} B, bss {} B",
            a.text, a.data, a.bss
        );
    }
    for n in &v.notes {
        println!("note: {n}");
    }
    all::update_report(dir, &v)?;
    qforge_gen::report::render::rewrite(dir)?;
    let failed = v
        .results
        .iter()
        .filter(|r| !matches!(r.verdict, qforge_gen::tools::cosim::Verdict::Pass { .. }))
        .count();
    if v.passed() {
        println!(
            "{}: every backend matched the bit-true model on every sample ({} runs)",
            d.name,
            v.results.len()
        );
        Ok(ExitCode::SUCCESS)
    } else {
        Err(Error::CheckFailed(format!(
            "{}: {failed} of {} co-simulation runs differ from the bit-true model, {} lint warnings",
            d.name,
            v.results.len(),
            v.lint_warnings.len()
        )))
    }
}

/// `qforge verify DIR --rtl FILE...`: the user's Verilog against the model.
fn verify_rtl(
    dir: &Path,
    rtl: &qforge_gen::tools::cosim::verilog::Rtl,
    sim: qforge_gen::tools::cosim::verilog::Simulator,
) -> Result<ExitCode> {
    use qforge_gen::tools::cosim::{all, Verdict};
    let d = qforge_gen::check::simulate::load_design(dir)?;
    let results = all::verify_rtl(dir, &d, rtl, sim)?;
    for r in &results {
        println!("{}", all::line(r));
    }
    let top = rtl.top.as_deref().unwrap_or(&d.name);
    match results
        .iter()
        .find(|r| !matches!(r.verdict, Verdict::Pass { .. }))
    {
        None => {
            println!(
                "{top}: matched the bit-true model of {} on every sample ({} runs on {})",
                d.name,
                results.len(),
                sim.name()
            );
            Ok(ExitCode::SUCCESS)
        }
        Some(r) => Err(Error::CheckFailed(match &r.verdict {
            Verdict::Mismatch {
                sample,
                port,
                expected,
                got,
            } => format!(
                "{top} differs from the bit-true model of {} ({}, {}): first at sample {sample}, port {port}: expected {expected}, got {got}",
                d.name, sim.name(), r.stimulus
            ),
            Verdict::Failed { message } => format!("{top} ({}, {}): {message}", sim.name(), r.stimulus),
            Verdict::Pass { .. } => unreachable!("filtered above"),
        })),
    }
}

/// `qforge vectors`: raw vectors of one stimulus for the user's own bench.
fn vectors(
    dir: &Path,
    stimulus: &str,
    samples: Option<usize>,
    raw: bool,
    out: &Path,
) -> Result<ExitCode> {
    use qforge_gen::tools::cosim::vectors as v;
    let d = qforge_gen::check::simulate::load_design(dir)?;
    let kind = v::Kind::parse(stimulus, raw);
    let n = match samples {
        Some(0) => {
            return Err(Error::Usage(
                "--samples 0: give the number of samples, at least 1".into(),
            ))
        }
        Some(n) => n,
        None => {
            let (n, capped) = v::default_samples(&d);
            let tau = v::slowest_time_constant(&d)
                .map_or("no decay".to_string(), |t| format!("{t:.3} samples"));
            match capped {
                Some(w) => eprintln!(
                    "note: slowest time constant {tau}: {} of them need {w:.0} samples, capped at {n} (give --samples to go longer)",
                    v::TIME_CONSTANTS
                ),
                None => eprintln!(
                    "{n} samples: {} slowest time constants ({tau}), at least {}",
                    v::TIME_CONSTANTS,
                    v::DEFAULT_MIN
                ),
            }
            n
        }
    };
    let files = v::write(&d, &kind, n, out)?;
    for f in &files {
        println!("wrote {}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn synth(dir: &Path, devices: qforge_gen::tools::synth::Devices, json: bool) -> Result<ExitCode> {
    use qforge_gen::tools::synth;
    if !json {
        synth_and_print(dir, devices).and_then(|s| synth_problems(&s))?;
        return Ok(ExitCode::SUCCESS);
    }
    let s = synth::synth_dir(dir, devices)?;
    synth::write_results(dir, &s)?;
    qforge_gen::report::render::rewrite(dir)?;
    let problems = s.problems();
    let v = serde_json::json!({
        "design": s.name,
        "clocks_per_sample": s.clocks_per_sample,
        "sample_rate_hz": s.sample_rate_hz,
        "folded": s.folded,
        "clock_hz": s.clock_hz,
        "synthesis": synth::report_keys(&s),
        "tool_seconds": s.tool_seconds,
        "problems": problems,
    });
    println!(
        "{}",
        serde_json::to_string_pretty(&v)
            .map_err(|e| Error::Internal(format!("synthesis summary serialization: {e}")))?
    );
    synth_problems(&s).map(|_| ExitCode::SUCCESS)
}

/// `qforge synth` on a folder: runs the tools, writes the results, prints the table.
fn synth_and_print(
    dir: &Path,
    devices: qforge_gen::tools::synth::Devices,
) -> Result<qforge_gen::tools::synth::Synth> {
    use qforge_gen::tools::synth;
    let s = synth::synth_dir(dir, devices)?;
    let written = synth::write_results(dir, &s)?;
    qforge_gen::report::render::rewrite(dir)?;
    print!("{}", synth::render_table(&s));
    let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    println!("  wrote {}", names.join(", "));
    Ok(s)
}

/// A failed check (exit 1) when the design does not fit, misses its rate or its clock.
fn synth_problems(s: &qforge_gen::tools::synth::Synth) -> Result<()> {
    let problems = s.problems();
    if problems.is_empty() {
        Ok(())
    } else {
        Err(Error::CheckFailed(format!(
            "{}: {}",
            s.name,
            problems.join("; ")
        )))
    }
}

fn bench(dir: &Path, samples: usize, json: bool, compare: bool) -> Result<ExitCode> {
    let d = qforge_gen::check::simulate::load_design(dir)?;
    let formats: Vec<_> = d.inputs.iter().map(|p| p.format).collect();
    let n = samples.max(1);
    let codes = qforge_gen::check::measure::uniform_noise(
        &formats,
        n,
        qforge_gen::check::measure::DEFAULT_SEED,
    );
    let invalid = |e: qforge_model::ModelError| Error::Internal(format!("invalid design: {e}"));
    let mut sim = qforge_model::Simulator::new(&d).map_err(invalid)?;
    let mut comp = d.compile().map_err(invalid)?;
    // The compiled program is the simulator, bit for bit: checked on the timed codes.
    let want = sim
        .run(&codes)
        .map_err(|e| Error::Internal(e.to_string()))?;
    let mut got = vec![0i64; want.len()];
    comp.process(&codes, &mut got)
        .map_err(|e| Error::Internal(e.to_string()))?;
    if got != want {
        return Err(Error::Internal(format!(
            "{}: the compiled program and the simulator disagree",
            dir.display()
        )));
    }
    // Warmed up by the check above; the best of three timed runs each, interleaved.
    let (mut t_sim, mut t_comp) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..3 {
        sim.reset();
        let t = std::time::Instant::now();
        let out = sim
            .run(&codes)
            .map_err(|e| Error::Internal(e.to_string()))?;
        t_sim = t_sim.min(t.elapsed().as_secs_f64());
        std::hint::black_box(out);
        comp.reset();
        let t = std::time::Instant::now();
        comp.process(&codes, &mut got)
            .map_err(|e| Error::Internal(e.to_string()))?;
        t_comp = t_comp.min(t.elapsed().as_secs_f64());
        std::hint::black_box(&got);
    }
    let (sps, cps) = (n as f64 / t_sim, n as f64 / t_comp);
    let others = if compare {
        qforge_gen::tools::throughput::compare(&d, &codes)?
    } else {
        Vec::new()
    };
    if json {
        println!(
            "{}",
            serde_json::json!({
                "design": d.name,
                "samples": n,
                "seconds": t_sim,
                "samples_per_second": sps,
                "compiled_seconds": t_comp,
                "compiled_samples_per_second": cps,
                "compiled_program": comp.describe(),
                "compare": others.iter().map(|o| serde_json::json!({
                    "what": o.what,
                    "samples_per_second": o.samples_per_second,
                    "note": o.note,
                })).collect::<Vec<_>>(),
            })
        );
    } else {
        println!(
            "{}: {n} samples (best of 3)\n  simulator {:>10.3} ms  {sps:.3e} samples/s\n  compiled  {:>10.3} ms  {cps:.3e} samples/s  ({:.2}x the simulator; {})",
            d.name,
            t_sim * 1e3,
            t_comp * 1e3,
            cps / sps,
            comp.describe().join("; ")
        );
        for o in &others {
            match o.samples_per_second {
                Some(r) => println!(
                    "  {:<26} {r:.3e} samples/s  (compiled / this = {:.2}){}",
                    o.what,
                    cps / r,
                    o.note
                ),
                None => println!("  {:<26} not measured: {}", o.what, o.note),
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `examples/h2_fusion_k1k2.toml` of the working directory, else of the source tree.
fn default_fusion_spec() -> PathBuf {
    let local = PathBuf::from("examples/h2_fusion_k1k2.toml");
    if local.is_file() {
        local
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/h2_fusion_k1k2.toml")
    }
}

fn is_design_dir(p: &Path) -> bool {
    p.is_dir() && p.join("design.json").is_file()
        || p.extension().is_some_and(|e| e == "json")
            && p.is_file()
            && p.file_name().is_some_and(|n| n == "design.json")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_becomes_an_internal_error_with_exit_code_3() {
        let hook = std::panic::take_hook();
        std::panic::set_hook(Box::new(|_| {}));
        let formatted = std::panic::catch_unwind(|| panic!("bad width {}", 3)).unwrap_err();
        let literal = std::panic::catch_unwind(|| panic!("literal")).unwrap_err();
        std::panic::set_hook(hook);
        let e = Error::Internal(panic_message(formatted.as_ref()));
        assert_eq!(e.exit_code(), 3);
        assert!(
            e.to_string()
                .starts_with("internal error: panic: bad width 3\n"),
            "{e}"
        );
        assert_eq!(panic_message(literal.as_ref()), "panic: literal");
    }
}
