//! Roots of real polynomials in extended precision.
//!
//! A transfer function given as polynomial coefficients is an input format: its poles and
//! zeros are what qforge computes with (DESIGN.md, "Numerics"). Companion-matrix eigenvalues
//! lose most digits on clustered roots (an 8th-order elliptic low-pass at 0.01 fs), so
//! [`poly_roots`] runs the Aberth-Ehrlich iteration in double-double arithmetic (`twofloat`,
//! about 32 significant digits) on the exactly power-of-two-scaled polynomial, stops each root
//! when its correction is below double-double precision or its value below the running error
//! bound of the evaluation, and then:
//!
//! - roots exactly at zero (trailing zero coefficients) are exact, never iterated;
//! - clusters whose members are closer than the rounding of the given coefficients can
//!   separate (a multiple root written as rounded coefficients: `(z - 0.8)^3` in doubles has
//!   three roots ~1e-5 apart) become one multiple root at the cluster's centroid, but only
//!   when the polynomial rebuilt from the merged roots reproduces the given coefficients to
//!   within their own rounding (a component-wise backward error of a few ulps);
//! - conjugate pairs are made exact and real roots exactly real;
//! - the result is accepted only when the polynomial rebuilt from the roots (in
//!   double-double) matches the given coefficients to a component-wise backward error of
//!   [`BACKWARD_TOL`] units of the coefficients' rounding; otherwise an error says so.
//!
//! Written here because no maintained Rust crate finds polynomial roots in extended
//! precision (the `roots` crate stops at quartics, `nalgebra` offers companion eigenvalues
//! only); the double-double arithmetic itself is the `twofloat` crate's.

use nalgebra::Complex;
use twofloat::TwoFloat;

/// Largest component-wise backward error accepted, in units of `f64::EPSILON` times the
/// coefficient scale `P_j` (the coefficients of `prod (z + |r_i|)`, the natural size of the
/// rounding of coefficient j): the roots reproduce the given coefficients to this.
pub const BACKWARD_TOL: f64 = 16.0;

/// Most Aberth-Ehrlich sweeps before giving up.
pub const MAX_SWEEPS: usize = 400;

/// A root and how often it occurs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Root {
    /// The root (exact conjugate pairs: each complex root of a real polynomial has its
    /// conjugate in the same list, with the same multiplicity).
    pub value: Complex<f64>,
    /// Multiplicity, at least 1.
    pub multiplicity: usize,
}

/// The roots of a real polynomial.
#[derive(Debug, Clone, PartialEq)]
pub struct Roots {
    /// Distinct roots with their multiplicities (conjugate pairs both listed).
    pub roots: Vec<Root>,
    /// Component-wise backward error of the result, in units of `f64::EPSILON` (see
    /// [`BACKWARD_TOL`]).
    pub backward_error: f64,
}

impl Roots {
    /// Every root, each repeated by its multiplicity.
    pub fn flat(&self) -> Vec<Complex<f64>> {
        self.roots
            .iter()
            .flat_map(|r| std::iter::repeat_n(r.value, r.multiplicity))
            .collect()
    }

    /// Number of roots counted with multiplicity (the degree).
    pub fn degree(&self) -> usize {
        self.roots.iter().map(|r| r.multiplicity).sum()
    }
}

/// `a / b` in double-double. Written here because `twofloat` 0.8's `TwoFloat / TwoFloat`
/// computes the residual `1 - b_hi / b_hi` without a fused multiply-add and so returns only
/// double precision (1/3 comes back with a zero low word): two correction steps with the
/// exact `TwoFloat * f64` and `TwoFloat - TwoFloat`.
fn dd_div(a: TwoFloat, b: TwoFloat) -> TwoFloat {
    let q1 = a.hi() / b.hi();
    let r = a - b * q1;
    let q2 = r.hi() / b.hi();
    let r = r - b * q2;
    let q3 = r.hi() / b.hi();
    TwoFloat::new_add(q1, q2) + q3
}

