//! Realizations: the float reference system turned into candidate structures.
//!
//! Every structure is registered once in [`structures`] (name, one-line doc, applicability
//! predicate, builder), so every test tier iterates over the same table and a new structure
//! cannot skip one. [`candidates`] builds every applicable structure from the discrete float
//! reference and verifies it against the reference impulse response; a structure that fails
//! (numerically or by its own preconditions) is reported with its reason, never a panic.
//!
//! Structures:
//! - `given`: the state space as given.
//! - `balanced`: internally balanced (both Gramians `diag(Hankel singular values)`).
//! - `modal`: block-diagonal real modal form, 2x2 blocks in normal form
//!   `[[σ, ω], [-ω, σ]]`, each state scaled to unit L2 gain from the inputs.
//! - `sos_cascade`: SISO IIR as a cascade of DF2T second-order sections (and one
//!   first-order section for odd order), L1-scaled between sections.
//! - `delta_sos`: SISO IIR with a pole near z = 1: the same sections (pairing, order,
//!   L1 scaling) as `sos_cascade`, each a delta-operator DF2T section
//!   ([`delta_cascade_datapath`]): every state an accumulator `s <- s + ...`, the
//!   coefficients the small distances of the roots from z = 1.
//! - `sos_given`: an `sos` spec's own sections, in the given order and pairing, as DF2T
//!   sections L1-scaled between sections.
//! - `fir_direct`, `fir_transposed`: SISO FIR tapped delay lines.
//! - `fir_symmetric`: a linear-phase (symmetric or antisymmetric) FIR as a direct form with
//!   pre-adders: `y = Σ c_k (u[k-i] ± u[k-(N-1-i)])`, one multiplier per tap pair.
//!
//! Every structure starts from the float reference ([`candidates_for`]): its roots when the
//! spec gives them (tf, zpk, sos, Tustin of those), so that one filter given as tf, zpk or
//! sos gets the same candidates; the modal form of a zpk comes from its partial fractions
//! (repeated poles as real Jordan chains), the cascade from its pairing; FIR is recognized by
//! structure (taps, all poles exactly at the origin, or a nilpotent-by-pattern `A`).

use crate::math::linalg;
use crate::math::lti::StateSpace;
use crate::math::sections::Zpk;
use crate::realize::float_datapath::{FSum, FTerm, FloatDatapath, Operand, Target};
use crate::reference::float_reference::{FloatReference, ReferenceStructure};
use crate::spec::FilterKind;
use nalgebra::{Complex, DMatrix};

/// Samples of impulse response compared by [`equivalence_error`] in [`candidates`].
pub const VERIFY_SAMPLES: usize = 2000;
/// Largest equivalence error (relative to each path's peak) [`candidates`] accepts.
pub const VERIFY_TOL: f64 = 1e-8;
/// Smallest Hankel singular value, relative to the largest, of a minimal realization.
pub const MIN_HSV_REL: f64 = 1e-13;
/// Two poles closer than this (relative to `max(1, |p|)`) count as repeated.
pub const REPEATED_POLE_TOL: f64 = 1e-7;
/// Computed zeros closer to the origin than this are taken as exactly at the origin.
pub const ORIGIN_ZERO_TOL: f64 = 1e-6;
/// Largest condition number of the modal transformation accepted.
pub const MODAL_COND_MAX: f64 = 1e10;

/// What a structure is built from.
#[derive(Debug, Clone, Copy)]
pub struct Context<'a> {
    /// The discrete float reference system.
    pub ss: &'a StateSpace,
    /// The spec's filter description, when known (e.g. FIR taps).
    pub kind: Option<&'a FilterKind>,
    /// What the float reference knows exactly (roots, sections, taps), when known.
    pub structure: Option<&'a ReferenceStructure>,
}

impl<'a> Context<'a> {
    /// A context of a bare state space (no spec, no known structure).
    pub fn new(ss: &'a StateSpace, kind: Option<&'a FilterKind>) -> Context<'a> {
        Context {
            ss,
            kind,
            structure: None,
        }
    }

    /// The continuous zpk and sample period of a ZOH-discretized reference.
    fn zoh(&self) -> Option<(&'a Zpk, f64)> {
        self.structure
            .and_then(|s| s.continuous_zoh.as_ref())
            .map(|(z, t)| (z, *t))
    }

    /// The discrete zpk the reference knows (SISO, not FIR).
    fn zpk(&self) -> Option<&'a Zpk> {
        self.structure
            .filter(|s| !s.is_fir())
            .and_then(|s| s.zpk.as_ref())
    }
}

/// One registered structure.
pub struct Structure {
    /// Name, also the datapath's `realization`.
    pub name: &'static str,
    /// One-line description.
    pub doc: &'static str,
    /// Whether the structure applies to the system at all.
    pub applies: fn(&Context) -> bool,
    /// Builds the datapath (only called when `applies`); an error says why it failed.
    pub build: fn(&Context) -> Result<FloatDatapath, String>,
}

static STRUCTURES: [Structure; 11] = [
    Structure {
        name: "given",
        doc: "the state space (A, B, C, D) as given",
        applies: |_| true,
        build: |c| Ok(FloatDatapath::from_state_space(c.ss, "given")),
    },
    Structure {
        name: "balanced",
        doc: "internally balanced: both Gramians equal diag(Hankel singular values)",
        // Not for an FIR: its balanced form is a dense n x n `A` (n^2 + 2n + 1 products
        // against the n + 1 taps of the delay line), never the cheaper one, and its
        // analysis alone took most of an FIR's design time.
        applies: |c| c.ss.n_states() > 0 && !is_fir(c),
        build: |c| {
            balanced_realization(c.ss).map(|(s, _)| FloatDatapath::from_state_space(&s, "balanced"))
        },
    },
    Structure {
        name: "modal",
        doc: "block-diagonal real modal form, 2x2 normal-form blocks, unit L2 state gains",
        applies: |c| c.ss.n_states() > 0 && !is_fir(c),
        build: |c| modal_state_space(c).map(|s| FloatDatapath::from_state_space(&s, "modal")),
    },
    Structure {
        name: "delta_modal",
        doc: "delta operator on the modal form: x <- x + (A - I) x + B u, for poles near z = 1",
        applies: |c| c.ss.n_states() > 0 && !is_fir(c) && oversampled(c),
        build: |c| {
            modal_state_space(c).map(|s| FloatDatapath::from_state_space_delta(&s, "delta_modal"))
        },
    },
    Structure {
        name: "delta_balanced",
        doc: "delta operator on the balanced form: x <- x + (A - I) x + B u, for poles near z = 1",
        applies: |c| c.ss.n_states() > 0 && !is_fir(c) && oversampled(c),
        build: |c| {
            balanced_realization(c.ss)
                .map(|(s, _)| FloatDatapath::from_state_space_delta(&s, "delta_balanced"))
        },
    },
    Structure {
        name: "sos_cascade",
        doc: "SISO IIR: cascade of DF2T second-order sections, L1-scaled between sections",
        applies: |c| is_siso(c.ss) && c.ss.n_states() > 0 && !is_fir(c),
        build: sos_cascade,
    },
    Structure {
        name: "delta_sos",
        doc: "SISO IIR: cascade of delta-operator DF2T sections (Kauraniemi et al.), poles 1e-4..1e-3 from z = 1",
        applies: |c| {
            is_siso(c.ss)
                && c.ss.n_states() > 0
                && !is_fir(c)
                && oversampled(c)
                && nearest_to_one(c) >= DELTA_SOS_MIN
        },
        build: delta_sos,
    },
    Structure {
        name: "sos_given",
        doc: "an sos spec's own sections as given (DF2T), L1-scaled between sections",
        applies: |c| !is_fir(c) && c.structure.is_some_and(|s| s.sos.is_some()),
        build: sos_given,
    },
    Structure {
        name: "fir_direct",
        doc: "SISO FIR: direct-form tapped delay line of past inputs",
        applies: is_fir,
        build: |c| fir_taps(c).map(|h| fir_direct(&h)),
    },
    Structure {
        name: "fir_transposed",
        doc: "SISO FIR: transposed form (a chain of adders fed by h_i u)",
        applies: is_fir,
        build: |c| fir_taps(c).map(|h| fir_transposed(&h)),
    },
    Structure {
        name: "fir_symmetric",
        doc: "SISO linear-phase FIR: direct form with pre-adders, one multiplier per tap pair",
        applies: |c| is_fir(c) && fir_taps(c).is_ok_and(|h| fir_symmetry(&h).is_some()),
        build: |c| {
            fir_taps(c).and_then(|h| match fir_symmetry(&h) {
                Some(s) => Ok(fir_symmetric(&h, s)),
                None => Err("fir_symmetric: the taps are not (anti)symmetric".into()),
            })
        },
    },
];

