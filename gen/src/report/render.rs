//! `report.md` and `report.html`: views of `report.json` and `design.json`.
//!
//! Both are rendered from what the design folder holds, so `qforge design` (from the report
//! it just built) and `qforge verify` / `qforge synth` (from the `report.json` they extended
//! with `cosimulation` and `synthesis`) write the same documents. [`ReportDoc`] is the part of
//! `report.json` the documents show (unknown keys are ignored, keys older folders lack are
//! optional). Every section is built once as [`Section`]s of paragraphs and tables, with
//! inline Markdown (`code`, **bold**); the Markdown view prints them, the HTML view
//! (`templates/report/report.html`, askama) puts a summary, the same sections as HTML tables,
//! the plots inline and a glossary.

use super::design_folder::{
    CostReport, ErrorReport, PolesReport, PortReport, RegisterReport, StimulusReport,
};
use crate::error::{Error, Result};
use askama::Template;
use qforge_model::Design;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::Path;

/// A plot of the design folder: `plots/<file>` and its title.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PlotRef {
    /// File name under `plots/`.
    pub file: String,
    /// Title (the image's alt text and the figure's caption).
    pub title: String,
}

/// One structure tried (`report.json` `candidates`).
#[derive(Debug, Clone, Deserialize)]
pub struct CandidateDoc {
    /// Structure name.
    pub realization: String,
    /// Non-trivial multipliers of the float structure.
    pub float_multipliers: Option<usize>,
    /// Optimized cost.
    pub cost: Option<CostReport>,
    /// Smallest uniform word length meeting the budget.
    pub uniform_word_length: Option<u32>,
    /// Its cost.
    pub uniform_cost: Option<CostReport>,
    /// Why the structure was not usable.
    pub failure: Option<String>,
}

/// `report.json` `architecture_choice.multiply_count`.
#[derive(Debug, Clone, Deserialize)]
pub struct MultiplyCountDoc {
    /// Product terms.
    pub terms: usize,
    /// Exactly zero, left out.
    pub zero: usize,
    /// Of weight one.
    pub weight_one: usize,
    /// By a power of two.
    pub power_of_two: usize,
    /// Real multiplies.
    pub multiplies: usize,
}

/// One architecture considered (`architecture_choice.candidates`).
#[derive(Debug, Clone, Deserialize)]
pub struct ArchCandidateDoc {
    /// `parallel` or `folded`.
    pub architecture: String,
    /// Multiply-accumulate units.
    pub units: u32,
    /// Clocks per sample.
    pub clocks_per_sample: u32,
    /// DSP blocks.
    pub dsp_blocks: u64,
    /// Why not, when infeasible.
    pub why_not: Option<String>,
}

/// `report.json` `architecture_choice`.
#[derive(Debug, Clone, Deserialize)]
pub struct ArchChoiceDoc {
    /// Why this architecture.
    pub reason: String,
    /// The multiplier size of the cost model.
    pub multiplier: (u32, u32),
    /// The multiply count.
    pub multiply_count: MultiplyCountDoc,
    /// Every architecture considered.
    #[serde(default)]
    pub candidates: Vec<ArchCandidateDoc>,
}

/// One `[[budget.response]]` result.
#[derive(Debug, Clone, Deserialize)]
pub struct ResponseDoc {
    /// Index in `budget.response`.
    pub index: usize,
    /// `ripple_db`, `attenuation_db` or `deviation_db`.
    pub key: String,
    /// Input port.
    pub input: String,
    /// Output port.
    pub output: String,
    /// Band, Hz.
    pub band_hz: [f64; 2],
    /// The limit.
    pub limit_db: f64,
    /// The float filter's value.
    pub float_db: f64,
    /// The optimizer's first-order prediction.
    pub predicted_db: f64,
    /// The exact response of the quantized coefficients.
    pub measured_db: f64,
    /// Where the measured value was found.
    pub worst_hz: f64,
    /// Whether the limit holds.
    pub met: bool,
}

/// `report.json` `structural_constraints` (its summary).
#[derive(Debug, Clone, Deserialize)]
pub struct StructuralDoc {
    /// One sentence.
    pub summary: String,
}

/// The part of `report.json` that `report.md` and `report.html` show.
#[derive(Debug, Clone, Deserialize)]
pub struct ReportDoc {
    /// Spec name.
    pub name: String,
    /// Generator.
    pub generator: String,
    /// The spec file.
    pub spec_file: String,
    /// Budget met on every stimulus.
    pub verified: bool,
    /// Budget violations.
    pub violations: Vec<String>,
    /// Warnings.
    pub warnings: Vec<String>,
    /// Chosen structure.
    pub realization: String,
    /// Every structure tried.
    pub candidates: Vec<CandidateDoc>,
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
    /// Uniform baseline.
    pub baseline_uniform: CostReport,
    /// Error figures.
    pub error: ErrorReport,
    /// Pole radii.
    pub poles: PolesReport,
    /// Overflow events in verification.
    pub saturation_events: u64,
    /// Samples of the uniform-noise RMS measurement (folders before it was recorded: the
    /// `noise` stimulus' length).
    #[serde(default)]
    pub noise_samples: Option<usize>,
    /// `parallel` or `folded`.
    pub architecture: String,
    /// The architecture decision.
    pub architecture_choice: ArchChoiceDoc,
    /// `target.clock_hz`.
    pub clock_hz: Option<f64>,
    /// Latency, clocks.
    pub latency: u32,
    /// Clocks per sample.
    pub clocks_per_sample: u32,
    /// Verification stimuli.
    pub stimuli: Vec<StimulusReport>,
    /// Complementarity error (complementary specs).
    pub complementarity_error: Option<f64>,
    /// Frequency-response limits.
    #[serde(default)]
    pub response: Vec<ResponseDoc>,
    /// Structural constraints.
    pub structural_constraints: StructuralDoc,
    /// The plots of `plots/`.
    #[serde(default)]
    pub plots: Vec<PlotRef>,
    /// `qforge synth` (and `verify`'s generic Yosys run) figures.
    #[serde(default)]
    pub synthesis: Option<Value>,
    /// `qforge verify` results.
    #[serde(default)]
    pub cosimulation: Option<Value>,
    /// `qforge verify`'s Cortex-M4 code size.
    #[serde(default)]
    pub c_cortex_m4_size: Option<Value>,
}

