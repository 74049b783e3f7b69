//! The design folder: `design.json` (the IR), `report.json`, `report.md`, the spec it came
//! from, and `vectors/` (co-simulation vectors), written all at once or not at all.

use crate::cost::Cost;
use crate::error::{Error, Result};
use crate::flow::{CandidateResult, Outcome};
use crate::spec::Spec;
use crate::util::csvio::write_atomic;
use qforge_model::Format;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Samples of the noise and chirp vectors in `vectors/` (slow event-driven HDL simulators
/// replay every vector; the long verification runs happen in process).
pub const VECTOR_SAMPLES: usize = 1024;
/// Samples kept of each worst-case sequence: its tail, which drives the node to its bound.
pub const WORST_CASE_VECTOR_SAMPLES: usize = 512;

/// The co-simulation vectors: short noise, chirp and step, and the tail of every
/// worst-case sequence of the verification.
pub fn vector_stimuli(o: &Outcome) -> Vec<crate::check::measure::Stimulus> {
    use crate::check::measure::{self, Stimulus};
    let d = &o.solution.design;
    let formats: Vec<Format> = d.inputs.iter().map(|p| p.format).collect();
    let m = formats.len();
    let mut v = vec![
        Stimulus::new(
            "noise",
            m,
            measure::uniform_noise(&formats, VECTOR_SAMPLES, measure::DEFAULT_SEED),
        ),
        Stimulus::new("chirp", m, measure::chirp(&formats, VECTOR_SAMPLES)),
        Stimulus::new(
            "step",
            m,
            // Each level covers 3 time constants, capped (tools::cosim::vectors).
            measure::step(
                &formats,
                8,
                crate::tools::cosim::vectors::folder_step_hold(d, (VECTOR_SAMPLES - 8) / 4),
            ),
        ),
    ];
    v.extend(
        o.stimuli
            .iter()
            .filter(|s| s.name.starts_with("worst_"))
            .map(|s| s.tail(WORST_CASE_VECTOR_SAMPLES)),
    );
    v
}

/// A port of the report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PortReport {
    /// Name.
    pub name: String,
    /// Format.
    pub format: Format,
}

/// A state register or signal of the report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RegisterReport {
    /// Name.
    pub name: String,
    /// Format.
    pub format: Format,
    /// Why this format.
    pub note: String,
}

/// Cost keys of the report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CostReport {
    /// Non-trivial multipliers.
    pub multipliers: u64,
    /// DSP blocks of the target multiplier size.
    pub dsp_blocks: u64,
    /// Sum of coefficient word lengths.
    pub coefficient_bits: u64,
    /// Sum of state word lengths.
    pub state_bits: u64,
    /// Adder bits.
    pub adder_bits: u64,
    /// Register bits (states and outputs).
    pub register_bits: u64,
    /// The uniform word length (baseline only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub word_length: Option<u32>,
}

impl CostReport {
    fn of(c: &Cost, word_length: Option<u32>) -> Self {
        CostReport {
            multipliers: c.multipliers,
            dsp_blocks: c.dsp_blocks,
            coefficient_bits: c.coefficient_bits,
            state_bits: c.state_bits,
            adder_bits: c.adder_bits,
            register_bits: c.register_bits,
            word_length,
        }
    }
}