/// The modal state space of a context: from the known discrete roots, else per mode from
/// the continuous roots of a ZOH reference, else from eigenvectors.
fn modal_state_space(c: &Context) -> Result<StateSpace, String> {
    match (c.zpk(), c.zoh()) {
        (Some(z), _) => modal_from_zpk(z).map(|(_, s)| s),
        (None, Some((z, t))) => modal_from_zoh(z, t)
            .map(|(_, s)| s)
            .or_else(|_| modal_realization(c.ss)),
        (None, None) => modal_realization(c.ss),
    }
}

/// A pole closer than this to z = 1 makes the delta-operator structures applicable.
pub const DELTA_NEAR_ONE: f64 = 1e-3;

/// Whether the delta-operator structures are offered at all ([`set_delta_forms`]).
static DELTA_FORMS: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);

/// Offers (the default) or leaves out the delta-operator structures (`delta_modal`,
/// `delta_balanced`, `delta_sos`) for the rest of the process: `qforge design --no-delta`,
/// to measure what they save.
pub fn set_delta_forms(on: bool) {
    DELTA_FORMS.store(on, std::sync::atomic::Ordering::Relaxed);
}

/// Whether some pole lies within [`DELTA_NEAR_ONE`] of z = 1 (a highly oversampled
/// filter): there the shift-operator coefficients crowd against 1 and the delta operator
/// `delta = (z - 1)` keeps their distance from 1 as the coefficient instead. Always false
/// when the delta forms are switched off ([`set_delta_forms`]).
fn oversampled(c: &Context) -> bool {
    if !DELTA_FORMS.load(std::sync::atomic::Ordering::Relaxed) {
        return false;
    }
    let near = |p: &Complex<f64>| (p - Complex::new(1.0, 0.0)).norm() < DELTA_NEAR_ONE;
    match c.structure.and_then(|s| s.poles.as_ref()) {
        Some(poles) => poles.iter().any(near),
        None => c.ss.a.complex_eigenvalues().iter().any(near),
    }
}

/// `delta_sos` is offered only while the nearest pole is at least this far from z = 1.
/// Closer, its last accumulator moves by a few LSBs per sample and rounds nearly the same
/// way for many samples: the white-noise analysis under-predicted the 10 Hz notch at 1 MSPS
/// (poles 6.3e-5 from z = 1) by 21 dB against the corpus reference over 2^20 samples, and
/// that design missed its budget by 1.38x where qforge's own shorter stimuli passed it
/// (tests/corpus.rs). At 6.3e-4 (a 100 Hz low-pass at 1 MSPS) prediction and measurement
/// agree (1.59e-5 / 1.52e-5). Until the analysis models correlated accumulator rounding the
/// registry does not offer it closer than this; [`delta_sos`] still builds it.
pub const DELTA_SOS_MIN: f64 = 1e-4;

/// The smallest distance of a pole from z = 1.
fn nearest_to_one(c: &Context) -> f64 {
    let d = |p: &Complex<f64>| (p - Complex::new(1.0, 0.0)).norm();
    match c.structure.and_then(|s| s.poles.as_ref()) {
        Some(poles) => poles.iter().map(d).fold(f64::INFINITY, f64::min),
        None => {
            c.ss.a
                .complex_eigenvalues()
                .iter()
                .map(d)
                .fold(f64::INFINITY, f64::min)
        }
    }
}

/// Every registered structure, in report order.
pub fn structures() -> &'static [Structure] {
    &STRUCTURES
}

/// One applicable structure for a system: its datapath or why it could not be built.
#[derive(Debug, Clone)]
pub struct Candidate {
    /// The structure's name.
    pub structure: &'static str,
    /// The verified datapath, or the reason it failed.
    pub datapath: Result<FloatDatapath, String>,
}

impl Candidate {
    /// Non-trivial multipliers of the datapath (see [`multiplier_count`]); `None` if it failed.
    pub fn multipliers(&self) -> Option<usize> {
        self.datapath.as_ref().ok().map(multiplier_count)
    }
}

/// Every applicable structure built from a spec's float reference (its state space and
/// what it knows exactly), each verified against the reference ([`equivalence_error`] over
/// [`VERIFY_SAMPLES`] samples at most [`VERIFY_TOL`]).
pub fn candidates_for(reference: &FloatReference, kind: Option<&FilterKind>) -> Vec<Candidate> {
    candidates_in(Context {
        ss: &reference.ss,
        kind,
        structure: Some(&reference.structure),
    })
}

/// Every applicable structure built from a bare state space `ss` (no known roots), each
/// verified against it as [`candidates_for`] does.
pub fn candidates(ss: &StateSpace, kind: Option<&FilterKind>) -> Vec<Candidate> {
    candidates_in(Context::new(ss, kind))
}

/// Every applicable structure of a context, each verified against its state space as
/// [`candidates_for`] does.
pub fn candidates_in(ctx: Context) -> Vec<Candidate> {
    let ss = ctx.ss;
    structures()
        .iter()
        .filter(|s| (s.applies)(&ctx))
        .map(|s| Candidate {
            structure: s.name,
            datapath: (s.build)(&ctx).and_then(|dp| {
                let e = equivalence_error(ss, &dp, VERIFY_SAMPLES)?;
                if e <= VERIFY_TOL {
                    Ok(dp)
                } else {
                    Err(format!(
                        "{}: impulse response or DC gain differs from the reference by \
                         {e:.3e} of its scale (limit {VERIFY_TOL:e})",
                        s.name
                    ))
                }
            }),
        })
        .collect()
}

/// How far the datapath's input-output system is from `reference`, the smaller of two
/// measures (worst path of each; a path that is zero in the reference is measured against
/// the largest scale of all paths): the largest impulse-response difference over `len`
/// samples relative to the path's peak there, and the larger of the summed difference and
/// the DC-gain difference relative to the larger of the summed response and |DC gain|.
pub fn equivalence_error(
    reference: &StateSpace,
    dp: &FloatDatapath,
    len: usize,
) -> Result<f64, String> {
    let sys = dp.node_system()?.io_system();
    if sys.n_inputs() != reference.n_inputs() || sys.n_outputs() != reference.n_outputs() {
        return Err(format!(
            "{}: {} inputs / {} outputs, reference {} / {}",
            dp.realization,
            sys.n_inputs(),
            sys.n_outputs(),
            reference.n_inputs(),
            reference.n_outputs()
        ));
    }
    let hr = reference.impulse_response(len);
    let hd = sys.impulse_response(len);
    let (p, m) = (reference.n_outputs(), reference.n_inputs());
    // Per path: the summed impulse-response difference over the window and the DC-gain
    // difference, against the larger of the reference's summed response over the window
    // and its |DC gain|. A filter much slower than the window has barely started to
    // respond: its early impulse response is a cancellation of modal terms, and a scale of
    // the window's peak alone would turn float64 rounding into a large relative error.
    let mut scale = DMatrix::<f64>::zeros(p, m);
    let mut err = DMatrix::<f64>::zeros(p, m);
    let mut peak = DMatrix::<f64>::zeros(p, m);
    let mut err_peak = DMatrix::<f64>::zeros(p, m);
    for (r, d) in hr.iter().zip(&hd) {
        for k in 0..p * m {
            scale[k] += r[k].abs();
            err[k] += (r[k] - d[k]).abs();
            peak[k] = peak[k].max(r[k].abs());
            err_peak[k] = err_peak[k].max((r[k] - d[k]).abs());
        }
    }
    let by_peak = worst_relative(&err_peak, &peak, &dp.realization)?;
    if let (Ok(dr), Ok(dd)) = (reference.dc_gain(), sys.dc_gain()) {
        for k in 0..p * m {
            if dr[k].is_finite() && dd[k].is_finite() {
                scale[k] = scale[k].max(dr[k].abs());
                err[k] = err[k].max((dr[k] - dd[k]).abs());
            }
        }
    }
    let by_scale = worst_relative(&err, &scale, &dp.realization)?;
    // Either measure passing is agreement: the peak measure (the largest sample difference
    // against the window's peak) misjudges a filter much slower than the window, the scale
    // measure's DC gain, solved with `I - A`, misjudges a form that is ill conditioned at
    // z = 1 (a DF2T notch 1e-6 from it); a wrong coefficient fails both.
    Ok(by_peak.min(by_scale))
}