impl ReportDoc {
    /// The view of a report built in memory (exact: no text round trip).
    pub fn of<T: Serialize>(report: &T) -> Result<ReportDoc> {
        let v = serde_json::to_value(report)
            .map_err(|e| Error::Internal(format!("report serialization: {e}")))?;
        serde_json::from_value(v).map_err(|e| Error::Internal(format!("report view: {e}")))
    }

    fn noise_samples(&self) -> usize {
        self.noise_samples.unwrap_or_else(|| {
            self.stimuli
                .iter()
                .find(|s| s.name == "noise")
                .map_or(0, |s| s.samples)
        })
    }
}

/// A table: header cells and rows, cells in inline Markdown.
#[derive(Debug, Clone, Default)]
pub struct Table {
    /// Header cells.
    pub head: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<String>>,
}

impl Table {
    fn new(head: &[&str]) -> Table {
        Table {
            head: head.iter().map(|h| h.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    fn row(&mut self, cells: Vec<String>) {
        self.rows.push(cells);
    }

    fn markdown(&self, s: &mut String) {
        let line = |s: &mut String, cells: &[String]| {
            s.push('|');
            for c in cells {
                if c.is_empty() {
                    s.push_str(" |");
                } else {
                    s.push(' ');
                    s.push_str(c);
                    s.push_str(" |");
                }
            }
            s.push('\n');
        };
        line(s, &self.head);
        s.push('|');
        s.push_str(&"---|".repeat(self.head.len()));
        s.push('\n');
        for r in &self.rows {
            line(s, r);
        }
    }
}

/// A block of a section.
#[derive(Debug, Clone)]
pub enum Block {
    /// A paragraph (inline Markdown).
    Para(String),
    /// A table.
    Table(Table),
}

/// A `##` section of the report.
#[derive(Debug, Clone)]
pub struct Section {
    /// Heading.
    pub title: String,
    /// Paragraphs and tables, in order.
    pub blocks: Vec<Block>,
}

impl Section {
    fn new(title: &str) -> Section {
        Section {
            title: title.to_string(),
            blocks: Vec::new(),
        }
    }

    fn para(&mut self, p: String) -> &mut Self {
        self.blocks.push(Block::Para(p));
        self
    }

    fn table(&mut self, t: Table) -> &mut Self {
        self.blocks.push(Block::Table(t));
        self
    }

    fn markdown(&self, s: &mut String) {
        s.push_str("\n## ");
        s.push_str(&self.title);
        s.push_str("\n\n");
        for (i, b) in self.blocks.iter().enumerate() {
            if i > 0 {
                s.push('\n');
            }
            match b {
                Block::Para(p) => {
                    s.push_str(p);
                    s.push('\n');
                }
                Block::Table(t) => t.markdown(s),
            }
        }
    }
}

fn or_dash<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or("-".into(), |x| x.to_string())
}

fn cell(text: &str) -> String {
    text.replace('|', "/")
}

fn yes_no(b: bool) -> String {
    if b { "yes" } else { "no" }.to_string()
}

fn realization_section(r: &ReportDoc) -> Section {
    let mut t = Table::new(&[
        "structure",
        "float multipliers",
        "DSP blocks",
        "adder+register bits",
        "uniform W",
        "uniform DSP",
        "result",
    ]);
    for c in &r.candidates {
        t.row(vec![
            c.realization.clone(),
            or_dash(c.float_multipliers),
            or_dash(c.cost.as_ref().map(|c| c.dsp_blocks)),
            or_dash(c.cost.as_ref().map(|c| c.adder_bits + c.register_bits)),
            or_dash(c.uniform_word_length),
            or_dash(c.uniform_cost.as_ref().map(|c| c.dsp_blocks)),
            c.failure
                .as_deref()
                .map_or("meets budget".to_string(), |f| {
                    cell(f.lines().next().unwrap_or(""))
                }),
        ]);
    }
    let mut s = Section::new("Realization");
    s.para(format!(
        "Chosen: **{}** (cheapest structure that meets the budget). Structures tried:",
        r.realization
    ))
    .table(t);
    s
}

fn cost_cells(what: String, c: &CostReport) -> Vec<String> {
    let mut v = vec![what];
    v.extend(
        [
            c.dsp_blocks,
            c.multipliers,
            c.coefficient_bits,
            c.state_bits,
            c.adder_bits,
            c.register_bits,
        ]
        .map(|x| x.to_string()),
    );
    v
}

fn cost_section(r: &ReportDoc) -> Section {
    let mut t = Table::new(&[
        "",
        "DSP blocks",
        "multipliers",
        "coefficient bits",
        "state bits",
        "adder bits",
        "register bits",
    ]);
    t.row(cost_cells("optimized".into(), &r.cost));
    t.row(cost_cells(
        format!(
            "uniform {}-bit",
            r.baseline_uniform.word_length.unwrap_or(0)
        ),
        &r.baseline_uniform,
    ));
    let mut s = Section::new("Cost");
    s.table(t);
    s
}

fn budget_line(e: &ErrorReport) -> String {
    format!(
        "Budget: RMS {:.3e}{}{}; overflow = \"{}\"{}.",
        e.budget_rms,
        e.budget_max
            .map_or(String::new(), |m| format!(", max {m:.3e} (guaranteed)")),
        e.budget_dc
            .map_or(String::new(), |m| format!(", DC {m:.3e}")),
        e.overflow,
        e.overflow_sigma
            .map_or(String::new(), |g| format!(" (L2 scaling at {g} sigma)"))
    )
}

fn error_table(r: &ReportDoc) -> Table {
    let mut t = Table::new(&[
        "output",
        "predicted RMS",
        "measured RMS",
        "pred/meas dB",
        "bound max",
        "measured max (stimulus)",
        "predicted mean",
        "measured mean",
        "deadband",
        "drift",
    ]);
    let e = &r.error;
    for (i, p) in r.outputs.iter().enumerate() {
        t.row(vec![
            p.name.clone(),
            format!("{:.4e}", e.predicted_rms[i]),
            format!("{:.4e}", e.measured_rms[i]),
            format!("{:+.2}", e.predicted_vs_measured_db[i]),
            format!("{:.4e}", e.bound_max[i]),
            format!("{:.4e} ({})", e.measured_max[i], e.measured_max_stimulus[i]),
            format!("{:.3e}", e.predicted_mean[i]),
            format!("{:.3e}", e.measured_mean[i]),
            format!("{:.3e}", e.deadband[i]),
            format!("{:.3e}", e.drift[i]),
        ]);
    }
    t
}

/// Whether any sum of the design saturates.
fn saturates(d: &Design) -> bool {
    d.sums
        .iter()
        .any(|s| s.overflow == qforge_model::Overflow::Saturate)
}

fn error_section(r: &ReportDoc, d: &Design) -> Section {
    let e = &r.error;
    let mut s = Section::new("Error (output units)");
    s.para(budget_line(e)).table(error_table(r)).para(format!(
        "RMS from uniform full-range inputs over {} samples; maximum over every stimulus below. Saturation/overflow events in verification: {}.",
        r.noise_samples(),
        r.saturation_events
    ));
    for (i, p) in r.outputs.iter().enumerate() {
        s.para(format!(
            "DC error of `{}` (every input constant at {} of full scale, mean of the settled last {} samples): measured {:.3e}, predicted {:.3e}, bound for any constant input {:.3e}{}.",
            p.name,
            crate::check::measure::DC_LEVEL,
            crate::check::measure::DC_WINDOW,
            e.dc_error[i],
            e.dc_predicted[i],
            e.dc_bound[i],
            e.budget_dc
                .map_or(String::new(), |b| format!(" (budget {b:.3e})"))
        ));
    }
    if saturates(d) {
        s.para(match e.overflow.as_str() {
            "saturate_internal" => "This design saturates internally (overflow = \"saturate_internal\", statistical L2 scaling): the analytic bound holds only on runs where nothing saturates; the saturation events of every stimulus are listed below, and a stimulus whose float reference fits the output format must have none.",
            _ => "Only the outputs saturate (overflow = \"saturate\"): every internal node is L1-scaled and never overflows, so the error against the float reference clipped to the output format stays within the bound (clipping is 1-Lipschitz). An output may saturate only where its float reference leaves the format.",
        }.to_string());
    }
    s
}

fn poles_section(r: &ReportDoc) -> Section {
    let mut s = Section::new("Poles");
    s.para(format!(
        "Largest radius: float {:.9}, quantized {:.9}{}.",
        r.poles.float_max_radius,
        r.poles.quantized_max_radius,
        r.poles
            .pole_radius_max
            .map_or(String::new(), |m| format!(" (limit {m})"))
    ));
    if let Some(e) = r.complementarity_error {
        s.para(format!(
            "Complementarity error of the quantized design: max |LP + HP - delay| = {e:.3e}."
        ));
    }
    s
}

fn response_section(r: &ReportDoc) -> Option<Section> {
    if r.response.is_empty() {
        return None;
    }
    let mut t = Table::new(&[
        "#",
        "limit",
        "path",
        "band (Hz)",
        "limit dB",
        "float dB",
        "predicted dB",
        "measured dB",
        "worst at (Hz)",
        "met",
    ]);
    for x in &r.response {
        t.row(vec![
            x.index.to_string(),
            x.key.clone(),
            format!("{} -> {}", x.input, x.output),
            format!("{:.6e} .. {:.6e}", x.band_hz[0], x.band_hz[1]),
            x.limit_db.to_string(),
            format!("{:.4}", x.float_db),
            format!("{:.4}", x.predicted_db),
            format!("{:.4}", x.measured_db),
            format!("{:.6e}", x.worst_hz),
            if x.met { "yes" } else { "**no**" }.to_string(),
        ]);
    }
    let mut s = Section::new("Frequency response");
    s.para("The quantized coefficients' magnitude response against `[[budget.response]]`: float filter, optimizer prediction (first-order coefficient sensitivity) and measured (exact response of the quantized coefficients, extrema refined). Attenuation is measured from the float filter's peak gain.".to_string())
        .table(t);
    Some(s)
}

fn structural_section(r: &ReportDoc) -> Section {
    let mut s = Section::new("Structural constraints");
    s.para(format!("{}.", r.structural_constraints.summary));
    s
}

fn formats_section(r: &ReportDoc) -> Section {
    let mut t = Table::new(&["signal", "format", "why"]);
    for p in &r.inputs {
        t.row(vec![
            format!("input `{}`", p.name),
            p.format.to_string(),
            "spec".into(),
        ]);
    }
    for p in &r.outputs {
        t.row(vec![
            format!("output `{}`", p.name),
            p.format.to_string(),
            String::new(),
        ]);
    }
    for x in r.states.iter().chain(&r.signals) {
        t.row(vec![
            format!("`{}`", x.name),
            x.format.to_string(),
            cell(&x.note),
        ]);
    }
    let mut s = Section::new("Formats");
    s.table(t);
    s
}

fn sums_section(d: &Design) -> Section {
    let mut t = Table::new(&[
        "target",
        "terms",
        "accumulator",
        "rounding",
        "overflow",
        "note",
    ]);
    for sum in &d.sums {
        let target = match sum.target {
            qforge_model::Target::Output(i) => format!("out `{}`", d.outputs[i].name),
            qforge_model::Target::State(i) => format!("`{}`", d.states[i].name),
            qforge_model::Target::Signal(i) => format!("`{}`", d.signals[i].name),
        };
        t.row(vec![
            target,
            sum.terms.len().to_string(),
            format!("{} bits, LSB 2^-{}", sum.acc_width, sum.acc_frac),
            format!("{:?}", sum.rounding),
            format!("{:?}", sum.overflow),
            cell(&sum.note),
        ]);
    }
    let mut s = Section::new("Sums");
    s.table(t);
    s
}

fn coefficients_section(d: &Design) -> Section {
    let mut t = Table::new(&["name", "format", "raw", "value", "float value"]);
    for c in &d.coefficients {
        t.row(vec![
            c.name.clone(),
            c.format.to_string(),
            c.raw.to_string(),
            format!("{:.10e}", c.quantized_value()),
            format!("{:.10e}", c.value),
        ]);
    }
    let mut s = Section::new("Coefficients");
    s.table(t);
    s
}

fn stimuli_section(r: &ReportDoc) -> Section {
    let mut t = Table::new(&[
        "stimulus",
        "samples",
        "output",
        "RMS error",
        "RMS limit",
        "max error",
        "reference peak",
        "reference fits",
        "output saturations",
        "internal overflows",
    ]);
    for st in &r.stimuli {
        for (i, p) in r.outputs.iter().enumerate() {
            t.row(vec![
                st.name.clone(),
                st.samples.to_string(),
                p.name.clone(),
                format!("{:.3e}", st.rms_error[i]),
                st.rms_limit.map_or("-".to_string(), |l| format!("{l:.3e}")),
                format!("{:.3e}", st.max_error[i]),
                format!("{:.4}", st.reference_peak[i]),
                yes_no(st.reference_fits[i]),
                st.output_overflow_events[i].to_string(),
                st.internal_overflow_events.to_string(),
            ]);
        }
    }
    let mut s = Section::new("Verification stimuli");
    s.para("Per output: RMS and largest error against the float reference (clipped to the output format where the output saturates), the RMS limit, how far the reference went, whether it fits the output format, and the saturation events.".to_string())
        .table(t);
    s
}

fn architecture_section(r: &ReportDoc) -> Section {
    let ac = &r.architecture_choice;
    let m = &ac.multiply_count;
    let (mw, mh) = ac.multiplier;
    let mut s = Section::new("Architecture");
    s.para(format!("**{}**: {}.", r.architecture, ac.reason))
        .para(format!(
            "DSP blocks ({mw}x{mh}, cost model): {}, the count of the headline and the cost table.",
            r.cost.dsp_blocks
        ))
        .para(format!(
            "Latency {} clock(s), {} clock(s) per sample.",
            r.latency, r.clocks_per_sample
        ))
        .para(format!(
            "Terms: {} ({} exactly zero, left out; {} of weight one; {} by a power of two; {} real multiplies).",
            m.terms, m.zero, m.weight_one, m.power_of_two, m.multiplies
        ));
    if !ac.candidates.is_empty() {
        let dsp = format!("DSP blocks ({mw}x{mh})");
        let mut t = Table::new(&["architecture", "units", "clocks/sample", &dsp, "feasible"]);
        for c in &ac.candidates {
            t.row(vec![
                c.architecture.clone(),
                c.units.to_string(),
                c.clocks_per_sample.to_string(),
                c.dsp_blocks.to_string(),
                c.why_not.as_deref().unwrap_or("yes").to_string(),
            ]);
        }
        s.table(t);
    }
    s
}

/// Per backend of `cosimulation.backends`: (name, runs, passed, first failure).
fn backends(r: &ReportDoc) -> Vec<(String, u64, u64, String)> {
    let Some(b) = r
        .cosimulation
        .as_ref()
        .and_then(|c| c.get("backends"))
        .and_then(Value::as_object)
    else {
        return Vec::new();
    };
    b.iter()
        .map(|(name, v)| {
            let n = |k: &str| v.get(k).and_then(Value::as_u64).unwrap_or(0);
            let first = v
                .get("first_failure")
                .and_then(Value::as_str)
                .unwrap_or("")
                .to_string();
            (name.clone(), n("runs"), n("passed"), first)
        })
        .collect()
}

fn cosimulation_section(r: &ReportDoc) -> Option<Section> {
    let c = r.cosimulation.as_ref()?;
    let n = |k: &str| c.get(k).and_then(Value::as_u64).unwrap_or(0);
    let mut s = Section::new("Co-simulation (`qforge verify`)");
    s.para(format!(
        "{} of {} runs matched the bit-true model on every sample; Verilator lint warnings: {}.",
        n("passed"),
        n("runs"),
        n("lint_warnings")
    ));
    let b = backends(r);
    if !b.is_empty() {
        let mut t = Table::new(&["backend", "runs", "passed", "first failure"]);
        for (name, runs, passed, first) in b {
            let first = if first.is_empty() {
                "-".into()
            } else {
                cell(&first)
            };
            t.row(vec![name, runs.to_string(), passed.to_string(), first]);
        }
        s.table(t);
    }
    if let Some(g) = r.synthesis.as_ref().and_then(|s| s.get("generic")) {
        let n = |k: &str| g.get(k).and_then(Value::as_u64).unwrap_or(0);
        s.para(format!(
            "Yosys generic synthesis (`check -assert`): {} cells, {} multipliers.",
            n("cells"),
            n("multipliers")
        ));
    }
    if let Some(a) = &r.c_cortex_m4_size {
        let n = |k: &str| a.get(k).and_then(Value::as_u64).unwrap_or(0);
        s.para(format!(
            "C on a Cortex-M4 (arm-none-eabi-gcc -O2): text {} B, data {} B, bss {} B.",
            n("text"),
            n("data"),
            n("bss")
        ));
    }
    Some(s)
}

/// One synthesized device of `report.json` `synthesis`.
struct Synthesized {
    device: &'static str,
    dsp: Option<u64>,
    luts: Option<u64>,
    flip_flops: Option<u64>,
    carries: Option<u64>,
    fmax_mhz: Option<f64>,
    sample_rate_hz: Option<f64>,
    part: String,
}

fn synthesized(r: &ReportDoc) -> Vec<Synthesized> {
    let Some(s) = r.synthesis.as_ref() else {
        return Vec::new();
    };
    let family = |key: &str, device: &'static str, dsp: &str, luts: &str| {
        let v = s.get(key)?;
        let n = |k: &str| v.get(k).and_then(Value::as_u64);
        // The placement keys are flattened into the family's object.
        let p = Some(v.get("placement").unwrap_or(v));
        let f = |k: &str| p.and_then(|p| p.get(k)).and_then(Value::as_f64);
        Some(Synthesized {
            device,
            dsp: n(dsp),
            luts: n(luts),
            flip_flops: n("flip_flops"),
            carries: n("carries"),
            fmax_mhz: f("fmax_mhz"),
            sample_rate_hz: f("max_sample_rate_hz"),
            part: p
                .and_then(|p| p.get("device"))
                .and_then(Value::as_str)
                .unwrap_or("")
                .to_string(),
        })
    };
    [
        family("ice40", "iCE40", "sb_mac16", "luts"),
        family("ecp5", "ECP5", "mult18x18d", "lut4"),
        family("xilinx7", "Xilinx 7", "dsp48", "luts"),
    ]
    .into_iter()
    .flatten()
    .collect()
}

fn synthesis_section(r: &ReportDoc) -> Option<Section> {
    let devices = synthesized(r);
    if devices.is_empty() {
        return None;
    }
    let mut t = Table::new(&[
        "family",
        "DSP blocks",
        "LUTs",
        "flip-flops",
        "carries",
        "placed fmax (MHz)",
        "sample rate (MHz)",
        "placed on",
    ]);
    for d in &devices {
        t.row(vec![
            d.device.to_string(),
            or_dash(d.dsp),
            or_dash(d.luts),
            or_dash(d.flip_flops),
            or_dash(d.carries),
            d.fmax_mhz.map_or("-".into(), |f| format!("{f:.2}")),
            d.sample_rate_hz
                .map_or("-".into(), |f| format!("{:.4}", f / 1e6)),
            if d.part.is_empty() {
                "-".into()
            } else {
                d.part.clone()
            },
        ]);
    }
    let mut s = Section::new("Synthesis (`qforge synth`)");
    s.para("Yosys cell counts per family; fmax and the sample rate it allows from nextpnr where the design was placed.".to_string())
        .table(t);
    Some(s)
}

/// Every `##` section of the report, in order (the plots excepted).
pub fn sections(r: &ReportDoc, d: &Design) -> Vec<Section> {
    let mut v = vec![
        realization_section(r),
        cost_section(r),
        error_section(r, d),
        poles_section(r),
    ];
    v.extend(response_section(r));
    v.push(structural_section(r));
    v.push(formats_section(r));
    v.push(sums_section(d));
    v.push(coefficients_section(d));
    v.push(stimuli_section(r));
    v.push(architecture_section(r));
    v.extend(cosimulation_section(r));
    v.extend(synthesis_section(r));
    v
}

fn verdict(r: &ReportDoc) -> &'static str {
    if r.verified {
        "budget met (on every stimulus)"
    } else {
        "budget not met"
    }
}