/// Double-double complex number (only what the iteration needs).
#[derive(Debug, Clone, Copy)]
struct Cdd {
    re: TwoFloat,
    im: TwoFloat,
}

impl Cdd {
    fn new(re: TwoFloat, im: TwoFloat) -> Cdd {
        Cdd { re, im }
    }
    fn from_c(z: Complex<f64>) -> Cdd {
        Cdd::new(TwoFloat::from(z.re), TwoFloat::from(z.im))
    }
    fn zero() -> Cdd {
        Cdd::new(TwoFloat::from(0.0), TwoFloat::from(0.0))
    }
    fn to_c(self) -> Complex<f64> {
        Complex::new(self.re.hi() + self.re.lo(), self.im.hi() + self.im.lo())
    }
    fn add(self, o: Cdd) -> Cdd {
        Cdd::new(self.re + o.re, self.im + o.im)
    }
    fn sub(self, o: Cdd) -> Cdd {
        Cdd::new(self.re - o.re, self.im - o.im)
    }
    fn mul(self, o: Cdd) -> Cdd {
        Cdd::new(
            self.re * o.re - self.im * o.im,
            self.re * o.im + self.im * o.re,
        )
    }
    fn scale(self, s: TwoFloat) -> Cdd {
        Cdd::new(self.re * s, self.im * s)
    }
    fn norm_f64(self) -> f64 {
        self.to_c().norm()
    }
    /// `self / o` with Smith's scaling against overflow.
    fn div(self, o: Cdd) -> Cdd {
        let (c, d) = (o.re, o.im);
        if c.abs() >= d.abs() {
            let r = dd_div(d, c);
            let den = c + d * r;
            Cdd::new(
                dd_div(self.re + self.im * r, den),
                dd_div(self.im - self.re * r, den),
            )
        } else {
            let r = dd_div(c, d);
            let den = c * r + d;
            Cdd::new(
                dd_div(self.re * r + self.im, den),
                dd_div(self.im * r - self.re, den),
            )
        }
    }
}

/// `p(z)`, `p'(z)` and a running bound on the rounding error of `p(z)` (Horner in
/// double-double; coefficients descending, `c[0]` the leading one).
fn horner(c: &[TwoFloat], z: Cdd) -> (Cdd, Cdd, f64) {
    let mut p = Cdd::new(c[0], TwoFloat::from(0.0));
    let mut dp = Cdd::zero();
    let az = z.norm_f64();
    let mut bound = f64::from(c[0]).abs();
    for &ck in &c[1..] {
        dp = dp.mul(z).add(p);
        p = p.mul(z).add(Cdd::new(ck, TwoFloat::from(0.0)));
        bound = bound * az + f64::from(ck).abs();
    }
    (p, dp, bound)
}

/// Newton correction `p/p'` at `z`, evaluated on the reversed polynomial when `|z| > 1`
/// (so that the powers of z never grow): with `q(w) = w^n p(1/w)`, `p/p' = z / (n - w q'/q)`
/// at `w = 1/z`. Also returns whether `|p(z)|` is within its rounding-error bound (a root
/// to working precision).
fn newton_ratio(c: &[TwoFloat], rev: &[TwoFloat], z: Cdd) -> (Cdd, bool) {
    let n = c.len() - 1;
    // Relative unit roundoff of double-double, with a safety factor.
    let u = 8.0 * (n as f64 + 1.0) * 1.3e-32;
    if z.norm_f64() <= 1.0 {
        let (p, dp, b) = horner(c, z);
        let converged = p.norm_f64() <= u * b;
        (p.div(dp), converged)
    } else {
        let w = Cdd::new(TwoFloat::from(1.0), TwoFloat::from(0.0)).div(z);
        let (q, dq, b) = horner(rev, w);
        let converged = q.norm_f64() <= u * b;
        // n - w q'/q
        let t = Cdd::new(TwoFloat::from(n as f64), TwoFloat::from(0.0)).sub(w.mul(dq).div(q));
        (z.div(t), converged)
    }
}