/// The worst path's `err / scale` (a zero-scale path against the largest scale of all).
fn worst_relative(err: &DMatrix<f64>, scale: &DMatrix<f64>, what: &str) -> Result<f64, String> {
    let overall = scale.iter().cloned().fold(0.0, f64::max);
    let mut worst = 0.0f64;
    for k in 0..err.len() {
        let sc = if scale[k] > 0.0 { scale[k] } else { overall };
        let e = if sc > 0.0 { err[k] / sc } else { err[k] };
        if !e.is_finite() {
            return Err(format!("{what}: impulse response is not finite"));
        }
        worst = worst.max(e);
    }
    Ok(worst)
}

/// A coefficient that needs no multiplier: 0, ±1 or ± a power of two.
pub fn is_trivial_coefficient(c: f64) -> bool {
    c == 0.0 || (c.is_normal() && c.to_bits() & ((1u64 << 52) - 1) == 0)
}

/// Number of terms whose coefficient is not trivial ([`is_trivial_coefficient`]).
pub fn multiplier_count(dp: &FloatDatapath) -> usize {
    dp.sums
        .iter()
        .flat_map(|s| &s.terms)
        .filter(|t| !is_trivial_coefficient(t.coef))
        .count()
}

/// Largest over smallest coefficient magnitude (non-zero coefficients; 1 if none).
pub fn coefficient_span(dp: &FloatDatapath) -> f64 {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for t in dp.sums.iter().flat_map(|s| &s.terms) {
        let a = t.coef.abs();
        if a > 0.0 {
            lo = lo.min(a);
            hi = hi.max(a);
        }
    }
    if hi > 0.0 {
        hi / lo
    } else {
        1.0
    }
}

/// Largest over smallest magnitude of the non-zero state-to-state coefficients (the `A`
/// part: terms of a state's sum reading a state; 1 if none). Unlike [`coefficient_span`]
/// it is not dominated by the feed-through `D`, which no similarity changes.
pub fn dynamics_span(dp: &FloatDatapath) -> f64 {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for s in dp
        .sums
        .iter()
        .filter(|s| matches!(s.target, Target::State(_)))
    {
        for t in s
            .terms
            .iter()
            .filter(|t| matches!(t.operand, Operand::State(_)))
        {
            let a = t.coef.abs();
            if a > 0.0 {
                lo = lo.min(a);
                hi = hi.max(a);
            }
        }
    }
    if hi > 0.0 {
        hi / lo
    } else {
        1.0
    }
}

fn is_siso(ss: &StateSpace) -> bool {
    ss.n_inputs() == 1 && ss.n_outputs() == 1
}

/// FIR by structure: a SISO system given as FIR taps, whose reference knows it is an FIR
/// (every pole exactly at the origin), or whose `A` is nilpotent by its sparsity pattern
/// ([`crate::reference::float_reference::structurally_nilpotent`]). Never a numerical nilpotency test: a
/// well-damped IIR filter's `A^n` can be tiny without being zero.
fn is_fir(c: &Context) -> bool {
    if !is_siso(c.ss) {
        return false;
    }
    if matches!(c.kind, Some(FilterKind::Fir { .. })) {
        return true;
    }
    match c.structure {
        Some(s) => s.is_fir(),
        None => crate::reference::float_reference::structurally_nilpotent(&c.ss.a),
    }
}

/// `L` with `X = L L^T` for a symmetric positive semidefinite `X` (symmetric eigen;
/// negative round-off eigenvalues clamped to zero).
fn psd_factor(x: &DMatrix<f64>) -> DMatrix<f64> {
    let e = linalg::symmetrize(x).symmetric_eigen();
    let mut l = e.eigenvectors.clone();
    for j in 0..l.ncols() {
        l.column_mut(j).scale_mut(e.eigenvalues[j].max(0.0).sqrt());
    }
    l
}

/// The controllability and observability Gramians of a stable system.
pub fn gramians(ss: &StateSpace) -> Result<(DMatrix<f64>, DMatrix<f64>), String> {
    let wc = linalg::dlyap(&ss.a, &(&ss.b * ss.b.transpose()))
        .map_err(|e| format!("controllability Gramian: {e}"))?;
    let wo = linalg::dlyap_obs(&ss.a, &(ss.c.transpose() * &ss.c))
        .map_err(|e| format!("observability Gramian: {e}"))?;
    Ok((linalg::symmetrize(&wc), linalg::symmetrize(&wo)))
}

/// The internally balanced realization and its Hankel singular values (descending).
///
/// The system is first diagonally balanced ([`linalg::balance`] on `A`, exact powers of
/// two), so that badly scaled systems (stm32_kalman6: entries 1e-33..1e27) give usable
/// Gramians; then the square-root method: `Wc = Lc Lc^T`, `Wo = Lo Lo^T`,
/// `Lo^T Lc = U S V^T`, `T = Lc V S^-1/2`, `T^-1 = S^-1/2 U^T Lo^T`. Both Gramians of the
/// result are `S`. Each state's sign is chosen so that its first output coefficient is
/// non-negative. A non-minimal system (a Hankel singular value below [`MIN_HSV_REL`] of the
/// largest) is an error.
pub fn balanced_realization(ss: &StateSpace) -> Result<(StateSpace, Vec<f64>), String> {
    if !ss.is_stable() {
        return Err("balanced: the system is not stable (Gramians need |poles| < 1)".into());
    }
    let s0 = ss.diagonally_balanced();
    let (wc, wo) = gramians(&s0)?;
    let lc = psd_factor(&wc);
    let lo = psd_factor(&wo);
    let svd = (lo.transpose() * &lc).svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let n = ss.n_states();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| svd.singular_values[j].total_cmp(&svd.singular_values[i]));
    let hsv: Vec<f64> = order.iter().map(|&i| svd.singular_values[i]).collect();
    if hsv[0] <= 0.0 || hsv[n - 1] < MIN_HSV_REL * hsv[0] {
        return Err(format!(
            "balanced: the system is not minimal (Hankel singular values {:.3e}..{:.3e})",
            hsv[n - 1],
            hsv[0]
        ));
    }
    let mut t = DMatrix::<f64>::zeros(n, n);
    let mut ti = DMatrix::<f64>::zeros(n, n);
    for (k, &i) in order.iter().enumerate() {
        let s = hsv[k].sqrt();
        t.set_column(k, &((&lc * vt.row(i).transpose()) / s));
        ti.set_row(k, &((u.column(i).transpose() * lo.transpose()) / s));
    }
    let mut r = StateSpace {
        a: &ti * &s0.a * &t,
        b: &ti * &s0.b,
        c: &s0.c * &t,
        d: s0.d.clone(),
    };
    for k in 0..n {
        if r.c.nrows() > 0 && r.c[(0, k)] < 0.0 {
            flip_state(&mut r, k);
        }
    }
    Ok((r, hsv))
}

fn flip_state(s: &mut StateSpace, k: usize) {
    s.a.row_mut(k).neg_mut();
    s.a.column_mut(k).neg_mut();
    s.b.row_mut(k).neg_mut();
    s.c.column_mut(k).neg_mut();
}

/// One mode of the modal form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// A real pole: one state.
    Real(f64),
    /// A complex pair `σ ± iω` (`ω > 0`): two states with the block `[[σ, ω], [-ω, σ]]`.
    Pair {
        /// Real part.
        sigma: f64,
        /// Imaginary part, positive.
        omega: f64,
    },
}

/// The modes of `a`: its poles, each conjugate pair once (`ω > 0`); repeated poles are an error.
fn modes_of(a: &DMatrix<f64>) -> Result<Vec<Complex<f64>>, String> {
    let poles = linalg::eigenvalues(a).map_err(|e| format!("modal: eigenvalues: {e}"))?;
    for i in 0..poles.len() {
        for j in i + 1..poles.len() {
            if (poles[i] - poles[j]).norm() <= REPEATED_POLE_TOL * poles[i].norm().max(1.0) {
                return Err(format!(
                    "modal: repeated pole {:.6}{:+.6}i (a Jordan block has no diagonal modal \
                     form)",
                    poles[i].re, poles[i].im
                ));
            }
        }
    }
    let scale = poles.iter().map(|p| p.norm()).fold(0.0, f64::max).max(1.0);
    let mut m: Vec<Complex<f64>> = poles
        .into_iter()
        .filter(|p| p.im >= 0.0 || p.im.abs() <= 1e-14 * scale)
        .map(|p| {
            if p.im.abs() <= 1e-14 * scale {
                Complex::new(p.re, 0.0)
            } else {
                p
            }
        })
        .collect();
    // Real modes first, then pairs; each group by decreasing radius.
    m.sort_by(|x, y| {
        (x.im != 0.0)
            .cmp(&(y.im != 0.0))
            .then(y.norm().total_cmp(&x.norm()))
    });
    Ok(m)
}