/// `report.md`.
pub fn markdown(r: &ReportDoc, d: &Design) -> String {
    let mut s = format!(
        "# qforge design report: `{}`\n\nGenerated by {} from `{}`. Verification: **{}**.\n",
        r.name,
        r.generator,
        r.spec_file,
        verdict(r)
    );
    if !r.violations.is_empty() || !r.warnings.is_empty() {
        s.push('\n');
    }
    for v in &r.violations {
        s.push_str(&format!("- violation: {v}\n"));
    }
    for w in &r.warnings {
        s.push_str(&format!("- warning: {w}\n"));
    }
    for sec in sections(r, d) {
        sec.markdown(&mut s);
    }
    s.push_str(
        "\n## Plots\n\nSingle-file version with inline plots: [report.html](report.html).\n\n",
    );
    for p in &r.plots {
        s.push_str(&format!("![{}](plots/{})\n\n", p.title, p.file));
    }
    s
}

// ---------------------------------------------------------------------------------------
// HTML

use super::plots::escape;

/// Inline Markdown of the report (`code`, **bold**) as HTML, everything else escaped.
/// Written here because the report uses only these two marks.
fn inline(s: &str) -> String {
    let mut out = String::new();
    let mut rest = s;
    loop {
        let tick = rest.find('`');
        let bold = rest.find("**");
        let (at, mark, tag) = match (tick, bold) {
            (Some(t), Some(b)) if b < t => (b, "**", "strong"),
            (Some(t), _) => (t, "`", "code"),
            (None, Some(b)) => (b, "**", "strong"),
            (None, None) => break,
        };
        let after = &rest[at + mark.len()..];
        let Some(end) = after.find(mark) else { break };
        out.push_str(&escape(&rest[..at]));
        out.push_str(&format!("<{tag}>{}</{tag}>", escape(&after[..end])));
        rest = &after[end + mark.len()..];
    }
    out.push_str(&escape(rest));
    out
}