/// The roots of `coefs` (descending powers; leading zeros are ignored, trailing zeros are
/// exact roots at the origin). An error for a zero or non-finite polynomial, or when the
/// iteration does not reach a backward-stable result.
pub fn poly_roots(coefs: &[f64]) -> Result<Roots, String> {
    if coefs.iter().any(|c| !c.is_finite()) {
        return Err("a coefficient is not finite".into());
    }
    let lead = coefs.iter().position(|&c| c != 0.0);
    let Some(lead) = lead else {
        return Err("the polynomial is zero".into());
    };
    let c: Vec<f64> = coefs[lead..].to_vec();
    let n = c.len() - 1;
    let zeros_at_origin = c.iter().rev().take_while(|&&v| v == 0.0).count();
    let core: Vec<f64> = c[..c.len() - zeros_at_origin].to_vec();
    let mut found: Vec<Complex<f64>> = aberth(&core)?;
    found.extend(std::iter::repeat_n(Complex::new(0.0, 0.0), zeros_at_origin));
    debug_assert_eq!(found.len(), n);
    // Double-double accuracy of a simple root is ~1e-30 relative; a real root of a cluster
    // may pick up a larger spurious imaginary part: 1e-12 relative is far above both and
    // far below any pair a filter designer would write.
    let roots = pair_conjugates(&found, 1e-12, Unpaired::MakeReal)?;
    let mut merged = merge_clusters(roots, &c);
    merged.sort_by(|a, b| {
        a.value
            .re
            .total_cmp(&b.value.re)
            .then(a.value.im.total_cmp(&b.value.im))
    });
    let flat: Vec<Complex<f64>> = merged
        .iter()
        .flat_map(|r| std::iter::repeat_n(r.value, r.multiplicity))
        .collect();
    let be = backward_error(&flat, &c);
    if be.is_nan() || be > BACKWARD_TOL {
        return Err(format!(
            "the computed roots reproduce the coefficients only to {be:.1} units of their \
             rounding (limit {BACKWARD_TOL}); the polynomial's roots cannot be resolved in \
             double-double precision"
        ));
    }
    Ok(Roots {
        roots: merged,
        backward_error: be,
    })
}

/// Aberth-Ehrlich on a polynomial without roots at the origin (or a constant).
fn aberth(c: &[f64]) -> Result<Vec<Complex<f64>>, String> {
    let n = c.len() - 1;
    if n == 0 {
        return Ok(vec![]);
    }
    if n == 1 {
        // Exact enough: one division, correctly rounded.
        return Ok(vec![Complex::new(-c[1] / c[0], 0.0)]);
    }
    // Scale z = s w with s a power of two near the geometric mean of the root moduli
    // |c_n / c_0|^(1/n) (exact): coefficient j becomes c_j s^(n-j), and the powers of w
    // stay near 1.
    let gm = (c[n] / c[0]).abs().powf(1.0 / n as f64);
    let e = (gm.log2().round() as i32).clamp(-1000 / n as i32, 1000 / n as i32);
    let s = 2f64.powi(e);
    let cd: Vec<TwoFloat> = (0..=n)
        .map(|j| TwoFloat::from(c[j] * 2f64.powi(e * (n - j) as i32)))
        .collect();
    let rev: Vec<TwoFloat> = cd.iter().rev().copied().collect();
    // Initial guesses: on a circle of radius max_k |c_k/c_0|^(1/k) (a bound on the roots'
    // size), rotated off the real axis.
    let c0 = f64::from(cd[0]).abs();
    let radius = (1..=n)
        .map(|k| (f64::from(cd[k]).abs() / c0).powf(1.0 / k as f64))
        .fold(0.0f64, f64::max)
        .max(1e-300);
    let mut z: Vec<Cdd> = (0..n)
        .map(|k| {
            let th = 2.0 * std::f64::consts::PI * (k as f64 + 0.25) / n as f64 + 0.4;
            Cdd::from_c(Complex::from_polar(radius * 0.9, th))
        })
        .collect();
    let mut done = vec![false; n];
    for _ in 0..MAX_SWEEPS {
        let mut all = true;
        for i in 0..n {
            if done[i] {
                continue;
            }
            let (ratio, conv) = newton_ratio(&cd, &rev, z[i]);
            if conv {
                done[i] = true;
                continue;
            }
            let mut sum = Cdd::zero();
            for j in 0..n {
                if j != i {
                    sum = sum.add(
                        Cdd::new(TwoFloat::from(1.0), TwoFloat::from(0.0)).div(z[i].sub(z[j])),
                    );
                }
            }
            let one = Cdd::new(TwoFloat::from(1.0), TwoFloat::from(0.0));
            let w = ratio.div(one.sub(ratio.mul(sum)));
            z[i] = z[i].sub(w);
            let zn = z[i].norm_f64();
            if !zn.is_finite() {
                return Err("root iteration diverged".into());
            }
            if w.norm_f64() <= 1e-31 * zn.max(1e-300) {
                done[i] = true;
            } else {
                all = false;
            }
        }
        if all && done.iter().all(|&d| d) {
            break;
        }
    }
    if !done.iter().all(|&d| d) {
        return Err(format!(
            "the Aberth-Ehrlich iteration did not converge in {MAX_SWEEPS} sweeps"
        ));
    }
    Ok(z.into_iter().map(|v| v.to_c() * s).collect())
}