/// A unit eigenvector of `a` for `lambda`: the right singular vector of `a - lambda I` of
/// the smallest singular value.
fn eigenvector(a: &DMatrix<f64>, lambda: Complex<f64>) -> nalgebra::DVector<Complex<f64>> {
    let n = a.nrows();
    let m = DMatrix::from_fn(n, n, |i, j| {
        Complex::new(a[(i, j)], 0.0)
            - if i == j {
                lambda
            } else {
                Complex::new(0.0, 0.0)
            }
    });
    let svd = m.svd(false, true);
    let vt = svd.v_t.unwrap();
    let k = (0..n)
        .min_by(|&i, &j| svd.singular_values[i].total_cmp(&svd.singular_values[j]))
        .unwrap();
    vt.row(k).adjoint()
}

/// The real modal realization, the modes in state order (real poles first, then pairs).
///
/// From the balanced realization ([`balanced_realization`], well conditioned even when the
/// given one is not): eigenvectors `v` by SVD of `A - λI`; a real pole gives the column
/// `v`, a pair `σ + iω` the columns `[Re v, Im v]`, for which `A [Re v, Im v] =
/// [Re v, Im v] [[σ, ω], [-ω, σ]]`. The computed `T^-1 A T` must be block diagonal to
/// 1e-9 of `||A||`; the blocks are then set to their exact normal form (off-block entries
/// exactly zero). Each block is finally rotated (which keeps the normal form) so that its
/// two states have the same controllability-Gramian diagonal, and scaled so that diagonal
/// is 1: every state has unit L2 gain from the inputs. Errors: repeated poles (Jordan
/// blocks), an ill-conditioned modal basis, or an uncontrollable mode.
pub fn modal_realization(ss: &StateSpace) -> Result<StateSpace, String> {
    modal_with_modes(ss).map(|(_, s)| s)
}

/// [`modal_realization`] with its modes, in state order (a pair takes two states).
pub fn modal_with_modes(ss: &StateSpace) -> Result<(Vec<Mode>, StateSpace), String> {
    let (base, _) = balanced_realization(ss).map_err(|e| format!("modal: {e}"))?;
    modal_parts(&base)
}

fn modal_parts(base: &StateSpace) -> Result<(Vec<Mode>, StateSpace), String> {
    let n = base.n_states();
    let ms = modes_of(&base.a)?;
    let mut t = DMatrix::<f64>::zeros(n, n);
    let mut modes = Vec::new();
    let mut k = 0;
    for &l in &ms {
        let v = eigenvector(&base.a, l);
        if l.im == 0.0 {
            // The null vector of a real matrix is real up to a phase: rotate it real.
            let (imax, _) = v.iter().enumerate().fold((0, 0.0), |acc, (i, z)| {
                if z.norm() > acc.1 {
                    (i, z.norm())
                } else {
                    acc
                }
            });
            let ph = v[imax] / v[imax].norm();
            for i in 0..n {
                t[(i, k)] = (v[i] / ph).re;
            }
            modes.push(Mode::Real(l.re));
            k += 1;
        } else {
            for i in 0..n {
                t[(i, k)] = v[i].re;
                t[(i, k + 1)] = v[i].im;
            }
            modes.push(Mode::Pair {
                sigma: l.re,
                omega: l.im,
            });
            k += 2;
        }
    }
    if k != n {
        return Err(format!("modal: found {k} modal states for {n} states"));
    }
    let ti = linalg::solve(&t, &DMatrix::identity(n, n), "modal basis")
        .map_err(|e| format!("modal: {e}"))?;
    let cond = linalg::norm1(&t) * linalg::norm1(&ti);
    if cond.is_nan() || cond > MODAL_COND_MAX {
        return Err(format!(
            "modal: the modal basis is ill conditioned (cond_1 {cond:.3e} > {MODAL_COND_MAX:e}; \
             nearly repeated poles)"
        ));
    }
    let am = &ti * &base.a * &t;
    // Exact block-diagonal normal form, with the residual checked.
    let mut a = DMatrix::<f64>::zeros(n, n);
    let mut k = 0;
    let mut blocks = Vec::new();
    for m in &mut modes {
        match m {
            Mode::Real(p) => {
                *p = am[(k, k)];
                a[(k, k)] = *p;
                blocks.push((k, 1));
                k += 1;
            }
            Mode::Pair { sigma, omega } => {
                *sigma = 0.5 * (am[(k, k)] + am[(k + 1, k + 1)]);
                *omega = 0.5 * (am[(k, k + 1)] - am[(k + 1, k)]);
                a[(k, k)] = *sigma;
                a[(k + 1, k + 1)] = *sigma;
                a[(k, k + 1)] = *omega;
                a[(k + 1, k)] = -*omega;
                blocks.push((k, 2));
                k += 2;
            }
        }
    }
    let resid = (&am - &a).amax();
    if resid.is_nan() || resid > 1e-9 * base.a.amax().max(1e-300) {
        return Err(format!(
            "modal: T^-1 A T is not block diagonal (residual {resid:.3e})"
        ));
    }
    let mut s = StateSpace {
        a,
        b: &ti * &base.b,
        c: &base.c * &t,
        d: base.d.clone(),
    };
    // Rotate and scale each block to unit controllability-Gramian diagonal.
    let (wc, _) = gramians(&s).map_err(|e| format!("modal: {e}"))?;
    for &(k, size) in &blocks {
        if size == 1 {
            let g = wc[(k, k)];
            if g.is_nan() || g <= 0.0 {
                return Err(format!("modal: mode {k} is not controllable"));
            }
            let sc = g.sqrt();
            s.b.row_mut(k).unscale_mut(sc);
            s.c.column_mut(k).scale_mut(sc);
        } else {
            let (p, q, r) = (wc[(k, k)], wc[(k, k + 1)], wc[(k + 1, k + 1)]);
            let th = 0.5 * (-(p - r)).atan2(2.0 * q);
            let (sn, cs) = th.sin_cos();
            let g = p * cs * cs + 2.0 * q * cs * sn + r * sn * sn;
            if g.is_nan() || g <= 0.0 {
                return Err(format!(
                    "modal: mode at states {k}, {} is not controllable",
                    k + 1
                ));
            }
            let sc = g.sqrt();
            // x = (sc R) x', R = [[c, -s], [s, c]]: B' = R^T B / sc, C' = sc C R.
            for j in 0..s.b.ncols() {
                let (b0, b1) = (s.b[(k, j)], s.b[(k + 1, j)]);
                s.b[(k, j)] = (cs * b0 + sn * b1) / sc;
                s.b[(k + 1, j)] = (-sn * b0 + cs * b1) / sc;
            }
            for i in 0..s.c.nrows() {
                let (c0, c1) = (s.c[(i, k)], s.c[(i, k + 1)]);
                s.c[(i, k)] = sc * (cs * c0 + sn * c1);
                s.c[(i, k + 1)] = sc * (-sn * c0 + cs * c1);
            }
        }
    }
    for (k, size) in blocks {
        if size == 1 && s.c.nrows() > 0 && s.c[(0, k)] < 0.0 {
            flip_state(&mut s, k);
        }
    }
    Ok((modes, s))
}

/// The real modal realization of a discrete zpk from its partial fractions
/// ([`crate::math::sections::partial_fractions`]), no eigenvector computation: a simple real pole
/// is one state, a simple pair the normal-form block `[[σ, ω], [-ω, σ]]`, and a pole of
/// multiplicity m a real Jordan chain (m states with the pole on the diagonal and a coupling
/// to the next state, or m normal-form blocks coupled by `I_2`), the chain's last state fed
/// by the input. Real modes first, then pairs, each by decreasing radius; every block is
/// then rotated and scaled to unit controllability-Gramian diagonal as in
/// [`modal_realization`].
pub fn modal_from_zpk(zpk: &Zpk) -> Result<(Vec<Mode>, StateSpace), String> {
    let (d, terms) = crate::math::sections::partial_fractions(zpk);
    modal_from_terms(d, terms)
}