/// A cell of an HTML table.
pub struct HtmlCell {
    /// HTML text.
    pub html: String,
    /// Right-aligned (a number).
    pub num: bool,
}

/// A table as the template shows it.
pub struct HtmlTable {
    /// Header cells (HTML).
    pub head: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<HtmlCell>>,
}

fn numeric(s: &str) -> bool {
    let t = s.trim_start_matches(['+', '-']);
    t.starts_with(|c: char| c.is_ascii_digit()) && !t.contains(' ')
        || s == "-"
        || t.parse::<f64>().is_ok()
}

impl HtmlTable {
    fn of(t: &Table) -> HtmlTable {
        HtmlTable {
            head: t.head.iter().map(|h| inline(h)).collect(),
            rows: t
                .rows
                .iter()
                .map(|r| {
                    r.iter()
                        .map(|c| HtmlCell {
                            html: inline(c),
                            num: numeric(c),
                        })
                        .collect()
                })
                .collect(),
        }
    }
}

/// A block as the template shows it.
pub enum HtmlBlock {
    /// A paragraph (HTML).
    Para(String),
    /// A table.
    Table(HtmlTable),
}

/// A section as the template shows it.
pub struct HtmlSection {
    /// Anchor.
    pub id: String,
    /// Heading (HTML).
    pub title: String,
    /// Blocks.
    pub blocks: Vec<HtmlBlock>,
}

