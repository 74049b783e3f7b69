//! `qforge simulate`: the float reference of a spec, or the bit-true model of a design,
//! run on a CSV of input samples.

use crate::error::{Error, Result};
use crate::reference::float_reference::FloatReference;
use crate::spec::Spec;
use crate::util::csvio::{self, Column};
use qforge_model::{Design, Simulator};
use std::path::Path;

/// What a simulation run did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SimSummary {
    /// Samples processed.
    pub samples: usize,
    /// Input values that saturated on conversion, per input (real CSV only).
    pub saturated_inputs: Vec<(String, usize)>,
    /// Overflow events (saturations or wraps) inside the datapath (bit-true only).
    pub overflow_events: u64,
}

impl SimSummary {
    /// The summary of a run over `table` (read for the ports `cols`).
    fn of(cols: &[Column], table: csvio::InputTable, overflow_events: u64) -> SimSummary {
        SimSummary {
            samples: table.samples,
            saturated_inputs: cols
                .iter()
                .map(|c| c.name.clone())
                .zip(table.saturated)
                .collect(),
            overflow_events,
        }
    }
}

fn columns_of_spec(spec: &Spec) -> Vec<Column> {
    spec.inputs
        .iter()
        .map(|p| Column {
            name: p.name.clone(),
            format: p.format,
        })
        .collect()
}

/// Runs the float reference: inputs become raw codes (FIXED_POINT.md rounding, saturated,
/// or raw integers with `raw`), then their exact real values drive the discrete float
/// filter; outputs are written as real values (`%.17g`).
pub fn float(
    spec: &Spec,
    reference: &FloatReference,
    input: &Path,
    output: &Path,
    raw: bool,
) -> Result<SimSummary> {
    let cols = columns_of_spec(spec);
    let table = csvio::read_inputs(input, &cols, raw)?;
    let m = cols.len();
    let u: Vec<Vec<f64>> = table
        .codes
        .chunks_exact(m)
        .map(|row| {
            row.iter()
                .zip(&cols)
                .map(|(&c, col)| col.format.to_real(c))
                .collect()
        })
        .collect();
    let y = reference.ss.simulate(&u);
    let names: Vec<String> = spec.outputs.iter().map(|o| o.name.clone()).collect();
    let flat: Vec<f64> = y.into_iter().flatten().collect();
    csvio::write_real(output, &names, &flat)?;
    Ok(SimSummary::of(&cols, table, 0))
}

/// Loads `DIR/design.json`.
pub fn load_design(dir: &Path) -> Result<Design> {
    let path = if dir.is_dir() {
        dir.join("design.json")
    } else {
        dir.to_path_buf()
    };
    Design::load(&path).map_err(|e| match e {
        qforge_model::ir::LoadError::Io(io) => Error::io(&path, io),
        other => Error::Data(Box::new(
            crate::Diagnostic::new(path.display().to_string(), "", other.to_string())
                .with_help("regenerate it with `qforge design SPEC --out DIR`"),
        )),
    })
}

/// Runs the bit-true model of a design. With `raw`, inputs and outputs are raw integer
/// codes; otherwise real values (inputs rounded half up and saturated to their formats,
/// outputs as `code * 2^-frac` in `%.17g`).
pub fn bit_true(design: &Design, input: &Path, output: &Path, raw: bool) -> Result<SimSummary> {
    let cols: Vec<Column> = design
        .inputs
        .iter()
        .map(|p| Column {
            name: p.name.clone(),
            format: p.format,
        })
        .collect();
    let table = csvio::read_inputs(input, &cols, raw)?;
    let mut sim =
        Simulator::new(design).map_err(|e| Error::Internal(format!("invalid design: {e}")))?;
    let out = sim
        .run(&table.codes)
        .map_err(|e| Error::Internal(format!("bit-true run failed: {e}")))?;
    let names: Vec<String> = design.outputs.iter().map(|o| o.name.clone()).collect();
    if raw {
        csvio::write_raw(output, &names, &out)?;
    } else {
        let p = names.len();
        let vals: Vec<f64> = out
            .iter()
            .enumerate()
            .map(|(i, &c)| design.outputs[i % p].format.to_real(c))
            .collect();
        csvio::write_real(output, &names, &vals)?;
    }
    Ok(SimSummary::of(&cols, table, sim.stats().total_overflows()))
}
