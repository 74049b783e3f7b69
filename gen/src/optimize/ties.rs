//! Structural coefficient constraints ("ties"), kept by quantization.
//!
//! Coefficients that are equal, opposite or a power of two apart in the float datapath are
//! usually so by structure, not by chance: the `b0 = b2` of a section whose zeros lie on the
//! unit circle (`b0 z^2 + b1 z + b2` has its root product `b2 / b0 = 1`), the `b1 = 2 b0` of a
//! double zero at `z = -1`, the `h[k] = ±h[N-1-k]` of a linear-phase FIR. Quantized one by one
//! to different word lengths they come apart (a notch's `b0` and `b2` land at 1.315975e-2 and
//! 1.315987e-2, its zeros leave the unit circle and its depth becomes finite).
//!
//! [`detect`] finds such groups in a [`FloatDatapath`]: two non-trivial coefficients are tied
//! when their magnitudes are a power of two apart (ratio `2^k`, `k` an integer, including 1)
//! within [`TIE_REL_TOL`] and they belong together structurally: they multiply the same
//! operand (a DF2T section's numerator, the taps of a transposed FIR) or they are terms of
//! the same sum (a direct-form FIR, a row of a state space). The optimizer gives a group one
//! word length and one rounded magnitude ([`member_coefficient`]): every member is
//! `±2^shift` times the same raw code, so the relation holds exactly in the IR and every
//! backend inherits it. [`check`] reads a lowered design back and says whether each tie held.

use crate::analyze::wordlength::QCoef;
use crate::math::lti::StateSpace;
use crate::realize::float_datapath::FloatDatapath;
use qforge_model::{Design, Operand};
use serde::Serialize;

/// Largest relative difference of two magnitudes (after the power-of-two shift) that counts
/// as equal: float design tools leave structurally equal coefficients a few ulps apart (scipy's
/// `ellip` gives `b2 = 1.0000000000000004` for `b0 = 1`), and qforge's own section
/// factorization a few hundred; a chance coincidence within 1e-9 is rare, and tying it costs
/// at most a word length shared between two coefficients.
pub const TIE_REL_TOL: f64 = 1e-9;

/// One member of a tie: the term `(sum, term)` of the float datapath, whose value is
/// `(-1 if negative) * 2^shift * magnitude`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TieMember {
    /// Index of the sum in the datapath.
    pub sum: usize,
    /// Index of the term in that sum.
    pub term: usize,
    /// Whether the member is the negated magnitude.
    pub negative: bool,
    /// Power-of-two exponent relative to the group's magnitude.
    pub shift: i32,
}

/// A group of coefficients quantized together.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CoefficientTie {
    /// The common magnitude (mean of the members' shifted magnitudes), positive.
    pub magnitude: f64,
    /// Members in datapath order; the first has `shift = 0`.
    pub members: Vec<TieMember>,
}

impl CoefficientTie {
    /// Largest relative difference between a member's float value and its tied value.
    pub fn spread(&self, dp: &FloatDatapath) -> f64 {
        self.members
            .iter()
            .map(|m| {
                let c = dp.sums[m.sum].terms[m.term].coef;
                (c - tied_value(self.magnitude, m)).abs() / c.abs()
            })
            .fold(0.0, f64::max)
    }
}

/// The value a member takes for a group magnitude `mag`.
pub fn tied_value(mag: f64, m: &TieMember) -> f64 {
    let v = mag * 2f64.powi(m.shift);
    if m.negative {
        -v
    } else {
        v
    }
}

/// Whether `c` gets a multiplier at all (not 0, not ±2^k).
fn is_variable(c: f64) -> bool {
    !crate::realize::structures::is_trivial_coefficient(c) && c.is_finite()
}

/// `Some(k)` when `|a| = 2^k |b|` within [`TIE_REL_TOL`].
fn power_of_two_ratio(a: f64, b: f64) -> Option<i32> {
    let r = (a.abs() / b.abs()).log2();
    let k = r.round();
    // |ln(1 + d)| <= d (1 + d) for the small d of interest.
    ((r - k).abs() * std::f64::consts::LN_2 <= TIE_REL_TOL && k.abs() < 1000.0).then_some(k as i32)
}