fn anchor(title: &str) -> String {
    title
        .chars()
        .filter_map(|c| match c {
            'a'..='z' | '0'..='9' => Some(c),
            'A'..='Z' => Some(c.to_ascii_lowercase()),
            ' ' | '-' => Some('-'),
            _ => None,
        })
        .collect::<String>()
        .trim_matches('-')
        .to_string()
}

impl HtmlSection {
    fn of(s: &Section) -> HtmlSection {
        HtmlSection {
            id: anchor(&s.title),
            title: inline(&s.title),
            blocks: s
                .blocks
                .iter()
                .map(|b| match b {
                    Block::Para(p) => HtmlBlock::Para(inline(p)),
                    Block::Table(t) => HtmlBlock::Table(HtmlTable::of(t)),
                })
                .collect(),
        }
    }
}

/// A plot, inline.
pub struct Figure {
    /// Anchor (the file name).
    pub id: String,
    /// Caption.
    pub title: String,
    /// The SVG element (its XML declaration removed).
    pub svg: String,
}

/// One fact of the summary: a label, a value (HTML) and whether it is a problem.
pub struct Fact {
    /// Label.
    pub label: String,
    /// Value (HTML).
    pub value: String,
    /// Shown as a problem.
    pub bad: bool,
}

fn fact(label: &str, value: String) -> Fact {
    Fact {
        label: label.to_string(),
        value,
        bad: false,
    }
}