/// Error figures, one entry per output.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ErrorReport {
    /// Budget RMS.
    pub budget_rms: f64,
    /// Budget maximum (when the spec asks for a guarantee).
    pub budget_max: Option<f64>,
    /// Predicted RMS (analysis).
    pub predicted_rms: Vec<f64>,
    /// Measured RMS (bit-true, uniform full-range noise).
    pub measured_rms: Vec<f64>,
    /// Predicted over measured RMS, dB.
    pub predicted_vs_measured_db: Vec<f64>,
    /// Largest |bit-true - float| over every verification stimulus.
    pub measured_max: Vec<f64>,
    /// Which stimulus gave it.
    pub measured_max_stimulus: Vec<String>,
    /// Guaranteed bound on |bit-true - float| for every input in range.
    pub bound_max: Vec<f64>,
    /// Predicted mean error (bias, drift in position sensing).
    pub predicted_mean: Vec<f64>,
    /// Measured mean error.
    pub measured_mean: Vec<f64>,
    /// Roundoff part of the predicted RMS.
    pub roundoff_rms: Vec<f64>,
    /// Coefficient-quantization part of the predicted RMS.
    pub coefficient_rms: Vec<f64>,
    /// Zero-input limit-cycle / deadband amplitude bound.
    pub deadband: Vec<f64>,
    /// Roundoff bias at a constant input.
    pub drift: Vec<f64>,
    /// `budget.output_error_dc`, when given.
    pub budget_dc: Option<f64>,
    /// Measured DC error: mean error of the `dc` stimulus (every input at
    /// [`crate::check::measure::DC_LEVEL`] of full scale) over its last samples, once settled.
    pub dc_error: Vec<f64>,
    /// Predicted DC error at that input (roundoff bias plus the coefficients' DC gain error).
    pub dc_predicted: Vec<f64>,
    /// Bound on the DC error for any constant input in range (steady state at a fixed point).
    pub dc_bound: Vec<f64>,
    /// `budget.overflow`: `never`, `saturate` or `saturate_internal`.
    pub overflow: String,
    /// `budget.overflow_sigma` (with `saturate_internal`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub overflow_sigma: Option<f64>,
    /// Outputs whose `predicted_rms` the white-noise roundoff model cannot be trusted for,
    /// each `"<output>: <why>"` (correlated rounding in a heavily oversampled filter; the
    /// measured RMS is the figure to use). Absent when every prediction holds.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub prediction_unreliable: Vec<String>,
}

/// Pole radii.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PolesReport {
    /// Float reference.
    pub float_max_radius: f64,
    /// With quantized coefficients.
    pub quantized_max_radius: f64,
    /// Budget limit, if any.
    pub pole_radius_max: Option<f64>,
}

/// One verification stimulus.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StimulusReport {
    /// Name.
    pub name: String,
    /// Samples.
    pub samples: usize,
    /// Max |error| per output (against the clipped reference where the output saturates).
    pub max_error: Vec<f64>,
    /// RMS error per output.
    pub rms_error: Vec<f64>,
    /// The RMS limit of this stimulus (`noise`: the budget; `chirp`, `sine`, `step`: the
    /// `output_error_rms_*` key or its default), if it has one.
    pub rms_limit: Option<f64>,
    /// Mean error per output over the last samples (the DC error of `dc`).
    pub settled_mean_error: Vec<f64>,
    /// Largest |float reference| per output.
    pub reference_peak: Vec<f64>,
    /// Whether each output's float reference stays inside its format (with the error
    /// bound as headroom): then the output must not saturate.
    pub reference_fits: Vec<bool>,
    /// Overflow events, all sums.
    pub overflow_events: u64,
    /// Saturation events per output port.
    pub output_overflow_events: Vec<u64>,
    /// Overflow events of internal nodes (states, signals).
    pub internal_overflow_events: u64,
}