/// The coefficient ties of a float datapath (see the module documentation), in datapath
/// order of their first member. Deterministic.
pub fn detect(dp: &FloatDatapath) -> Vec<CoefficientTie> {
    // Every variable term, in datapath order.
    let terms: Vec<(usize, usize, f64, Operand)> = dp
        .sums
        .iter()
        .enumerate()
        .flat_map(|(si, s)| {
            s.terms
                .iter()
                .enumerate()
                .filter(|(_, t)| is_variable(t.coef))
                .map(move |(ti, t)| (si, ti, t.coef, t.operand))
        })
        .collect();
    let n = terms.len();
    // Union-find over the structural pairs.
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    for a in 0..n {
        for b in a + 1..n {
            let (sa, _, ca, oa) = terms[a];
            let (sb, _, cb, ob) = terms[b];
            if (sa == sb || oa == ob) && power_of_two_ratio(ca, cb).is_some() {
                let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
                if ra != rb {
                    parent[ra.max(rb)] = ra.min(rb);
                }
            }
        }
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut slot: Vec<Option<usize>> = vec![None; n];
    for i in 0..n {
        let r = root(&mut parent, i);
        match slot[r] {
            Some(g) => groups[g].push(i),
            None => {
                slot[r] = Some(groups.len());
                groups.push(vec![i]);
            }
        }
    }
    groups
        .into_iter()
        .filter(|g| g.len() > 1)
        .map(|g| {
            let lead = terms[g[0]].2;
            let members: Vec<TieMember> = g
                .iter()
                .map(|&i| {
                    let (sum, term, c, _) = terms[i];
                    TieMember {
                        sum,
                        term,
                        negative: c < 0.0,
                        shift: power_of_two_ratio(c, lead).unwrap_or(0),
                    }
                })
                .collect();
            let magnitude = g
                .iter()
                .zip(&members)
                .map(|(&i, m)| terms[i].2.abs() * 2f64.powi(-m.shift))
                .sum::<f64>()
                / g.len() as f64;
            CoefficientTie { magnitude, members }
        })
        .collect()
}

/// A member's quantized coefficient from the group's quantized magnitude `q` (`q.raw > 0`):
/// the same raw code, negated for a negative member, its fraction bits shifted. `q.raw` is at
/// most `2^(w-1) - 1`, so the negation fits the same word.
pub fn member_coefficient(q: QCoef, m: &TieMember) -> QCoef {
    let raw = if m.negative { -q.raw } else { q.raw };
    let word = if raw >= 0 {
        65 - raw.leading_zeros()
    } else {
        65 - (!raw).leading_zeros()
    };
    QCoef {
        raw,
        frac: q.frac - m.shift,
        word,
    }
}

/// One tie as kept (or not) by a lowered design.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TieCheck {
    /// The IR names of the members (a member quantized to zero and left out is named by
    /// its float term).
    pub coefficients: Vec<String>,
    /// The relation of every member to the first, e.g. `k2_0 = k0_0, k1_0 = -2^1 k0_0`.
    pub relation: String,
    /// Largest relative difference of the float values from the tied magnitude.
    pub float_spread: f64,
    /// Whether the quantized values satisfy the relation exactly (`==`).
    pub kept: bool,
    /// Whether every member was quantized to zero (and left out) together.
    pub zero: bool,
}