/// The summary's per-output verdict table.
fn output_summary(r: &ReportDoc) -> Table {
    let e = &r.error;
    let mut t = Table::new(&[
        "output",
        "format",
        "RMS measured / budget",
        "RMS margin",
        "max measured / bound",
        "DC error",
        "result",
    ]);
    for (i, p) in r.outputs.iter().enumerate() {
        let rms_ok = e.measured_rms[i] <= e.budget_rms;
        let max_ok = e
            .budget_max
            .is_none_or(|b| e.measured_max[i] <= b && e.bound_max[i] <= b);
        let dc_ok = e.budget_dc.is_none_or(|b| e.dc_error[i].abs() <= b);
        let named = |v: &String| v.contains(&format!("`{}`", p.name));
        let met = rms_ok && max_ok && dc_ok && !r.violations.iter().any(named);
        t.row(vec![
            format!("`{}`", p.name),
            p.format.to_string(),
            format!("{:.3e} / {:.3e}", e.measured_rms[i], e.budget_rms),
            format!(
                "{:.2} dB",
                20.0 * (e.budget_rms / e.measured_rms[i]).log10()
            ),
            format!(
                "{:.3e} / {:.3e}{}",
                e.measured_max[i],
                e.bound_max[i],
                e.budget_max
                    .map_or(String::new(), |b| format!(" (budget {b:.3e})"))
            ),
            format!(
                "{:.3e}{}",
                e.dc_error[i],
                e.budget_dc
                    .map_or(String::new(), |b| format!(" (budget {b:.3e})"))
            ),
            if met { "met" } else { "**not met**" }.to_string(),
        ]);
    }
    t
}