/// The real modal realization of the exact ZOH (over `t` seconds) of a continuous zpk,
/// mode by mode from its continuous partial fractions ([`crate::math::c2d::zoh_mode`]):
/// `r / (s - p)` becomes `r T φ(p T) / (z - e^(p T))`, no matrix exponential and no
/// eigenvectors, so poles within 1e-6 of z = 1 keep their full relative accuracy. Repeated
/// continuous poles have no per-mode closed form here: an error (the caller falls back to
/// the eigenvector modal form).
pub fn modal_from_zoh(zpk: &Zpk, t: f64) -> Result<(Vec<Mode>, StateSpace), String> {
    let (d, terms) = crate::math::sections::partial_fractions(zpk);
    if terms.iter().any(|x| x.multiplicity > 1) {
        return Err("modal: repeated continuous poles (no per-mode ZOH closed form)".into());
    }
    let terms = terms
        .into_iter()
        .map(|x| {
            let (pole, _, gain) = crate::math::c2d::zoh_mode(x.pole, x.coefs[0], t);
            // A real continuous pole stays real after e^(p T).
            let pole = if x.pole.im == 0.0 {
                Complex::new(pole.re, 0.0)
            } else {
                pole
            };
            let gain = if x.pole.im == 0.0 {
                Complex::new(gain.re, 0.0)
            } else {
                gain
            };
            crate::math::sections::PoleTerm {
                pole,
                multiplicity: 1,
                coefs: vec![gain],
            }
        })
        .collect();
    modal_from_terms(d, terms)
}

/// The real modal realization of `D + Σ terms` (discrete partial fractions), as
/// [`modal_from_zpk`] describes.
fn modal_from_terms(
    d: f64,
    mut terms: Vec<crate::math::sections::PoleTerm>,
) -> Result<(Vec<Mode>, StateSpace), String> {
    terms.sort_by(|x, y| {
        (x.pole.im != 0.0)
            .cmp(&(y.pole.im != 0.0))
            .then(y.pole.norm().total_cmp(&x.pole.norm()))
    });
    let n: usize = terms
        .iter()
        .map(|t| t.multiplicity * if t.pole.im != 0.0 { 2 } else { 1 })
        .sum();
    let mut a = DMatrix::<f64>::zeros(n, n);
    let mut b = DMatrix::<f64>::zeros(n, 1);
    let mut c = DMatrix::<f64>::zeros(1, n);
    let mut modes = Vec::with_capacity(n);
    let mut blocks = Vec::new();
    let mut k = 0;
    for t in &terms {
        let m = t.multiplicity;
        if t.pole.im == 0.0 {
            let p = t.pole.re;
            for i in 0..m {
                a[(k + i, k + i)] = p;
                if i + 1 < m {
                    a[(k + i, k + i + 1)] = 1.0;
                }
                // state i carries 1/(z - p)^(m - i): coefficient r_(m - i)
                c[(0, k + i)] = t.coefs[m - i - 1].re;
                modes.push(Mode::Real(p));
                blocks.push((k + i, 1));
            }
            b[(k + m - 1, 0)] = 1.0;
            k += m;
        } else {
            let (sg, om) = (t.pole.re, t.pole.im);
            for i in 0..m {
                let j = k + 2 * i;
                a[(j, j)] = sg;
                a[(j + 1, j + 1)] = sg;
                a[(j, j + 1)] = om;
                a[(j + 1, j)] = -om;
                if i + 1 < m {
                    a[(j, j + 2)] = 1.0;
                    a[(j + 1, j + 3)] = 1.0;
                }
                let r = t.coefs[m - i - 1];
                c[(0, j)] = 2.0 * r.re;
                c[(0, j + 1)] = 2.0 * r.im;
                modes.push(Mode::Pair {
                    sigma: sg,
                    omega: om,
                });
                blocks.push((j, 2));
            }
            b[(k + 2 * m - 2, 0)] = 1.0;
            k += 2 * m;
        }
    }
    let s = StateSpace {
        a,
        b,
        c,
        d: DMatrix::from_element(1, 1, d),
    };
    let s = scale_blocks(&s, &blocks)?;
    Ok((modes, s))
}

/// Rotates and scales each diagonal block (1x1, or a 2x2 normal-form block) to unit
/// controllability-Gramian diagonal, by a block-diagonal similarity applied densely (so the
/// couplings of Jordan chains transform too); diagonal blocks are kept exact.
fn scale_blocks(s: &StateSpace, blocks: &[(usize, usize)]) -> Result<StateSpace, String> {
    let n = s.n_states();
    let (wc, _) = gramians(s).map_err(|e| format!("modal: {e}"))?;
    let mut t = DMatrix::<f64>::zeros(n, n);
    let mut ti = DMatrix::<f64>::zeros(n, n);
    for &(k, size) in blocks {
        if size == 1 {
            let g = wc[(k, k)];
            if g.is_nan() || g <= 0.0 {
                return Err(format!("modal: mode {k} is not controllable"));
            }
            t[(k, k)] = g.sqrt();
            ti[(k, k)] = 1.0 / g.sqrt();
        } else {
            let (p, q, r) = (wc[(k, k)], wc[(k, k + 1)], wc[(k + 1, k + 1)]);
            let th = 0.5 * (-(p - r)).atan2(2.0 * q);
            let (sn, cs) = th.sin_cos();
            let g = p * cs * cs + 2.0 * q * cs * sn + r * sn * sn;
            if g.is_nan() || g <= 0.0 {
                return Err(format!(
                    "modal: mode at states {k}, {} is not controllable",
                    k + 1
                ));
            }
            let sc = g.sqrt();
            // x = (sc R) x', R = [[c, -s], [s, c]].
            t[(k, k)] = sc * cs;
            t[(k, k + 1)] = -sc * sn;
            t[(k + 1, k)] = sc * sn;
            t[(k + 1, k + 1)] = sc * cs;
            ti[(k, k)] = cs / sc;
            ti[(k, k + 1)] = sn / sc;
            ti[(k + 1, k)] = -sn / sc;
            ti[(k + 1, k + 1)] = cs / sc;
        }
    }
    let mut a = &ti * &s.a * &t;
    for &(k, size) in blocks {
        for i in k..k + size {
            for j in k..k + size {
                a[(i, j)] = s.a[(i, j)];
            }
        }
    }
    // Exact zeros outside the blocks and their couplings stay zero.
    for i in 0..n {
        for j in 0..n {
            if a[(i, j)].abs() <= 1e-15 * s.a.amax() && s.a[(i, j)] == 0.0 {
                a[(i, j)] = 0.0;
            }
        }
    }
    let mut out = StateSpace {
        a,
        b: &ti * &s.b,
        c: &s.c * &t,
        d: s.d.clone(),
    };
    for &(k, size) in blocks {
        let coupled = (0..n).any(|j| j != k && (out.a[(k, j)] != 0.0 || out.a[(j, k)] != 0.0));
        if size == 1 && !coupled && out.c.nrows() > 0 && out.c[(0, k)] < 0.0 {
            flip_state(&mut out, k);
        }
    }
    Ok(out)
}

// ---------------------------------------------------------------------------------------
// Second-order sections.

/// One section `g (b0 + b1 z^-1 [+ b2 z^-2]) / (1 + a1 z^-1 [+ a2 z^-2])`, gain in `b`.
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    /// Numerator, `order + 1` coefficients of `z^-k`.
    pub b: Vec<f64>,
    /// Denominator, `order + 1` coefficients, `a[0] = 1`.
    pub a: Vec<f64>,
}

/// The poles and the zeros of one section.
pub use crate::math::sections::SectionRoots;