/// `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Spec name.
    pub name: String,
    /// Generator.
    pub generator: String,
    /// The spec file.
    pub spec_file: String,
    /// Whether every budget item held in verification, on every stimulus ("budget met").
    pub verified: bool,
    /// Budget violations (empty when verified).
    pub violations: Vec<String>,
    /// Choices qforge judges poor but built as asked.
    pub warnings: Vec<String>,
    /// Chosen structure.
    pub realization: String,
    /// Every structure tried, with its cost or why it failed.
    pub candidates: Vec<CandidateResult>,
    /// Input ports.
    pub inputs: Vec<PortReport>,
    /// Output ports.
    pub outputs: Vec<PortReport>,
    /// State registers.
    pub states: Vec<RegisterReport>,
    /// Intermediate signals.
    pub signals: Vec<RegisterReport>,
    /// Optimized cost.
    pub cost: CostReport,
    /// Smallest uniform word length meeting the same budget, and its cost.
    pub baseline_uniform: CostReport,
    /// Predicted and measured error.
    pub error: ErrorReport,
    /// Pole radii.
    pub poles: PolesReport,
    /// Overflow/saturation events in all verification runs.
    pub saturation_events: u64,
    /// Samples of the uniform-noise RMS measurement.
    pub noise_samples: usize,
    /// `parallel` or `folded`.
    pub architecture: String,
    /// Why that architecture, what else was considered, and the multiply count.
    pub architecture_choice: crate::arch::fold::ArchChoice,
    /// `target.clock_hz` (the FPGA clock), when given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub clock_hz: Option<f64>,
    /// Clocks from an accepted input to its output.
    pub latency: u32,
    /// Fewest clocks between accepted samples.
    pub clocks_per_sample: u32,
    /// Optimizer re-runs with a tighter margin that verification required.
    pub retries: usize,
    /// Verification stimuli.
    pub stimuli: Vec<StimulusReport>,
    /// `type = "complementary"`: max over frequency of `|LP_q + HP_q - z^-delay|` of the
    /// quantized datapath ([`crate::reference::complementary::complementarity_error`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub complementarity_error: Option<f64>,
    /// `[[budget.response]]` limits: the float filter's value, the optimizer's first-order
    /// prediction and the exact response of the quantized coefficients, per limit and path.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub response: Vec<crate::analyze::response::ResponseResult>,
    /// Structural coefficient constraints (ties, zeros on the unit circle, linear phase) and
    /// whether quantization kept them.
    pub structural_constraints: crate::optimize::ties::StructuralReport,
    /// The plots of `plots/` (set when the folder is written).
    pub plots: Vec<crate::report::render::PlotRef>,
}

fn db(p: f64, m: f64) -> f64 {
    20.0 * (p / m).log10()
}