fn cost_facts(r: &ReportDoc) -> Vec<Fact> {
    let mut v = vec![fact(
        "DSP blocks",
        format!(
            "{} ({} multipliers, cost model); uniform {}-bit: {}",
            r.cost.dsp_blocks,
            r.cost.multipliers,
            r.baseline_uniform.word_length.unwrap_or(0),
            r.baseline_uniform.dsp_blocks
        ),
    )];
    let devices = synthesized(r);
    if devices.is_empty() {
        v.push(fact(
            "LUTs",
            "not synthesized (<code>qforge synth DIR</code>)".into(),
        ));
    }
    for d in &devices {
        v.push(fact(
            &format!("{} LUTs / FFs", d.device),
            format!(
                "{} / {} ({} DSP)",
                or_dash(d.luts),
                or_dash(d.flip_flops),
                or_dash(d.dsp)
            ),
        ));
    }
    v.push(fact(
        "Register bits",
        format!(
            "{} (states and outputs; {} state bits, {} adder bits)",
            r.cost.register_bits, r.cost.state_bits, r.cost.adder_bits
        ),
    ));
    v
}

fn timing_facts(r: &ReportDoc) -> Vec<Fact> {
    let mut v = vec![
        fact("Realization", escape(&r.realization)),
        fact(
            "Architecture",
            format!(
                "{} ({} real multiplies)",
                escape(&r.architecture),
                r.architecture_choice.multiply_count.multiplies
            ),
        ),
        fact(
            "Latency",
            format!(
                "{} clock(s); {} clock(s) per sample",
                r.latency, r.clocks_per_sample
            ),
        ),
        fact(
            "Clock",
            r.clock_hz
                .map_or("not given (target.clock_hz)".into(), |c| {
                    format!("{:.3} MHz", c / 1e6)
                }),
        ),
    ];
    for d in synthesized(r).iter().filter(|d| d.fmax_mhz.is_some()) {
        v.push(fact(
            &format!("{} fmax", d.device),
            format!(
                "{:.2} MHz placed{}; sample rate {}",
                d.fmax_mhz.unwrap_or(0.0),
                if d.part.is_empty() {
                    String::new()
                } else {
                    format!(" on {}", escape(&d.part))
                },
                d.sample_rate_hz
                    .map_or("-".into(), |f| format!("{:.4} MHz", f / 1e6))
            ),
        ));
    }
    v
}

/// One fact for `qforge verify`: every backend's passed/runs, failures in bold.
fn verify_facts(r: &ReportDoc) -> Vec<Fact> {
    let b = backends(r);
    if b.is_empty() {
        let value = match &r.cosimulation {
            Some(c) => format!(
                "{} of {} runs passed",
                c.get("passed").and_then(Value::as_u64).unwrap_or(0),
                c.get("runs").and_then(Value::as_u64).unwrap_or(0)
            ),
            None => {
                "not run (<code>qforge verify DIR</code>); bit-true model checked in process".into()
            }
        };
        return vec![fact("Co-simulation", value)];
    }
    let (runs, passed) = b.iter().fold((0, 0), |(r, p), (_, runs, passed, _)| {
        (r + runs, p + passed)
    });
    let each: Vec<String> = b
        .iter()
        .map(|(name, runs, passed, _)| {
            let t = format!("{} {passed}/{runs}", escape(name));
            if passed == runs {
                t
            } else {
                format!("<strong>{t}</strong>")
            }
        })
        .collect();
    vec![Fact {
        label: "Co-simulation".into(),
        value: format!(
            "{} {passed} of {runs} runs: {}",
            if passed == runs { "PASS" } else { "FAIL" },
            each.join(", ")
        ),
        bad: passed != runs,
    }]
}