/// The quantized value of the float term `(sum, term)` in `design` (lowered from `dp`):
/// `None` when the term was dropped (quantized to zero); weight-one terms are `1.0`.
fn design_value(
    dp: &FloatDatapath,
    design: &Design,
    sum: usize,
    term: usize,
) -> Option<(f64, String)> {
    let ds = design.sums.get(sum)?;
    let mut k = 0;
    for (ti, ft) in dp.sums[sum].terms.iter().enumerate() {
        let hit = ds.terms.get(k).filter(|t| t.operand == ft.operand);
        if ti == term {
            let t = hit?;
            return Some(match t.coef {
                Some(ci) => {
                    let c = &design.coefficients[ci];
                    (c.quantized_value(), c.name.clone())
                }
                None => (1.0, "1".into()),
            });
        }
        if hit.is_some() {
            k += 1;
        }
    }
    None
}

/// Every tie of `dp` checked on `design` (lowered from `dp`).
pub fn check(dp: &FloatDatapath, design: &Design) -> Vec<TieCheck> {
    detect(dp)
        .iter()
        .map(|tie| {
            let vals: Vec<Option<(f64, String)>> = tie
                .members
                .iter()
                .map(|m| design_value(dp, design, m.sum, m.term))
                .collect();
            let lead = vals[0].as_ref().map(|v| v.0);
            let kept = tie.members.iter().zip(&vals).all(|(m, v)| match (lead, v) {
                (None, None) => true,
                // The lead's magnitude times ±2^shift, exact in f64 (dyadic values).
                (Some(l), Some((x, _))) => *x == tied_value(l.abs(), m),
                _ => false,
            });
            let names: Vec<String> = vals
                .iter()
                .zip(&tie.members)
                .map(|(v, m)| {
                    v.as_ref().map_or(
                        format!("(term {} of sum {}, quantized to zero)", m.term, m.sum),
                        |v| v.1.clone(),
                    )
                })
                .collect();
            let first = &tie.members[0];
            let relation = names[1..]
                .iter()
                .zip(&tie.members[1..])
                .map(|(n, m)| {
                    let sign = if m.negative != first.negative {
                        "-"
                    } else {
                        ""
                    };
                    let scale = match m.shift {
                        0 => String::new(),
                        s if s > 0 => format!("2^{s} "),
                        s => format!("2^({s}) "),
                    };
                    format!("{n} = {sign}{scale}{}", names[0])
                })
                .collect::<Vec<_>>()
                .join(", ");
            TieCheck {
                coefficients: names,
                relation,
                float_spread: tie.spread(dp),
                kept,
                zero: vals.iter().all(|v| v.is_none()),
            }
        })
        .collect()
}

/// Zeros of a SISO filter that lie on the unit circle, float against quantized.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UnitCircleZeros {
    /// Float zeros within [`UNIT_CIRCLE_TOL`] of the unit circle.
    pub float_count: usize,
    /// For those, the largest `||z_q| - 1|` of the nearest quantized zero (computed zeros:
    /// about 1e-13 when the structure keeps them exactly on the circle).
    pub quantized_max_distance: f64,
    /// Whether every one is still on the circle (distance at most [`UNIT_CIRCLE_TOL`]).
    pub kept: bool,
}

/// A float zero this close to the unit circle counts as on it (computed zeros of a float
/// filter are accurate to about 1e-12 for simple zeros).
pub const UNIT_CIRCLE_TOL: f64 = 1e-9;

/// Linear phase of a FIR spec, kept or not by the quantized taps.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinearPhase {
    /// `symmetric` (`h[k] = h[N-1-k]`) or `antisymmetric` (`h[k] = -h[N-1-k]`).
    pub symmetry: String,
    /// Whether the quantized impulse response has it exactly (`==`).
    pub kept: bool,
}

/// The structural constraints of a design (report.json `structural_constraints`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StructuralReport {
    /// Coefficient ties of the chosen structure and whether quantization kept them.
    pub ties: Vec<TieCheck>,
    /// SISO filters with zeros on the unit circle: whether they stayed there.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unit_circle_zeros: Option<UnitCircleZeros>,
    /// FIR specs with symmetric or antisymmetric taps: whether the quantized taps keep it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub linear_phase: Option<LinearPhase>,
    /// One line for the report.
    pub summary: String,
}