/// Zeros and gain of a SISO system: `H(z) = k Π(z - z_i) / Π(z - p_i)`.
///
/// With relative degree `r` (the first non-zero Markov parameter `h_r`, `h_0 = D`,
/// `h_k = C A^(k-1) B`), `z^r H(z)` is the system `(A, B, C A^r, h_r)` with a non-zero
/// feed-through, whose zeros are `eig(A - B C A^r / h_r)`: the zeros of `H` plus `r` zeros
/// at the origin, which are dropped (the `r` of smallest modulus). `k = h_r`. A Markov
/// parameter counts as zero below 1e-13 of the largest of the first `2n + 1`.
pub fn siso_zeros(ss: &StateSpace) -> Result<(Vec<Complex<f64>>, f64), String> {
    if !is_siso(ss) {
        return Err("zeros: the system is not SISO".into());
    }
    let n = ss.n_states();
    let h = ss.impulse_response(2 * n + 1);
    let hmax = h.iter().map(|m| m[(0, 0)].abs()).fold(0.0, f64::max);
    if hmax == 0.0 {
        return Err("zeros: the transfer function is zero".into());
    }
    let r = (0..=n)
        .find(|&k| h[k][(0, 0)].abs() > 1e-13 * hmax)
        .ok_or("zeros: the first n + 1 Markov parameters vanish (not minimal)")?;
    let k = h[r][(0, 0)];
    if n == 0 {
        return Ok((vec![], k));
    }
    let mut car = ss.c.clone();
    for _ in 0..r {
        car = &car * &ss.a;
    }
    let az = &ss.a - &ss.b * &car / k;
    let mut z = linalg::eigenvalues(&az).map_err(|e| format!("zeros: {e}"))?;
    // A multiple zero at the origin (the r added ones, maybe genuine ones) splits into a
    // cluster of radius ~eps^(1/multiplicity): snap it to exactly zero.
    for v in &mut z {
        if v.norm() <= ORIGIN_ZERO_TOL {
            *v = Complex::new(0.0, 0.0);
        }
    }
    z.sort_by(|x, y| x.norm().total_cmp(&y.norm()));
    let mut z: Vec<Complex<f64>> = z.split_off(r);
    // Clean conjugate pairs: exact conjugates, reals exactly real.
    for v in &mut z {
        if v.im.abs() <= 1e-12 * v.norm().max(1e-300) {
            v.im = 0.0;
        }
    }
    Ok((z, k))
}

/// Groups poles and zeros into sections like scipy `zpk2sos` (`pairing='nearest'`), see
/// [`crate::math::sections::pair_sections`] (roots must be exact conjugates, reals exactly real).
pub fn pair_sections(
    poles: &[Complex<f64>],
    zeros: &[Complex<f64>],
) -> Result<Vec<SectionRoots>, String> {
    crate::math::sections::pair_sections(poles, zeros)
}

/// Real coefficients of `Π (1 - r_i z^-1)` (conjugate pairs complete).
fn poly_z1(roots: &[Complex<f64>]) -> Vec<f64> {
    let mut p = vec![Complex::new(1.0, 0.0)];
    for &r in roots {
        let mut q = vec![Complex::new(0.0, 0.0); p.len() + 1];
        for (i, &c) in p.iter().enumerate() {
            q[i] += c;
            q[i + 1] -= c * r;
        }
        p = q;
    }
    p.into_iter().map(|c| c.re).collect()
}

/// The unscaled sections of a SISO system (each with a unit gain) and the total gain,
/// from the balanced realization's poles and zeros.
pub fn sos_sections(ss: &StateSpace) -> Result<(Vec<Section>, f64), String> {
    let (base, _) = balanced_realization(ss).map_err(|e| format!("sos: {e}"))?;
    let poles = base.poles().map_err(|e| format!("sos: poles: {e}"))?;
    let (zeros, k) = siso_zeros(&base)?;
    sections_from_roots(&poles, &zeros, k)
}

/// The unscaled sections of roots and a gain (roots cleaned to exact conjugates first).
pub fn sections_from_roots(
    poles: &[Complex<f64>],
    zeros: &[Complex<f64>],
    k: f64,
) -> Result<(Vec<Section>, f64), String> {
    let poles = crate::math::sections::exact_conjugates(poles, 1e-12)
        .map_err(|e| format!("sos: poles: {e}"))?;
    let zeros = crate::math::sections::exact_conjugates(zeros, 1e-12)
        .map_err(|e| format!("sos: zeros: {e}"))?;
    let groups = pair_sections(&poles, &zeros)?;
    let sections = groups
        .into_iter()
        .map(|(p, z)| {
            let m = p.len();
            let mut b = vec![0.0; m - z.len()];
            b.extend(poly_z1(&z));
            Section { b, a: poly_z1(&p) }
        })
        .collect();
    Ok((sections, k))
}

/// The sections of a context: from the reference's zpk when it knows one; from its known
/// poles and zeros of the (well-conditioned) reference state space when only the poles are
/// known (ZOH); else from the balanced realization.
fn context_sections(c: &Context) -> Result<(Vec<Section>, f64), String> {
    let (poles, zeros, k) = context_roots(c)?;
    sections_from_roots(&poles, &zeros, k)
}

/// The poles, zeros and gain of a SISO context, as [`context_sections`] takes them.
type Roots = (Vec<Complex<f64>>, Vec<Complex<f64>>, f64);

fn context_roots(c: &Context) -> Result<Roots, String> {
    if let Some(z) = c.zpk() {
        return Ok((z.poles.clone(), z.zeros.clone(), z.gain));
    }
    if let Some(poles) = c.structure.and_then(|s| s.poles.as_ref()) {
        let (zeros, k) = siso_zeros(&c.ss.diagonally_balanced())?;
        return Ok((poles.clone(), zeros, k));
    }
    let (base, _) = balanced_realization(c.ss).map_err(|e| format!("sos: {e}"))?;
    let poles = base.poles().map_err(|e| format!("sos: poles: {e}"))?;
    let (zeros, k) = siso_zeros(&base)?;
    Ok((poles, zeros, k))
}

/// The DF2T cascade: section `i` writes signal `w_i` (`w_i = b0 in + s1`,
/// `s1 <- b1 in - a1 w_i + s2`, `s2 <- b2 in - a2 w_i`), the output copies the last signal.
pub fn cascade_datapath(sections: &[Section], realization: &str) -> FloatDatapath {
    let mut sums = Vec::new();
    let mut state_names = Vec::new();
    let mut signal_names = Vec::new();
    let term = |coef: f64, operand: Operand| FTerm { coef, operand };
    for (i, s) in sections.iter().enumerate() {
        let input = if i == 0 {
            Operand::Input(0)
        } else {
            Operand::Signal(i - 1)
        };
        let w = Operand::Signal(i);
        let m = s.a.len() - 1;
        let s0 = state_names.len();
        for j in 0..m {
            state_names.push(format!("s{i}_{}", j + 1));
        }
        signal_names.push(format!("w{i}"));
        let mut t = Vec::new();
        if s.b[0] != 0.0 {
            t.push(term(s.b[0], input));
        }
        if m > 0 {
            t.push(term(1.0, Operand::State(s0)));
        }
        sums.push(FSum {
            target: Target::Signal(i),
            terms: t,
        });
        for j in 0..m {
            let mut t = Vec::new();
            if s.b[j + 1] != 0.0 {
                t.push(term(s.b[j + 1], input));
            }
            if s.a[j + 1] != 0.0 {
                t.push(term(-s.a[j + 1], w));
            }
            if j + 1 < m {
                t.push(term(1.0, Operand::State(s0 + j + 1)));
            }
            sums.push(FSum {
                target: Target::State(s0 + j),
                terms: t,
            });
        }
    }
    sums.push(FSum {
        target: Target::Output(0),
        terms: vec![FTerm {
            coef: 1.0,
            operand: Operand::Signal(sections.len() - 1),
        }],
    });
    FloatDatapath {
        realization: realization.into(),
        n_inputs: 1,
        n_outputs: 1,
        state_names,
        signal_names,
        sums,
    }
}

/// Scales the sections' numerators so that the L1 norm from the input to every section
/// output but the last is 1 (no intermediate signal exceeds the input peak); the last
/// section takes the rest of the gain `k`.
pub fn scale_sections(sections: &mut [Section], k: f64) -> Result<(), String> {
    let mut acc = 1.0;
    let last = sections.len() - 1;
    for i in 0..last {
        let l1 = cascade_datapath(&sections[..=i], "partial")
            .node_system()?
            .io_system()
            .l1_norm();
        if !l1.converged || l1.norm[(0, 0)].is_nan() || l1.norm[(0, 0)] <= 0.0 {
            return Err(format!(
                "sos: L1 norm of the first {} sections did not converge",
                i + 1
            ));
        }
        let g = 1.0 / l1.norm[(0, 0)];
        sections[i].b.iter_mut().for_each(|b| *b *= g);
        acc *= g;
    }
    let g = k / acc;
    sections[last].b.iter_mut().for_each(|b| *b *= g);
    Ok(())
}

fn sos_cascade(c: &Context) -> Result<FloatDatapath, String> {
    let (mut s, k) = context_sections(c)?;
    scale_sections(&mut s, k)?;
    Ok(cascade_datapath(&s, "sos_cascade"))
}

// ---------------------------------------------------------------------------------------
// Delta-operator second-order sections.