/// The glossary of the HTML report.
const GLOSSARY: &[(&str, &str)] = &[
    ("sW.F / uW.F", "a fixed-point format: W bits in the word (the sign bit included), signed (two's complement) or unsigned, F of them fraction bits; the LSB weighs 2^-F, so s16.15 spans [-1, 1) (docs/FIXED_POINT.md)."),
    ("budget", "the spec's limits on the error of the quantized filter against the float reference: RMS on uniform noise, optionally a guaranteed maximum, a DC error and response limits."),
    ("met", "every budget item held on every verification stimulus (noise, chirp, sine, step, constant, worst cases), measured bit-true against the float reference."),
    ("margin", "how far a figure is inside its limit. In the summary: 20 log10(budget / measured RMS), positive when inside. The optimizer keeps its predicted RMS below an inner margin (0.8 by default) times the budget, room for the measurement to differ."),
    ("predicted / measured", "predicted: the analysis (roundoff noise through H2 noise gains, plus coefficient quantization); measured: the bit-true model against the float reference on 2^16 full-range uniform samples. pred/meas dB compares the two."),
    ("bound max", "a guaranteed bound on |bit-true - float| for every input in range (L1 norms of the roundoff paths times each rounding's largest error, plus the coefficient error)."),
    ("deadband", "a bound on the amplitude of zero-input limit cycles: with the input at zero the quantized filter may hold a small non-zero output instead of decaying to zero; it stays within this amplitude."),
    ("drift", "the roundoff bias at a constant input: the mean of the rounding errors carried to the output by each path's DC gain (a slow position offset in sensing)."),
    ("DC error", "the mean error once settled with every input constant at half of full scale; its bound holds for any constant input."),
    ("L1 scaling", "each internal word is as wide as the largest value its node can reach for any input in range (the L1 norm of the impulse response to it), so no node overflows."),
    ("saturation", "clipping of an output to its format (overflow = \"saturate\"); allowed only where the float reference itself leaves the format."),
    ("DSP block", "a hard multiplier of the target (the cost model counts products wider than one block as several)."),
    ("uniform baseline", "the same structure with one word length for every coefficient and state: the smallest that meets the budget, for comparison."),
    ("latency / clocks per sample", "clocks from an accepted input to its output, and the fewest clocks between accepted inputs (1 when parallel; the schedule length when folded)."),
    ("parallel / folded", "one multiplier per product, or the products shared on a few multiply-accumulate units over several clocks per sample."),
    ("fmax", "the highest clock the placed design meets (nextpnr); the sample rate is fmax divided by the clocks per sample."),
];

/// The HTML report (askama, `templates/report/report.html`).
#[derive(Template)]
#[template(path = "report/report.html")]
struct HtmlReport<'a> {
    title: String,
    generator: &'a str,
    spec_file: &'a str,
    met: bool,
    verdict: &'a str,
    violations: Vec<String>,
    warnings: Vec<String>,
    outputs: HtmlTable,
    facts: Vec<Fact>,
    sections: Vec<HtmlSection>,
    figures: Vec<Figure>,
    glossary: Vec<(String, String)>,
}

fn svg_body(svg: &str) -> String {
    // The plot's own XML declaration is not allowed inside HTML.
    let body = svg.trim_start();
    let body = match body.strip_prefix("<?xml") {
        Some(r) => r.split_once("?>").map_or(body, |(_, rest)| rest),
        None => body,
    };
    body.trim().to_string()
}

/// `report.html`: one file, the summary first, the plots' SVG inline. `plots` are
/// `(file, title, svg)`.
pub fn html(r: &ReportDoc, d: &Design, plots: &[(String, String, String)]) -> Result<String> {
    let mut facts = timing_facts(r);
    facts.extend(cost_facts(r));
    facts.extend(verify_facts(r));
    let view = HtmlReport {
        title: format!("qforge design report: {}", r.name),
        generator: &r.generator,
        spec_file: &r.spec_file,
        met: r.verified,
        verdict: verdict(r),
        violations: r.violations.iter().map(|v| inline(v)).collect(),
        warnings: r.warnings.iter().map(|v| inline(v)).collect(),
        outputs: HtmlTable::of(&output_summary(r)),
        facts,
        sections: sections(r, d).iter().map(HtmlSection::of).collect(),
        figures: plots
            .iter()
            .map(|(file, title, svg)| Figure {
                id: file.clone(),
                title: title.clone(),
                svg: svg_body(svg),
            })
            .collect(),
        glossary: GLOSSARY
            .iter()
            .map(|(t, d)| (t.to_string(), d.to_string()))
            .collect(),
    };
    view.render()
        .map_err(|e| Error::Internal(format!("report.html template: {e}")))
}

/// Rewrites `report.md` and `report.html` of a design folder from its `report.json`,
/// `design.json` and `plots/` (after `qforge verify` or `qforge synth` extended
/// `report.json`), each file atomically.
pub fn rewrite(dir: &Path) -> Result<()> {
    let read = |name: &str| {
        let p = dir.join(name);
        std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))
    };
    let rp = dir.join("report.json");
    let r: ReportDoc = serde_json::from_str(&read("report.json")?).map_err(|e| {
        Error::Usage(format!(
            "{}: not a qforge report ({e}); regenerate the folder with `qforge design SPEC --out DIR`",
            rp.display()
        ))
    })?;
    let d = crate::check::simulate::load_design(dir)?;
    let mut plots = Vec::new();
    for p in &r.plots {
        let svg = read(&format!("plots/{}", p.file))?;
        plots.push((p.file.clone(), p.title.clone(), svg));
    }
    crate::util::csvio::write_atomic(&dir.join("report.md"), markdown(&r, &d).as_bytes())?;
    crate::util::csvio::write_atomic(&dir.join("report.html"), html(&r, &d, &plots)?.as_bytes())
}