/// What [`pair_conjugates`] does with a complex root that has no conjugate partner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Unpaired {
    /// An error, unless a partner lies within `tol` (relative to the root's modulus).
    Error {
        /// Relative distance within which a root's conjugate counts as its partner.
        tol: f64,
    },
    /// The roots of a near-multiple real cluster: a surplus root in one half plane, or two
    /// roots that are not each other's conjugates, become real (their real parts).
    MakeReal,
}

/// Conjugate pairs made exact (each pair averaged with its partner's conjugate), real
/// roots exactly real: a root whose imaginary part is within `real_rel` of its modulus is
/// real; the others are matched with the nearest conjugate in the other half plane, and an
/// unmatched one is handled as `unpaired` says. Output: the real roots, then each pair
/// (upper root first). The one conjugate-pairing routine of qforge (polynomial roots and
/// the roots of a spec or a discretized zpk).
pub fn pair_conjugates(
    v: &[Complex<f64>],
    real_rel: f64,
    unpaired: Unpaired,
) -> Result<Vec<Complex<f64>>, String> {
    let mut out = Vec::with_capacity(v.len());
    let mut upper: Vec<Complex<f64>> = Vec::new();
    let mut lower: Vec<Complex<f64>> = Vec::new();
    for &z in v {
        if z.im == 0.0 || z.im.abs() <= real_rel * z.norm() {
            out.push(Complex::new(z.re, 0.0));
        } else if z.im > 0.0 {
            upper.push(z);
        } else {
            lower.push(z);
        }
    }
    match unpaired {
        Unpaired::Error { .. } if upper.len() != lower.len() => {
            return Err("complex roots must come with their conjugates".into());
        }
        Unpaired::Error { .. } => {}
        // A real root inside a cluster of near-multiple roots (e.g. the five zeros of a
        // Butterworth high-pass at z = 1, which rounding of the coefficients splits apart)
        // is computed with an error of about eps^(1/m) and may carry an imaginary part far
        // above the threshold. It has no conjugate partner: when the two half-planes hold
        // different numbers of roots, the surplus roots nearest the real axis are real.
        Unpaired::MakeReal => {
            let (more, fewer) = if upper.len() > lower.len() {
                (&mut upper, lower.len())
            } else {
                (&mut lower, upper.len())
            };
            if more.len() > fewer {
                more.sort_by(|a, b| a.im.abs().total_cmp(&b.im.abs()));
                let surplus = more.len() - fewer;
                for z in more.drain(..surplus) {
                    out.push(Complex::new(z.re, 0.0));
                }
            }
        }
    }
    for u in upper {
        let (i, d) = lower
            .iter()
            .enumerate()
            .map(|(i, l)| (i, (l.conj() - u).norm()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("as many lower as upper roots");
        match unpaired {
            Unpaired::Error { tol } if d > tol * u.norm() => {
                return Err(format!(
                    "complex roots must come with their conjugates ({:.6}{:+.6}i has none)",
                    u.re, u.im
                ));
            }
            Unpaired::MakeReal if d > 0.5 * u.im.abs().min(lower[i].im.abs()) => {
                // Not each other's conjugates: two real roots of a cluster, one pushed
                // above and one below the axis.
                let l = lower.remove(i);
                out.push(Complex::new(u.re, 0.0));
                out.push(Complex::new(l.re, 0.0));
                continue;
            }
            _ => {}
        }
        let l = lower.remove(i);
        let m = Complex::new(0.5 * (u.re + l.re), 0.5 * (u.im - l.im));
        out.push(m);
        out.push(m.conj());
    }
    Ok(out)
}

/// Coefficients (descending, monic, double-double) of `prod (z - r_i)`.
fn poly_dd(roots: &[Complex<f64>]) -> Vec<Cdd> {
    let mut p = vec![Cdd::new(TwoFloat::from(1.0), TwoFloat::from(0.0))];
    for &r in roots {
        let rd = Cdd::from_c(r);
        let mut q = p.clone();
        q.push(Cdd::zero());
        for i in 0..p.len() {
            q[i + 1] = q[i + 1].sub(rd.mul(p[i]));
        }
        p = q;
    }
    p
}

/// Component-wise backward error of `roots` for the polynomial `c` (descending, `c[0] != 0`),
/// in units of `f64::EPSILON`: `max_j |c0 prod(z - r)_j - c_j| / (eps |c0| P_j)` with `P` the
/// coefficients of `prod (z + |r_i|)` (the size of the terms that make up coefficient j).
pub fn backward_error(roots: &[Complex<f64>], c: &[f64]) -> f64 {
    let p = poly_dd(roots);
    let abs: Vec<Complex<f64>> = roots.iter().map(|r| Complex::new(-r.norm(), 0.0)).collect();
    let pa = poly_dd(&abs);
    let c0 = c[0];
    let mut worst = 0.0f64;
    for j in 0..c.len() {
        let got = p[j].scale(TwoFloat::from(c0));
        let diff = (got.re - TwoFloat::from(c[j])).hi().hypot(got.im.hi());
        let scale = f64::EPSILON * c0.abs() * pa[j].re.hi().abs();
        let e = if scale > 0.0 {
            diff / scale
        } else if diff == 0.0 {
            0.0
        } else {
            f64::INFINITY
        };
        worst = worst.max(e);
    }
    worst
}

/// The root near `z0` of the `k`-th derivative of `c` (descending coefficients), by Newton
/// in double-double; `z0` itself when the iteration does not improve on it.
fn derivative_root(c: &[f64], k: usize, z0: Complex<f64>) -> Complex<f64> {
    let n = c.len() - 1;
    if k == 0 || k >= n {
        return z0;
    }
    // d^k/dz^k of c_j z^(n-j) is c_j (n-j)!/(n-j-k)! z^(n-j-k); integer factors are exact.
    let d: Vec<TwoFloat> = (0..=n - k)
        .map(|j| {
            let p = n - j;
            let f: f64 = (p - k + 1..=p).map(|v| v as f64).product();
            TwoFloat::from(c[j]) * TwoFloat::from(f)
        })
        .collect();
    let mut z = Cdd::from_c(z0);
    let start = horner(&d, z).0.norm_f64();
    for _ in 0..50 {
        let (p, dp, _) = horner(&d, z);
        if dp.norm_f64() == 0.0 {
            break;
        }
        let step = p.div(dp);
        z = z.sub(step);
        if step.norm_f64() <= 1e-31 * z.norm_f64().max(1e-300) {
            break;
        }
    }
    let zc = z.to_c();
    let end = horner(&d, Cdd::from_c(zc)).0.norm_f64();
    if zc.re.is_finite() && zc.im.is_finite() && end <= start {
        zc
    } else {
        z0
    }
}

/// Single-linkage clusters of `r` (roots within 1e-2 relative of each other), each a list
/// of indices, in the order of their first member; the backward-error test of
/// [`merge_clusters`] decides which become multiple roots.
fn clusters(r: &[Complex<f64>]) -> Vec<Vec<usize>> {
    let n = r.len();
    let mut label: Vec<usize> = (0..n).collect();
    fn find(l: &mut [usize], i: usize) -> usize {
        let mut i = i;
        while l[i] != i {
            l[i] = l[l[i]];
            i = l[i];
        }
        i
    }
    for i in 0..n {
        for j in i + 1..n {
            let scale = r[i].norm().max(r[j].norm()).max(1e-300);
            if (r[i] - r[j]).norm() <= 1e-2 * scale {
                let (a, b) = (find(&mut label, i), find(&mut label, j));
                label[a] = b;
            }
        }
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut seen: Vec<Option<usize>> = vec![None; n];
    for i in 0..n {
        let g = find(&mut label, i);
        match seen[g] {
            Some(k) => groups[k].push(i),
            None => {
                seen[g] = Some(groups.len());
                groups.push(vec![i]);
            }
        }
    }
    groups
}

/// Merges clusters of roots that the rounding of the coefficients cannot separate into one
/// multiple root at their centroid (see the module docs).
fn merge_clusters(r: Vec<Complex<f64>>, c: &[f64]) -> Vec<Root> {
    let n = r.len();
    let groups = clusters(&r);
    let mut current = r.clone();
    let mut mult: Vec<Option<usize>> = vec![Some(1); n];
    let base = backward_error(&current, c).max(1.0);
    for g in &groups {
        if g.len() < 2 {
            continue;
        }
        // Exact zeros already are a multiple root.
        if g.iter().all(|&i| r[i] == Complex::new(0.0, 0.0)) {
            continue;
        }
        // Only clusters in the upper half plane or on the real axis are tried; the
        // conjugate cluster follows.
        let mean: Complex<f64> = g.iter().map(|&i| r[i]).sum::<Complex<f64>>() / g.len() as f64;
        if mean.im < 0.0 {
            continue;
        }
        let is_real = mean.im == 0.0 || g.iter().all(|&i| r[i].im == 0.0);
        let mean = if is_real {
            Complex::new(mean.re, 0.0)
        } else {
            mean
        };
        // The iteration resolves an m-fold root only to about eps_dd^(1/m), and so does
        // the members' mean; the multiple root is the simple root of the (m-1)-th
        // derivative near it, which Newton finds to full precision.
        let centroid = derivative_root(c, g.len() - 1, mean);
        let centroid = if is_real {
            Complex::new(centroid.re, 0.0)
        } else {
            centroid
        };
        // The conjugate group (complex clusters).
        let conj_group: Vec<usize> = if is_real {
            vec![]
        } else {
            groups
                .iter()
                .find(|h| {
                    h.len() == g.len()
                        && (h.iter().map(|&i| r[i]).sum::<Complex<f64>>() / h.len() as f64
                            - centroid.conj())
                        .norm()
                            <= 1e-9 * centroid.norm()
                })
                .cloned()
                .unwrap_or_default()
        };
        if !is_real && conj_group.len() != g.len() {
            continue;
        }
        let mut trial = current.clone();
        for &i in g {
            trial[i] = centroid;
        }
        for &i in &conj_group {
            trial[i] = centroid.conj();
        }
        let be = backward_error(&trial, c);
        // Accept when the merged roots are as good a description of the given (rounded)
        // coefficients as their own rounding: a few ulps.
        if be <= 4.0_f64.max(base) && be <= BACKWARD_TOL / 2.0 {
            current = trial;
            mult[g[0]] = Some(g.len());
            for &i in &g[1..] {
                mult[i] = None;
            }
            if let Some((&h0, rest)) = conj_group.split_first() {
                mult[h0] = Some(g.len());
                for &i in rest {
                    mult[i] = None;
                }
            }
        }
    }
    // Collect distinct roots (exact zeros counted together).
    let mut out: Vec<Root> = Vec::new();
    for i in 0..n {
        let Some(m) = mult[i] else { continue };
        if let Some(e) = out.iter_mut().find(|e| e.value == current[i]) {
            e.multiplicity += m;
        } else {
            out.push(Root {
                value: current[i],
                multiplicity: m,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn poly(roots: &[Complex<f64>]) -> Vec<f64> {
        poly_dd(roots).iter().map(|c| c.to_c().re).collect()
    }

    #[test]
    fn simple_real_and_complex_roots() {
        // (z - 0.5)(z + 2)(z^2 - z + 0.5): roots 0.5, -2, 0.5 +- 0.5i
        let c = [1.0, 0.5, -2.0, 1.75, -0.5];
        let r = poly_roots(&c).unwrap();
        let mut f = r.flat();
        f.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        let want = [
            Complex::new(-2.0, 0.0),
            Complex::new(0.5, -0.5),
            Complex::new(0.5, 0.0),
            Complex::new(0.5, 0.5),
        ];
        for (g, w) in f.iter().zip(&want) {
            assert!((g - w).norm() < 1e-15, "{g} vs {w}");
        }
        assert_eq!(r.roots.iter().map(|r| r.multiplicity).sum::<usize>(), 4);
    }

    #[test]
    fn trailing_zeros_are_exact_roots_and_leading_zeros_are_ignored() {
        let r = poly_roots(&[0.0, 1.0, -0.5, 0.0, 0.0]).unwrap();
        assert_eq!(r.degree(), 3);
        let z = r.roots.iter().find(|r| r.value.norm() == 0.0).unwrap();
        assert_eq!(z.multiplicity, 2);
        assert!(poly_roots(&[0.0, 0.0]).is_err());
    }

    #[test]
    fn double_double_division_is_double_double_accurate() {
        let a = dd_div(TwoFloat::from(1.0), TwoFloat::from(3.0));
        let e = a * 3.0 - TwoFloat::from(1.0);
        assert!(f64::from(e).abs() < 1e-31, "{}", f64::from(e));
        assert!(a.lo() != 0.0);
    }

    #[test]
    fn linear_phase_fir_zeros_on_the_unit_circle() {
        // A symmetric 11-tap low-pass: zeros on the unit circle and reciprocal pairs.
        let h = [
            -0.0053, -0.0107, 0.0203, 0.1254, 0.2562, 0.3182, 0.2562, 0.1254, 0.0203, -0.0107,
            -0.0053,
        ];
        let r = poly_roots(&h).unwrap();
        assert_eq!(r.degree(), 10);
        assert!(r.backward_error < 4.0, "{}", r.backward_error);
    }

    #[test]
    fn rounded_triple_root_is_merged() {
        let c = poly(&[Complex::new(0.8, 0.0); 3]);
        let r = poly_roots(&c).unwrap();
        assert_eq!(r.roots.len(), 1, "{:?}", r.roots);
        assert_eq!(r.roots[0].multiplicity, 3);
        assert!((r.roots[0].value.re - 0.8).abs() < 1e-14);
        // Two genuinely distinct close roots are not merged.
        let c = poly(&[Complex::new(0.8, 0.0), Complex::new(0.8001, 0.0)]);
        let r = poly_roots(&c).unwrap();
        assert_eq!(r.roots.len(), 2);
    }

    #[test]
    fn a_fivefold_root_split_by_rounding_is_resolved() {
        // 5th-order Butterworth high-pass numerator: k (z - 1)^5 with rounded coefficients
        // (the corpus' f008 as tf); the pairing used to fail ("not in conjugate pairs").
        let c = [
            0.8679016781300763,
            -4.339508390650382,
            8.679016781300763,
            -8.679016781300763,
            4.339508390650382,
            -0.8679016781300763,
        ];
        let r = poly_roots(&c).expect("roots of k (z-1)^5");
        assert_eq!(r.degree(), 5);
        for z in r.flat() {
            assert!((z - Complex::new(1.0, 0.0)).norm() < 1e-5, "{z}");
        }
    }
}