/// Zeros of a SISO system ([`crate::realize::structures::siso_zeros`]). The QR iteration can stall on the
/// exactly structured matrices of quantized FIR forms (many exact zeros and equal entries);
/// then the zeros of the same system in coordinates rotated by a fixed Householder
/// reflection (zeros are invariant under a similarity) are taken.
fn zeros(ss: &StateSpace) -> Option<(Vec<nalgebra::Complex<f64>>, f64)> {
    if let Ok(z) = crate::realize::structures::siso_zeros(ss) {
        return Some(z);
    }
    let n = ss.n_states();
    let v = nalgebra::DVector::from_fn(n, |i, _| (i + 1) as f64);
    let t = nalgebra::DMatrix::identity(n, n) - (&v * v.transpose()) * (2.0 / v.norm_squared());
    let r = StateSpace {
        a: &t * &ss.a * &t,
        b: &t * &ss.b,
        c: &ss.c * &t,
        d: ss.d.clone(),
    };
    crate::realize::structures::siso_zeros(&r).ok()
}

/// The float zeros of a SISO system `float` on the unit circle, and how far the nearest
/// zeros of `quantized` are from it; `None` when not SISO or no zero is on the circle.
pub fn unit_circle(float: &StateSpace, quantized: &StateSpace) -> Option<UnitCircleZeros> {
    if float.n_inputs() != 1 || float.n_outputs() != 1 {
        return None;
    }
    let (zf, _) = zeros(float)?;
    let zq = zeros(quantized).map_or(Vec::new(), |z| z.0);
    let on: Vec<_> = zf
        .iter()
        .filter(|z| (z.norm() - 1.0).abs() <= UNIT_CIRCLE_TOL)
        .collect();
    if on.is_empty() {
        return None;
    }
    let d = on
        .iter()
        .map(|z| {
            zq.iter()
                .min_by(|a, b| (*a - **z).norm().total_cmp(&(*b - **z).norm()))
                .map_or(f64::INFINITY, |n| (n.norm() - 1.0).abs())
        })
        .fold(0.0, f64::max);
    Some(UnitCircleZeros {
        float_count: on.len(),
        quantized_max_distance: d,
        kept: d <= UNIT_CIRCLE_TOL,
    })
}