/// One delta-operator section `g Π(δ + 1 - z_j) / Π(δ + 1 - p_i)` with `δ = z - 1`:
/// `H = (β_0 δ^m + ... + β_m) / (δ^m + α_1 δ^(m-1) + ... + α_m)`, the gain in `beta`.
#[derive(Debug, Clone, PartialEq)]
pub struct DeltaSection {
    /// Numerator, `order + 1` coefficients of `δ^(m-k)` (leading zeros for fewer zeros).
    pub beta: Vec<f64>,
    /// Denominator, `order + 1` coefficients, `alpha[0] = 1`: `α_1 = Σ (1 - p_i)`,
    /// `α_2 = Π (1 - p_i)` for a second-order section.
    pub alpha: Vec<f64>,
}

/// Real coefficients of `Π (δ - (r_i - 1))`, descending powers of `δ`, from the roots'
/// distances to z = 1 (`r - 1` is exact in floating point for `r` near 1), so that a pole
/// 1e-6 from z = 1 gives `α_2 ~ 1e-12` to full relative precision, never `1 + a_1 + a_2`
/// (a difference of numbers near 1 and 2 that leaves a handful of correct digits).
fn poly_delta(roots: &[Complex<f64>]) -> Vec<f64> {
    let shifted: Vec<Complex<f64>> = roots.iter().map(|r| r - 1.0).collect();
    poly_z1(&shifted)
}

/// A conjugate zero pair on the unit circle (`||z|^2 - 1| <= 1e-9`, the tolerance at which
/// the optimizer ties DF2T's `b0 = b2`), `e^(±iw)`, in delta form: `δ^2 + v δ + v` with
/// `v = |1 - z|^2 = 4 sin^2(w / 2)` from the angle (full relative precision for a zero
/// 1e-9 from z = 1), both coefficients exactly equal, so that the optimizer ties them
/// ([`crate::optimize::ties`]) and the quantized zeros stay on the circle, as DF2T's do.
fn unit_circle_pair(z: &[Complex<f64>]) -> Option<Vec<f64>> {
    match z {
        [a, b] if a.im != 0.0 && *b == a.conj() && (a.norm_sqr() - 1.0).abs() <= 1e-9 => {
            let h = (2.0 * (0.5 * a.im.atan2(a.re)).sin()).powi(2);
            Some(vec![1.0, h, h])
        }
        _ => None,
    }
}

/// The unscaled delta sections of roots and a gain: the pairing and order of
/// [`sections_from_roots`] (the sections of `sos_cascade`), each section's polynomials in
/// `δ = z - 1` taken from its roots ([`poly_delta`]).
pub fn delta_sections_from_roots(
    poles: &[Complex<f64>],
    zeros: &[Complex<f64>],
    k: f64,
) -> Result<(Vec<DeltaSection>, f64), String> {
    let poles = crate::math::sections::exact_conjugates(poles, 1e-12)
        .map_err(|e| format!("delta_sos: poles: {e}"))?;
    let zeros = crate::math::sections::exact_conjugates(zeros, 1e-12)
        .map_err(|e| format!("delta_sos: zeros: {e}"))?;
    let groups = pair_sections(&poles, &zeros)?;
    let sections = groups
        .into_iter()
        .map(|(p, z)| {
            let mut beta = vec![0.0; p.len() - z.len()];
            beta.extend(unit_circle_pair(&z).unwrap_or_else(|| poly_delta(&z)));
            DeltaSection {
                beta,
                alpha: poly_delta(&p),
            }
        })
        .collect();
    Ok((sections, k))
}

/// The delta-operator DF2T cascade (the δDFIIt of Kauraniemi, Laakso, Hartimo and Ovaska,
/// IEEE TCAS-II 45(1), 1998; the delta operator of Middleton and Goodwin): section `i`
/// writes `w_i = β_0 in + s_1`, and each state is an accumulator (`δ^-1`),
/// `s_j <- s_j + β_j in - α_j w_i + s_(j+1)`, the last `s_m <- s_m + β_m in - α_m w_i`;
/// the self term and the chained state are exact weights of one (adders). The output
/// copies the last signal.
///
/// Why this form, not a delta state space per section (`x + (A_s - I) x + B_s u`): both
/// keep the dynamics as the roots' small distances from z = 1, but here the multipliers
/// read only the section's input and output (5 per biquad, as DF2T), never the states,
/// so the extra integer and fraction bits an accumulator near z = 1 needs cost adder
/// bits, not DSP blocks; a delta state space per section reads each state in 4 products
/// (9 per biquad) and its multiplier operand is the whole state. Against the shift DF2T
/// the states gain a factor of `1 - p` in roundoff: a rounding error of the last state
/// reaches the output through `1 / D(δ)` with its dynamics unchanged, but that state now
/// carries only `α_1 w - β_1 in` (of the size of `1 - p`) where the shift form's carries
/// the whole signal, so the same noise costs `log2(1 / (1 - p))` bits fewer; and the
/// coefficients `α_1 ~ 2 (1 - p)`, `α_2 ~ (1 - p)^2` need their relative precision only,
/// where `a_1 ~ -2`, `a_2 ~ 1` need an absolute precision of `(1 - p)^2`. The delta state
/// space of the whole filter is the registry's `delta_modal` / `delta_balanced`.
pub fn delta_cascade_datapath(sections: &[DeltaSection], realization: &str) -> FloatDatapath {
    let mut sums = Vec::new();
    let mut state_names = Vec::new();
    let mut signal_names = Vec::new();
    let term = |coef: f64, operand: Operand| FTerm { coef, operand };
    for (i, s) in sections.iter().enumerate() {
        let input = if i == 0 {
            Operand::Input(0)
        } else {
            Operand::Signal(i - 1)
        };
        let w = Operand::Signal(i);
        let m = s.alpha.len() - 1;
        let s0 = state_names.len();
        for j in 0..m {
            state_names.push(format!("d{i}_{}", j + 1));
        }
        signal_names.push(format!("w{i}"));
        let mut t = Vec::new();
        if s.beta[0] != 0.0 {
            t.push(term(s.beta[0], input));
        }
        if m > 0 {
            t.push(term(1.0, Operand::State(s0)));
        }
        sums.push(FSum {
            target: Target::Signal(i),
            terms: t,
        });
        for j in 0..m {
            let mut t = vec![term(1.0, Operand::State(s0 + j))];
            if s.beta[j + 1] != 0.0 {
                t.push(term(s.beta[j + 1], input));
            }
            if s.alpha[j + 1] != 0.0 {
                t.push(term(-s.alpha[j + 1], w));
            }
            if j + 1 < m {
                t.push(term(1.0, Operand::State(s0 + j + 1)));
            }
            sums.push(FSum {
                target: Target::State(s0 + j),
                terms: t,
            });
        }
    }
    sums.push(FSum {
        target: Target::Output(0),
        terms: vec![FTerm {
            coef: 1.0,
            operand: Operand::Signal(sections.len() - 1),
        }],
    });
    FloatDatapath {
        realization: realization.into(),
        n_inputs: 1,
        n_outputs: 1,
        state_names,
        signal_names,
        sums,
    }
}

/// [`scale_sections`] for delta sections: the numerators scaled so that the L1 norm from
/// the input to every section output but the last is 1 (measured on the delta cascade
/// itself), the last section taking the rest of the gain `k`.
pub fn scale_delta_sections(sections: &mut [DeltaSection], k: f64) -> Result<(), String> {
    let mut acc = 1.0;
    let last = sections.len() - 1;
    for i in 0..last {
        let l1 = delta_cascade_datapath(&sections[..=i], "partial")
            .node_system()?
            .io_system()
            .l1_norm();
        if !l1.converged || l1.norm[(0, 0)].is_nan() || l1.norm[(0, 0)] <= 0.0 {
            return Err(format!(
                "delta_sos: L1 norm of the first {} sections did not converge",
                i + 1
            ));
        }
        let g = 1.0 / l1.norm[(0, 0)];
        sections[i].beta.iter_mut().for_each(|b| *b *= g);
        acc *= g;
    }
    let g = k / acc;
    sections[last].beta.iter_mut().for_each(|b| *b *= g);
    Ok(())
}

/// The `delta_sos` datapath of a SISO IIR context (the registry's builder), also where the
/// registry would not offer it (no pole near z = 1): the random co-simulation builds it
/// on its filters so that every backend runs this structure.
pub fn delta_sos(c: &Context) -> Result<FloatDatapath, String> {
    let (poles, zeros, k) = context_roots(c)?;
    let (mut s, k) = delta_sections_from_roots(&poles, &zeros, k)?;
    if s.is_empty() {
        return Err("delta_sos: no sections".into());
    }
    scale_delta_sections(&mut s, k)?;
    Ok(delta_cascade_datapath(&s, "delta_sos"))
}