/// Builds the report of an outcome.
pub fn build(spec: &Spec, o: &Outcome) -> Report {
    let d = &o.solution.design;
    let a = &o.solution.analysis;
    let s = &o.verification.summary;
    let mut violations = o.violations.clone();
    violations.extend(response_violations(&o.solution.response));
    let per = |f: &dyn Fn(&crate::analyze::wordlength::OutputAnalysis) -> f64| {
        a.outputs.iter().map(f).collect::<Vec<f64>>()
    };
    Report {
        name: d.name.clone(),
        generator: d.generator.clone(),
        spec_file: spec.source.file.display().to_string(),
        verified: violations.is_empty(),
        violations,
        warnings: o.warnings.clone(),
        realization: d.realization.clone(),
        candidates: o.candidates.clone(),
        inputs: d
            .inputs
            .iter()
            .map(|p| PortReport {
                name: p.name.clone(),
                format: p.format,
            })
            .collect(),
        outputs: d
            .outputs
            .iter()
            .map(|p| PortReport {
                name: p.name.clone(),
                format: p.format,
            })
            .collect(),
        states: d
            .states
            .iter()
            .map(|r| RegisterReport {
                name: r.name.clone(),
                format: r.format,
                note: r.note.clone(),
            })
            .collect(),
        signals: d
            .signals
            .iter()
            .map(|r| RegisterReport {
                name: r.name.clone(),
                format: r.format,
                note: r.note.clone(),
            })
            .collect(),
        cost: CostReport::of(&o.solution.cost, None),
        baseline_uniform: CostReport::of(
            &o.solution.baseline.cost,
            Some(o.solution.baseline.word_length),
        ),
        error: ErrorReport {
            budget_rms: spec.budget.output_error_rms,
            budget_max: spec.budget.output_error_max,
            predicted_rms: per(&|x| x.predicted_rms),
            measured_rms: s.measured_rms.clone(),
            predicted_vs_measured_db: a
                .outputs
                .iter()
                .zip(&s.measured_rms)
                .map(|(x, m)| db(x.predicted_rms, *m))
                .collect(),
            measured_max: s.measured_max.clone(),
            measured_max_stimulus: s.measured_max_stimulus.clone(),
            bound_max: per(&|x| x.bound_max),
            predicted_mean: per(&|x| x.predicted_mean),
            measured_mean: s.measured_mean.clone(),
            roundoff_rms: per(&|x| x.roundoff_rms),
            coefficient_rms: per(&|x| x.coefficient_rms),
            deadband: per(&|x| x.deadband),
            drift: per(&|x| x.drift),
            budget_dc: spec.budget.output_error_dc,
            dc_error: s.dc_error.clone(),
            dc_predicted: {
                let u: Vec<f64> = d
                    .inputs
                    .iter()
                    .map(|p| {
                        crate::check::measure::constant(&[p.format], 1)[0] as f64 * p.format.lsb()
                    })
                    .collect();
                a.outputs.iter().map(|x| x.predicted_dc(&u)).collect()
            },
            dc_bound: per(&|x| x.dc_bound),
            overflow: spec.budget.overflow.name().to_string(),
            overflow_sigma: spec.budget.overflow_sigma,
            prediction_unreliable: a
                .outputs
                .iter()
                .filter_map(|x| {
                    x.prediction_unreliable
                        .as_ref()
                        .map(|why| format!("{}: {why}", x.name))
                })
                .collect(),
        },
        poles: PolesReport {
            float_max_radius: a.float_max_radius,
            quantized_max_radius: a.quantized_max_radius,
            pole_radius_max: spec.budget.pole_radius_max,
        },
        saturation_events: s.saturation_events,
        noise_samples: s.noise_samples,
        architecture: d.architecture().to_string(),
        architecture_choice: o.architecture.clone(),
        clock_hz: spec.target.clock_hz,
        latency: d.latency,
        clocks_per_sample: d.clocks_per_sample,
        retries: o.retries,
        stimuli: o
            .verification
            .stimuli
            .iter()
            .map(|r| {
                let m = &r.measurement;
                StimulusReport {
                    name: r.name.clone(),
                    samples: m.samples,
                    max_error: m.outputs.iter().map(|e| e.max_abs).collect(),
                    rms_error: m.outputs.iter().map(|e| e.rms).collect(),
                    rms_limit: spec.budget.stimulus_rms_limit(&r.name).map(|l| l.0),
                    settled_mean_error: m.outputs.iter().map(|e| e.settled_mean).collect(),
                    reference_peak: m.outputs.iter().map(|e| e.reference_peak).collect(),
                    reference_fits: (0..m.outputs.len())
                        .map(|i| o.verification.reference_fits(r, i))
                        .collect(),
                    overflow_events: m.overflow_events,
                    output_overflow_events: m.outputs.iter().map(|e| e.overflow_events).collect(),
                    internal_overflow_events: m.internal_overflow_events,
                }
            })
            .collect(),
        complementarity_error: match &spec.filter.kind {
            crate::spec::FilterKind::Complementary(c) => {
                quantized_complementarity_error(&o.solution.design, c)
            }
            _ => None,
        },
        response: o.solution.response.clone(),
        structural_constraints: crate::optimize::ties::structural_report(
            &o.datapath,
            &o.solution.design,
            &spec.filter.kind,
        ),
        plots: Vec::new(),
    }
}

/// A violation per `[[budget.response]]` limit the exact quantized response misses (the
/// optimizer accepts no such design; this guards the report against a fallback).
fn response_violations(r: &[crate::analyze::response::ResponseResult]) -> Vec<String> {
    r.iter()
        .filter(|x| !x.met)
        .map(|x| {
            format!(
                "budget.response[{}].{} = {}: {} -> {} measures {:.4} dB over [{}, {}] Hz",
                x.index,
                x.key,
                x.limit_db,
                x.input,
                x.output,
                x.measured_db,
                x.band_hz[0],
                x.band_hz[1]
            )
        })
        .collect()
}

/// `report.md` of a report and its outcome (the view of [`crate::report::render`]).
pub fn markdown(r: &Report, o: &Outcome) -> Result<String> {
    let doc = crate::report::render::ReportDoc::of(r)?;
    Ok(crate::report::render::markdown(&doc, &o.solution.design))
}

