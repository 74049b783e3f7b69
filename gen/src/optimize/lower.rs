//! Lowering: a [`FloatDatapath`] with a chosen quantization ([`QSum`]s) and its exact
//! [`Analysis`] becomes a [`qforge_model::Design`], every format with its evidence.

// `Error` carries a `Diagnostic` by value (as in `spec`); boxing it is the lead's call.

use crate::analyze::wordlength::{acc_fracs, Analysis, QSum, Requirements};
use crate::error::{Error, Result};
use crate::realize::float_datapath::FloatDatapath;
use qforge_model::{
    Coefficient, Design, Format, Operand, Overflow, Port, Register, Sum, Target, Term,
    FORMAT_VERSION,
};

/// The generator string of every design.
pub const GENERATOR: &str = concat!("qforge ", env!("CARGO_PKG_VERSION"));

fn coef_name(target: Target, op: Operand) -> Option<String> {
    match (target, op) {
        (Target::State(i), Operand::State(j)) => Some(format!("a_{i}_{j}")),
        (Target::State(i), Operand::Input(j)) => Some(format!("b_{i}_{j}")),
        (Target::Output(i), Operand::State(j)) => Some(format!("c_{i}_{j}")),
        (Target::Output(i), Operand::Input(j)) => Some(format!("d_{i}_{j}")),
        _ => None,
    }
}

/// Builds the IR. Node formats are the analysis' (MSB from the exact bound); accumulators
/// are exact (`acc_frac` the finest term, `acc_width` from [`Design::required_acc_width`]).
/// `why` is appended to every register note (why this width was chosen).
pub fn lower(
    dp: &FloatDatapath,
    req: &Requirements,
    q: &[QSum],
    an: &Analysis,
    why: &str,
) -> Result<Design> {
    let inputs: Vec<Format> = req.inputs.iter().map(|p| p.format).collect();
    let accf = acc_fracs(dp, &inputs, q);
    let fmt = |j: usize| an.nodes[j].format;
    let writer = |t: Target| dp.sums.iter().position(|s| s.target == t);
    // Matrix-style names when they are unique, else per-sum names.
    let mut names = Vec::new();
    let mut matrix_names = true;
    for s in &dp.sums {
        for t in &s.terms {
            match coef_name(s.target, t.operand) {
                Some(n) => names.push(n),
                None => matrix_names = false,
            }
        }
    }
    let mut sorted = names.clone();
    sorted.sort();
    sorted.dedup();
    if sorted.len() != names.len() {
        matrix_names = false;
    }
    let mut coefficients = Vec::new();
    let mut sums = Vec::new();
    for (j, (s, qs)) in dp.sums.iter().zip(q).enumerate() {
        let mut terms = Vec::new();
        for (ti, (t, c)) in s.terms.iter().zip(&qs.coefs).enumerate() {
            let Some(c) = c else { continue };
            let coef = if c.is_one() {
                None
            } else {
                let name = if matrix_names {
                    coef_name(s.target, t.operand).unwrap_or_default()
                } else {
                    format!("k{j}_{ti}")
                };
                coefficients.push(Coefficient {
                    name,
                    raw: c.raw,
                    format: c.format(),
                    value: t.coef,
                });
                Some(coefficients.len() - 1)
            };
            terms.push(Term {
                coef,
                operand: t.operand,
            });
        }
        let node = &an.nodes[j];
        let note = format!(
            "{}: bound {:.6e} ({}), format {} (MSB weight 2^{}), acc_frac {}, drops {} bits ({:?}, error var {:.3e}, mean {:.3e}), noise gain H2 {:?}",
            node.name,
            node.bound,
            match (node.l2_sigma, node.saturates) {
                (Some(sg), _) => format!("L2 {sg} sigma, saturating"),
                (None, true) => "L1 worst case, beyond the output format: saturating".to_string(),
                (None, false) => "L1 worst case".to_string(),
            },
            node.format,
            node.format.word as i32 - 1 - node.format.frac,
            accf[j],
            node.error.dropped.max(0),
            req.target.rounding,
            node.error.var,
            node.error.mean,
            node.noise_gain
        );
        sums.push(Sum {
            target: s.target,
            terms,
            acc_width: 0,
            acc_frac: accf[j],
            rounding: req.target.rounding,
            overflow: if node.saturates {
                Overflow::Saturate
            } else {
                Overflow::Wrap
            },
            note,
        });
    }
    let reg = |name: &str, j: Option<usize>| -> Register {
        let j = j.expect("validated datapath writes every state and signal");
        let node = &an.nodes[j];
        let guard = node.format.msb_weight().log2() - node.bound.log2();
        Register {
            name: name.to_string(),
            format: fmt(j),
            note: format!(
                "bound {:.6e}, MSB 2^{}, {:.2} bits of headroom over the bound, LSB 2^{}; {why}",
                node.bound,
                node.format.word as i32 - 1 - node.format.frac,
                guard,
                -node.format.frac
            ),
        }
    };
    let states = (0..dp.n_states())
        .map(|i| reg(&dp.state_names[i], writer(Target::State(i))))
        .collect();
    let signals = (0..dp.signal_names.len())
        .map(|i| reg(&dp.signal_names[i], writer(Target::Signal(i))))
        .collect();
    let outputs = req
        .outputs
        .iter()
        .enumerate()
        .map(|(i, o)| Port {
            name: o.name.clone(),
            format: fmt(writer(Target::Output(i)).expect("every output is written")),
        })
        .collect();
    let mut design = Design {
        format_version: FORMAT_VERSION,
        name: req.name.clone(),
        generator: GENERATOR.to_string(),
        sample_rate_hz: req.sample_rate_hz,
        realization: dp.realization.clone(),
        inputs: req
            .inputs
            .iter()
            .map(|p| Port {
                name: p.name.clone(),
                format: p.format,
            })
            .collect(),
        outputs,
        states,
        signals,
        coefficients,
        sums,
        latency: 1,
        clocks_per_sample: 1,
        schedule: None,
    };
    for j in 0..design.sums.len() {
        let w = design
            .required_acc_width(&design.sums[j])
            .ok_or_else(|| Error::Impossible {
                constraint: format!(
                    "accumulator of sum {j} ({}) in the {} realization",
                    an.nodes[j].name, dp.realization
                ),
                needed: "more than 128 bits: the coefficients span too many octaves for this form; use a better-conditioned realization (modal or balanced)".into(),
            })?;
        design.sums[j].acc_width = w;
        design.sums[j].note = format!("{}, accumulator {w} bits", design.sums[j].note);
    }
    design
        .validate()
        .map_err(|e| Error::Internal(format!("the lowered design is invalid: {e}")))?;
    Ok(design)
}