/// An `sos` spec's sections as given (normalized to `a0 = 1`; a section with `a2 = b2 = 0`
/// is first order), each section's own gain kept, L1-scaled between sections.
fn sos_given(c: &Context) -> Result<FloatDatapath, String> {
    let given = c
        .structure
        .and_then(|s| s.sos.as_ref())
        .ok_or("sos_given: the reference has no sections")?;
    let mut secs: Vec<Section> = given
        .iter()
        .map(|n| {
            if n[2] == 0.0 && n[5] == 0.0 {
                Section {
                    b: vec![n[0], n[1]],
                    a: vec![1.0, n[4]],
                }
            } else {
                Section {
                    b: vec![n[0], n[1], n[2]],
                    a: vec![1.0, n[4], n[5]],
                }
            }
        })
        .collect();
    if secs.is_empty() {
        return Err("sos_given: no sections".into());
    }
    scale_sections(&mut secs, 1.0)?;
    Ok(cascade_datapath(&secs, "sos_given"))
}

// ---------------------------------------------------------------------------------------
// FIR.

/// The FIR taps: the spec's, else the first `n + 1` impulse-response samples; trailing
/// zeros dropped (one tap kept).
fn fir_taps(c: &Context) -> Result<Vec<f64>, String> {
    let mut h: Vec<f64> = match (c.kind, c.structure.and_then(|s| s.fir_taps.as_ref())) {
        (Some(FilterKind::Fir { taps }), _) => taps.clone(),
        (_, Some(taps)) => taps.clone(),
        _ => {
            c.ss.impulse_response(c.ss.n_states() + 1)
                .iter()
                .map(|m| m[(0, 0)])
                .collect()
        }
    };
    while h.len() > 1 && h[h.len() - 1] == 0.0 {
        h.pop();
    }
    if h.is_empty() {
        return Err("fir: no taps".into());
    }
    Ok(h)
}

fn fir_frame(h: &[f64], realization: &str, sums: Vec<FSum>) -> FloatDatapath {
    FloatDatapath {
        realization: realization.into(),
        n_inputs: 1,
        n_outputs: 1,
        state_names: (1..h.len()).map(|i| format!("z{i}")).collect(),
        signal_names: vec![],
        sums,
    }
}

/// Direct form: states `x_i = u[k-1-i]` (`x_0 <- u`, `x_i <- x_{i-1}`),
/// `y = h_0 u + Σ h_{i+1} x_i`.
pub fn fir_direct(h: &[f64]) -> FloatDatapath {
    let mut y = Vec::new();
    for (i, &c) in h.iter().enumerate() {
        if c != 0.0 {
            y.push(FTerm {
                coef: c,
                operand: if i == 0 {
                    Operand::Input(0)
                } else {
                    Operand::State(i - 1)
                },
            });
        }
    }
    let mut sums = vec![FSum {
        target: Target::Output(0),
        terms: y,
    }];
    for i in 0..h.len() - 1 {
        sums.push(FSum {
            target: Target::State(i),
            terms: vec![FTerm {
                coef: 1.0,
                operand: if i == 0 {
                    Operand::Input(0)
                } else {
                    Operand::State(i - 1)
                },
            }],
        });
    }
    fir_frame(h, "fir_direct", sums)
}

/// Transposed form: `y = h_0 u + x_0`, `x_i <- h_{i+1} u + x_{i+1}`, the last
/// `x <- h_{N-1} u`.
pub fn fir_transposed(h: &[f64]) -> FloatDatapath {
    let n = h.len() - 1;
    let mut y = Vec::new();
    if h[0] != 0.0 {
        y.push(FTerm {
            coef: h[0],
            operand: Operand::Input(0),
        });
    }
    if n > 0 {
        y.push(FTerm {
            coef: 1.0,
            operand: Operand::State(0),
        });
    }
    let mut sums = vec![FSum {
        target: Target::Output(0),
        terms: y,
    }];
    for i in 0..n {
        let mut t = Vec::new();
        if h[i + 1] != 0.0 {
            t.push(FTerm {
                coef: h[i + 1],
                operand: Operand::Input(0),
            });
        }
        if i + 1 < n {
            t.push(FTerm {
                coef: 1.0,
                operand: Operand::State(i + 1),
            });
        }
        sums.push(FSum {
            target: Target::State(i),
            terms: t,
        });
    }
    fir_frame(h, "fir_transposed", sums)
}

/// Largest `|h_i ∓ h_(N-1-i)|`, relative to the largest `|h|`, that [`fir_symmetry`] accepts
/// as (anti)symmetric: the float noise of a design tool's linear-phase taps (scipy's `firwin`
/// and `remez` are symmetric to 1e-16), far below any coefficient LSB qforge builds (a 30-bit
/// coefficient's LSB is 1e-9 of its range). The realization uses one coefficient per pair,
/// their mean, so the quantized taps are exactly symmetric by construction; the candidate
/// check ([`equivalence_error`], [`VERIFY_TOL`]) then confirms the mean is the filter.
pub const SYMMETRY_REL_TOL: f64 = 1e-9;

/// The symmetry of a linear-phase FIR.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FirSymmetry {
    /// `h_i = h_(N-1-i)` (types I and II).
    Symmetric,
    /// `h_i = -h_(N-1-i)`, a zero centre tap when `N` is odd (types III and IV).
    Antisymmetric,
}

/// Whether taps are symmetric or antisymmetric within [`SYMMETRY_REL_TOL`] of the largest
/// tap (at least two taps, not all zero). Symmetric wins when both hold (only the zero
/// filter's taps are both).
pub fn fir_symmetry(h: &[f64]) -> Option<FirSymmetry> {
    let n = h.len();
    let peak = h.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if n < 2 || peak == 0.0 || !peak.is_finite() {
        return None;
    }
    let tol = SYMMETRY_REL_TOL * peak;
    let holds = |sign: f64| (0..n.div_ceil(2)).all(|i| (h[i] - sign * h[n - 1 - i]).abs() <= tol);
    if holds(1.0) {
        Some(FirSymmetry::Symmetric)
    } else if holds(-1.0) {
        Some(FirSymmetry::Antisymmetric)
    } else {
        None
    }
}

/// Linear-phase FIR with pre-adders: the delay line of [`fir_direct`] (`x_0 <- u`,
/// `x_i <- x_(i-1)`, tap `i` reads `u` for `i = 0`, else `x_(i-1)`), one signal per tap pair
/// `p_i = tap_i ± tap_(N-1-i)` (weight-one terms: an exact pre-adder, the second negated for
/// an antisymmetric filter), and `y = Σ c_i p_i + h_c tap_c`, `c_i` the mean of the pair
/// (`(h_i ± h_(N-1-i)) / 2`) and `h_c` the centre tap of a symmetric filter of odd length.
/// Pairs whose coefficient is zero get no pre-adder.
pub fn fir_symmetric(h: &[f64], sym: FirSymmetry) -> FloatDatapath {
    let n = h.len();
    let sign = match sym {
        FirSymmetry::Symmetric => 1.0,
        FirSymmetry::Antisymmetric => -1.0,
    };
    let tap = |i: usize| {
        if i == 0 {
            Operand::Input(0)
        } else {
            Operand::State(i - 1)
        }
    };
    let mut sums = Vec::new();
    let mut signal_names = Vec::new();
    let mut y = Vec::new();
    for i in 0..n / 2 {
        let c = 0.5 * (h[i] + sign * h[n - 1 - i]);
        if c == 0.0 {
            continue;
        }
        let k = signal_names.len();
        signal_names.push(format!("pre{i}"));
        sums.push(FSum {
            target: Target::Signal(k),
            terms: vec![
                FTerm {
                    coef: 1.0,
                    operand: tap(i),
                },
                FTerm {
                    coef: sign,
                    operand: tap(n - 1 - i),
                },
            ],
        });
        y.push(FTerm {
            coef: c,
            operand: Operand::Signal(k),
        });
    }
    if n % 2 == 1 && sym == FirSymmetry::Symmetric && h[n / 2] != 0.0 {
        y.push(FTerm {
            coef: h[n / 2],
            operand: tap(n / 2),
        });
    }
    sums.push(FSum {
        target: Target::Output(0),
        terms: y,
    });
    for i in 0..n - 1 {
        sums.push(FSum {
            target: Target::State(i),
            terms: vec![FTerm {
                coef: 1.0,
                operand: tap(i),
            }],
        });
    }
    FloatDatapath {
        signal_names,
        ..fir_frame(h, "fir_symmetric", sums)
    }
}