/// Writes the design folder atomically ([`crate::util::outdir::write_folder`]): everything
/// goes to a hidden sibling staging folder that replaces `dir` in one step when complete,
/// so an interrupted or failed run leaves the previous folder (or none), never a half one.
/// An existing `dir` is replaced only if it is empty or an earlier design (`design.json`).
/// `command` is recorded in the header of every generated source file.
pub fn write_dir(
    dir: &Path,
    spec: &Spec,
    o: &Outcome,
    report: &Report,
    command: &str,
) -> Result<()> {
    crate::util::outdir::write_folder(dir, "design.json", |tmp| {
        fill_dir(tmp, spec, o, report, command)
    })
}

/// Writes every file of the design folder into `tmp`; `design.json` last, so even the
/// staging folder holds one only when the rest is there.
fn fill_dir(tmp: &Path, spec: &Spec, o: &Outcome, report: &Report, command: &str) -> Result<()> {
    std::fs::create_dir_all(tmp.join("vectors")).map_err(|e| Error::io(tmp.join("vectors"), e))?;
    // Plots: plots/*.svg, embedded in report.md and inline in report.html.
    let plots = crate::report::plots::design_plots(o, spec.budget.pole_radius_max);
    std::fs::create_dir_all(tmp.join("plots")).map_err(|e| Error::io(tmp.join("plots"), e))?;
    for (file, _, svg) in &plots {
        write_atomic(&tmp.join("plots").join(file), svg.as_bytes())?;
    }
    let mut report = report.clone();
    report.plots = plots
        .iter()
        .map(|(file, title, _)| crate::report::render::PlotRef {
            file: file.clone(),
            title: title.clone(),
        })
        .collect();
    let mut rj = serde_json::to_string_pretty(&report)
        .map_err(|e| Error::Internal(format!("report serialization: {e}")))?;
    rj.push('\n');
    write_atomic(&tmp.join("report.json"), rj.as_bytes())?;
    let doc = crate::report::render::ReportDoc::of(&report)?;
    let md = crate::report::render::markdown(&doc, &o.solution.design);
    write_atomic(&tmp.join("report.md"), md.as_bytes())?;
    write_atomic(
        &tmp.join("report.html"),
        crate::report::render::html(&doc, &o.solution.design, &plots)?.as_bytes(),
    )?;
    if let Ok(text) = std::fs::read(&spec.source.file) {
        let ext = spec
            .source
            .file
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("toml");
        write_atomic(&tmp.join(format!("spec.{ext}")), &text)?;
    }
    crate::check::measure::write_vectors(
        &tmp.join("vectors"),
        &o.solution.design,
        &vector_stimuli(o),
        usize::MAX,
    )?;
    crate::emit::write(
        tmp,
        &crate::emit::emit_all_channels(&o.solution.design, command, spec.target.channels)?,
    )?;
    // Packaging (constraints, FuseSoC core, check list, cocotb test): emit/package.rs.
    let report_value: serde_json::Value = serde_json::from_str(&rj)
        .map_err(|e| Error::Internal(format!("report serialization: {e}")))?;
    let header = crate::emit::Header::new(&o.solution.design, command);
    let stimuli = crate::emit::package::stimuli(&tmp.join("vectors"))?;
    if spec.target.channels > 1 {
        crate::emit::write(
            tmp,
            &crate::emit::axis::tdm_vectors(&tmp.join("vectors"), &stimuli, spec.target.channels)?,
        )?;
    }
    crate::emit::write(
        tmp,
        &crate::emit::package::emit(
            &o.solution.design,
            &header,
            &report_value,
            &stimuli,
            spec.target.channels,
        )?,
    )?;
    write_atomic(
        &tmp.join("design.json"),
        o.solution.design.to_json().as_bytes(),
    )
}

/// The complementarity error of a quantized design (its datapath with the quantized
/// coefficients); `None` if the datapath cannot be evaluated.
fn quantized_complementarity_error(
    d: &qforge_model::Design,
    c: &crate::spec::ComplementarySpec,
) -> Option<f64> {
    let ns = crate::realize::float_datapath::FloatDatapath::from_design(d)
        .node_system()
        .ok()?;
    Some(crate::reference::complementary::complementarity_error(
        &ns.io_system(),
        crate::reference::complementary::target_delay(c),
    ))
}