/// The structural constraints of `design` (lowered from `dp`, which realizes `kind`).
pub fn structural_report(
    dp: &FloatDatapath,
    design: &Design,
    kind: &crate::spec::FilterKind,
) -> StructuralReport {
    let ties = check(dp, design);
    let float = dp.node_system().map(|s| s.io_system());
    let quant = FloatDatapath::from_design(design)
        .node_system()
        .map(|s| s.io_system());
    let mut unit_circle_zeros = None;
    let mut linear_phase = None;
    if let (Ok(f), Ok(q)) = (&float, &quant) {
        unit_circle_zeros = unit_circle(f, q);
        if let crate::spec::FilterKind::Fir { taps } = kind {
            let n = taps.len();
            let sym = |s: f64| {
                (0..n).all(|k| {
                    let (a, b) = (taps[k], s * taps[n - 1 - k]);
                    (a - b).abs() <= TIE_REL_TOL * a.abs().max(b.abs())
                })
            };
            let which = if sym(1.0) {
                Some(("symmetric", 1.0))
            } else if sym(-1.0) {
                Some(("antisymmetric", -1.0))
            } else {
                None
            };
            if let Some((name, s)) = which {
                let h: Vec<f64> = q.impulse_response(n).iter().map(|m| m[(0, 0)]).collect();
                linear_phase = Some(LinearPhase {
                    symmetry: name.into(),
                    kept: (0..n).all(|k| h[k] == s * h[n - 1 - k]),
                });
            }
        }
    }
    let mut parts = Vec::new();
    if ties.is_empty() {
        parts.push(format!(
            "no equal, opposite or power-of-two related coefficients in the {} structure",
            dp.realization
        ));
    } else {
        let kept = ties.iter().filter(|t| t.kept).count();
        let zero = ties.iter().filter(|t| t.zero).count();
        parts.push(format!(
            "{kept} of {} coefficient ties kept exactly ({}){}",
            ties.len(),
            ties.iter()
                .filter(|t| !t.zero)
                .map(|t| {
                    if t.kept {
                        t.relation.clone()
                    } else {
                        format!("{} NOT kept", t.relation)
                    }
                })
                .collect::<Vec<_>>()
                .join("; "),
            if zero > 0 {
                format!(", {zero} of them with every member quantized to zero together")
            } else {
                String::new()
            }
        ));
    }
    if let Some(u) = &unit_circle_zeros {
        parts.push(format!(
            "{} zeros on the unit circle {} (quantized zeros within {:.1e} of it)",
            u.float_count,
            if u.kept { "kept" } else { "NOT kept" },
            u.quantized_max_distance
        ));
    }
    if let Some(l) = &linear_phase {
        parts.push(format!(
            "linear phase ({} taps) {}",
            l.symmetry,
            if l.kept { "kept exactly" } else { "NOT kept" }
        ));
    }
    StructuralReport {
        ties,
        unit_circle_zeros,
        linear_phase,
        summary: parts.join("; "),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realize::float_datapath::{FSum, FTerm};
    use qforge_model::Target;

    fn t(coef: f64, operand: Operand) -> FTerm {
        FTerm { coef, operand }
    }

    #[test]
    fn structural_pairs_are_tied_and_coincidences_across_are_not() {
        let (u, x0, x1) = (Operand::Input(0), Operand::State(0), Operand::State(1));
        let dp = FloatDatapath {
            realization: "t".into(),
            n_inputs: 1,
            n_outputs: 1,
            state_names: vec!["x0".into(), "x1".into()],
            signal_names: vec![],
            sums: vec![
                FSum {
                    target: Target::Output(0),
                    terms: vec![t(0.3, u), t(0.7, x0)],
                },
                FSum {
                    target: Target::State(0),
                    terms: vec![t(0.15 * (1.0 + 1e-12), u), t(0.4, x0), t(1.0, x1)],
                },
                FSum {
                    target: Target::State(1),
                    terms: vec![t(-0.3, u), t(0.7, x1), t(0.5, x0)],
                },
            ],
        };
        let ties = detect(&dp);
        // 0.3 u, 0.15 u, -0.3 u: one operand. 0.7 x0 / 0.7 x1: other sums and operands.
        // 1.0 and 0.5 are shifts, never tied.
        assert_eq!(ties.len(), 1, "{ties:?}");
        let m = &ties[0].members;
        assert_eq!(
            m.iter()
                .map(|m| (m.sum, m.term, m.negative, m.shift))
                .collect::<Vec<_>>(),
            vec![(0, 0, false, 0), (1, 0, false, -1), (2, 0, true, 0)]
        );
        assert!((ties[0].magnitude - 0.3).abs() < 1e-12);
        assert!(ties[0].spread(&dp) < 1e-12);
        // A relative difference above the tolerance is no tie.
        let mut far = dp.clone();
        far.sums[1].terms[0].coef = 0.15 * (1.0 + 1e-6);
        far.sums[2].terms[0].coef = -0.31;
        assert!(detect(&far).is_empty());
    }

    #[test]
    fn members_share_one_raw_code() {
        let q = crate::analyze::wordlength::quantize_coefficient(0.3, 8).unwrap();
        let neg_half = TieMember {
            sum: 0,
            term: 0,
            negative: true,
            shift: -1,
        };
        let c = member_coefficient(q, &neg_half);
        assert_eq!((c.raw, c.frac, c.word), (-77, 9, 8));
        assert_eq!(c.value(), -q.value() / 2.0);
        // The largest positive code negates within the same word.
        let top = crate::analyze::wordlength::quantize_coefficient(0.99, 8).unwrap();
        assert_eq!(top.raw, 127);
        let c = member_coefficient(top, &neg_half);
        assert_eq!((c.raw, c.word), (-127, 8));
    }
}
