//! Rational filters in a well-conditioned form: roots, real sections and their state spaces.
//!
//! A transfer function or zpk is never multiplied out into polynomial coefficients or a
//! companion matrix for computation (DESIGN.md, "Numerics"). Instead:
//!
//! - [`Zpk`] holds the zeros, poles and gain (a tf's from [`crate::math::roots::poly_roots`] in
//!   double-double, a zpk's as given), every complex root with its exact conjugate;
//! - [`Zpk::sections`] pairs them into real first- and second-order sections
//!   ([`pair_sections`], scipy `zpk2sos` nearest pairing) with the gain spread over the
//!   sections;
//! - [`cascade_state_space`] realizes the sections in series, each in a normal form whose
//!   coefficients are the poles themselves (`[[σ, ω], [-ω, σ]]` for a pair, a triangular
//!   `[[p1, κ], [0, p2]]` for two real poles) and whose input/output vectors come from the
//!   numerator evaluated at the pole, `N(p) = g Π (p - z_j)`, a product of root differences
//!   (no cancellation between coefficients);
//! - [`Zpk::tustin`] is the exact bilinear map of every root (`z = (1 + s T/2)/(1 - s T/2)`,
//!   a zero at `z = -1` for each excess pole, the gain from the root products);
//! - [`partial_fractions`] gives the modal form of a zpk with repeated poles (Laurent
//!   coefficients from a Taylor series of the other factors), for the modal realization and
//!   for the second, independent reference.

use crate::math::lti::StateSpace;
use crate::math::roots;
use nalgebra::{Complex, DMatrix};

/// Two roots closer than this, relative to their size, are the same when poles of a given
/// zpk are grouped by multiplicity (a zpk repeats a root by writing it twice).
const SAME_ROOT_REL: f64 = 0.0;

/// Zeros, poles and gain of a SISO rational function `k Π(x - z_i) / Π(x - p_i)` (x = s or z).
#[derive(Debug, Clone, PartialEq)]
pub struct Zpk {
    /// Zeros, each complex one next to its exact conjugate, repeated by multiplicity.
    pub zeros: Vec<Complex<f64>>,
    /// Poles, as the zeros.
    pub poles: Vec<Complex<f64>>,
    /// Gain `k` (leading-coefficient ratio).
    pub gain: f64,
}

/// The poles and the zeros of one section.
pub type SectionRoots = (Vec<Complex<f64>>, Vec<Complex<f64>>);

/// One real section: at most two poles, at most as many zeros, and a gain.
#[derive(Debug, Clone, PartialEq)]
pub struct RootSection {
    /// Poles (one real, two real, or a conjugate pair).
    pub poles: Vec<Complex<f64>>,
    /// Zeros (at most as many as poles; a pair is conjugate).
    pub zeros: Vec<Complex<f64>>,
    /// Gain: the section is `gain Π(x - z) / Π(x - p)`.
    pub gain: f64,
}

/// Makes conjugate pairs exact (a root within `rel` of its partner's conjugate is averaged
/// with it), real roots exactly real; an error when a complex root has no conjugate
/// ([`roots::pair_conjugates`], strict).
pub fn exact_conjugates(v: &[Complex<f64>], rel: f64) -> Result<Vec<Complex<f64>>, String> {
    roots::pair_conjugates(
        v,
        rel,
        roots::Unpaired::Error {
            tol: rel.max(1e-10),
        },
    )
}

impl Zpk {
    /// From a spec's roots and gain: conjugates made exact; an error if a complex root has
    /// no conjugate (within 1e-10 relative) or there are more zeros than poles.
    pub fn new(zeros: &[Complex<f64>], poles: &[Complex<f64>], gain: f64) -> Result<Zpk, String> {
        if zeros.len() > poles.len() {
            return Err(format!(
                "{} zeros but only {} poles: improper",
                zeros.len(),
                poles.len()
            ));
        }
        if !gain.is_finite()
            || zeros
                .iter()
                .chain(poles)
                .any(|z| !z.re.is_finite() || !z.im.is_finite())
        {
            return Err("a root or the gain is not finite".into());
        }
        let _ = SAME_ROOT_REL;
        Ok(Zpk {
            zeros: exact_conjugates(zeros, 1e-10)?,
            poles: exact_conjugates(poles, 1e-10)?,
            gain,
        })
    }

    /// From `num/den` (descending powers): the roots of both in double-double
    /// ([`roots::poly_roots`]), the gain the ratio of the leading coefficients. Leading
    /// zeros are ignored; an improper function is an error.
    pub fn from_tf(num: &[f64], den: &[f64]) -> Result<Zpk, String> {
        let den_s: Vec<f64> = den.iter().copied().skip_while(|v| *v == 0.0).collect();
        let num_s: Vec<f64> = num.iter().copied().skip_while(|v| *v == 0.0).collect();
        if den_s.is_empty() {
            return Err("the denominator is zero".into());
        }
        if num_s.len() > den_s.len() {
            return Err(format!(
                "improper transfer function: numerator degree {} > denominator degree {}",
                num_s.len() - 1,
                den_s.len() - 1
            ));
        }
        if num_s.is_empty() {
            return Ok(Zpk {
                zeros: vec![],
                poles: roots::poly_roots(&den_s)
                    .map_err(|e| format!("denominator roots: {e}"))?
                    .flat(),
                gain: 0.0,
            });
        }
        let poles = roots::poly_roots(&den_s).map_err(|e| format!("denominator roots: {e}"))?;
        let zeros = roots::poly_roots(&num_s).map_err(|e| format!("numerator roots: {e}"))?;
        Ok(Zpk {
            zeros: zeros.flat(),
            poles: poles.flat(),
            gain: num_s[0] / den_s[0],
        })
    }

    /// Relative degree (poles minus zeros).
    pub fn relative_degree(&self) -> usize {
        self.poles.len() - self.zeros.len()
    }

    /// The exact bilinear (Tustin) map with step `t` (prewarped: pass the prewarped step):
    /// `x -> (1 + x t/2)/(1 - x t/2)` for every root, a zero at -1 per excess pole, gain
    /// `k Π(2/t - z_j) / Π(2/t - p_i)`. An error for a root at `s = 2/t` (mapped to infinity).
    pub fn tustin(&self, t: f64) -> Result<Zpk, String> {
        let c = 2.0 / t;
        let map = |x: Complex<f64>| -> Result<Complex<f64>, String> {
            let den = Complex::new(c, 0.0) - x;
            if den.norm() == 0.0 {
                return Err(format!("a root at s = 2/T = {c} maps to infinity"));
            }
            Ok((Complex::new(c, 0.0) + x) / den)
        };
        let mut g = Complex::new(self.gain, 0.0);
        for z in &self.zeros {
            g *= Complex::new(c, 0.0) - z;
        }
        for p in &self.poles {
            g /= Complex::new(c, 0.0) - p;
        }
        let mut zeros: Vec<Complex<f64>> = self
            .zeros
            .iter()
            .map(|&z| map(z))
            .collect::<Result<_, _>>()?;
        zeros.extend(std::iter::repeat_n(
            Complex::new(-1.0, 0.0),
            self.relative_degree(),
        ));
        let poles: Vec<Complex<f64>> = self
            .poles
            .iter()
            .map(|&p| map(p))
            .collect::<Result<_, _>>()?;
        Ok(Zpk {
            zeros: exact_conjugates(&zeros, 1e-13)?,
            poles: exact_conjugates(&poles, 1e-13)?,
            gain: g.re,
        })
    }

    /// Every pole exactly at the origin (a discrete FIR).
    pub fn all_poles_at_origin(&self) -> bool {
        self.poles.iter().all(|p| p.re == 0.0 && p.im == 0.0)
    }

    /// The real sections ([`pair_sections`]), the gain spread so that every section but the
    /// last has unit gain at the frequency of its key pole (discrete: `z = e^{i arg p}`;
    /// continuous: `s = i |p|`), the last one the rest.
    pub fn sections(&self, discrete: bool) -> Result<Vec<RootSection>, String> {
        let groups = pair_sections(&self.poles, &self.zeros)?;
        let mut out: Vec<RootSection> = groups
            .into_iter()
            .map(|(p, z)| RootSection {
                poles: p,
                zeros: z,
                gain: 1.0,
            })
            .collect();
        if out.is_empty() {
            return Ok(out);
        }
        let mut rest = self.gain;
        let last = out.len() - 1;
        for s in &mut out[..last] {
            let key = s.poles[0];
            let x = if discrete {
                let th = key.im.atan2(key.re);
                Complex::from_polar(1.0, th)
            } else {
                Complex::new(0.0, key.norm())
            };
            let mag = s.response(x).norm();
            if mag.is_finite() && mag > 0.0 {
                // Powers of two keep the products exact.
                let g = 2f64.powi(-(mag.log2().round() as i32));
                s.gain = g;
                rest /= g;
            }
        }
        out[last].gain = rest;
        Ok(out)
    }
}

impl RootSection {
    /// `gain Π(x - z) / Π(x - p)` at `x`.
    pub fn response(&self, x: Complex<f64>) -> Complex<f64> {
        let mut h = Complex::new(self.gain, 0.0);
        for z in &self.zeros {
            h *= x - z;
        }
        for p in &self.poles {
            h /= x - p;
        }
        h
    }

    /// The numerator of the strictly proper part, `N(x) = num(x) - D den(x)`, at a pole `p`
    /// (where `den(p) = 0`): `g Π(p - z_j)`.
    fn numerator_at_pole(&self, p: Complex<f64>) -> Complex<f64> {
        let mut v = Complex::new(self.gain, 0.0);
        for z in &self.zeros {
            v *= p - z;
        }
        v
    }

    /// The section as a state space in its normal form (see the module docs).
    pub fn state_space(&self) -> StateSpace {
        let np = self.poles.len();
        let d = if self.zeros.len() == np {
            self.gain
        } else {
            0.0
        };
        let m = |r: usize, c: usize, v: &[f64]| DMatrix::from_row_slice(r, c, v);
        match np {
            0 => StateSpace {
                a: DMatrix::zeros(0, 0),
                b: DMatrix::zeros(0, 1),
                c: DMatrix::zeros(1, 0),
                d: m(1, 1, &[self.gain]),
            },
            1 => {
                let p = self.poles[0].re;
                let r = self.numerator_at_pole(self.poles[0]).re;
                let (b, c) = split(r);
                StateSpace {
                    a: m(1, 1, &[p]),
                    b: m(1, 1, &[b]),
                    c: m(1, 1, &[c]),
                    d: m(1, 1, &[d]),
                }
            }
            _ => {
                let p = self.poles[0];
                if p.im != 0.0 {
                    // [[σ, ω], [-ω, σ]], B = [b1, 0]: c1 b1 = Im N(p)/ω, c2 b1 = -Re N(p)/ω.
                    let (s, w) = (p.re, p.im.abs());
                    let np_ = self.numerator_at_pole(Complex::new(s, w));
                    let mag = np_.norm() / w;
                    let b1 = if mag > 0.0 { mag.sqrt() } else { 1.0 };
                    StateSpace {
                        a: m(2, 2, &[s, w, -w, s]),
                        b: m(2, 1, &[b1, 0.0]),
                        c: m(1, 2, &[np_.im / w / b1, -np_.re / w / b1]),
                        d: m(1, 1, &[d]),
                    }
                } else {
                    // Two real poles: [[p1, κ], [0, p2]], B = [0, 1]: c2 = β1 (the z
                    // coefficient of N), c1 κ = N(p1).
                    let (p1, p2) = (self.poles[0].re, self.poles[1].re);
                    let n1 = self.numerator_at_pole(self.poles[0]).re;
                    let beta1 = match self.zeros.len() {
                        2 => self.gain * ((p1 - self.zeros[0].re) + (p2 - self.zeros[1].re)),
                        1 => self.gain,
                        _ => 0.0,
                    };
                    let kappa = if n1 != 0.0 && beta1 != 0.0 {
                        pow2(n1.abs() / beta1.abs())
                    } else if n1 != 0.0 {
                        pow2(n1.abs().sqrt())
                    } else {
                        1.0
                    };
                    StateSpace {
                        a: m(2, 2, &[p1, kappa, 0.0, p2]),
                        b: m(2, 1, &[0.0, 1.0]),
                        c: m(1, 2, &[n1 / kappa, beta1]),
                        d: m(1, 1, &[d]),
                    }
                }
            }
        }
    }
}

/// The power of two nearest `v` (> 0).
fn pow2(v: f64) -> f64 {
    2f64.powi(v.log2().round().clamp(-1000.0, 1000.0) as i32)
}

/// `r = b c` with `|b| = |c|` up to a power of two (b > 0).
fn split(r: f64) -> (f64, f64) {
    if r == 0.0 {
        return (1.0, 0.0);
    }
    let b = pow2(r.abs().sqrt());
    (b, r / b)
}

/// The sections in series (the first section reads the input), as one state space
/// (`A` block lower triangular, the sections' normal forms on the diagonal).
pub fn cascade_state_space(sections: &[RootSection]) -> StateSpace {
    let mut acc: Option<StateSpace> = None;
    for s in sections {
        let ss = s.state_space();
        acc = Some(match acc {
            None => ss,
            Some(prev) => crate::math::c2d::series(&prev, &ss),
        });
    }
    acc.unwrap_or_else(|| StateSpace {
        a: DMatrix::zeros(0, 0),
        b: DMatrix::zeros(0, 1),
        c: DMatrix::zeros(1, 0),
        d: DMatrix::identity(1, 1),
    })
}

/// One distinct pole of a partial-fraction expansion and its Laurent coefficients
/// `r_1..r_m` (`H = ... + Σ_k r_k / (x - p)^k`).
#[derive(Debug, Clone, PartialEq)]
pub struct PoleTerm {
    /// The pole (for a conjugate pair, the one with positive imaginary part only).
    pub pole: Complex<f64>,
    /// Multiplicity.
    pub multiplicity: usize,
    /// `r_1, ..., r_m`.
    pub coefs: Vec<Complex<f64>>,
}

/// `H = D + Σ terms` of a zpk: distinct poles grouped by exact equality (a zpk writes a
/// repeated pole twice), real poles and the upper member of each pair (the lower one is its
/// conjugate). Laurent coefficients from the Taylor series at `p` of
/// `F(x) = (x - p)^m H(x) = k Π(x - z_j) / Π_{q != p} (x - q)`: `r_k = F^{(m-k)}(p)/(m-k)!`.
pub fn partial_fractions(zpk: &Zpk) -> (f64, Vec<PoleTerm>) {
    let d = if zpk.zeros.len() == zpk.poles.len() {
        zpk.gain
    } else {
        0.0
    };
    let mut distinct: Vec<(Complex<f64>, usize)> = Vec::new();
    for &p in &zpk.poles {
        if let Some(e) = distinct.iter_mut().find(|e| e.0 == p) {
            e.1 += 1;
        } else {
            distinct.push((p, 1));
        }
    }
    let mut terms = Vec::new();
    for &(p, m) in &distinct {
        if p.im < 0.0 {
            continue;
        }
        // Taylor coefficients (in t = x - p) of F, truncated to m terms.
        let mut series = vec![Complex::new(0.0, 0.0); m];
        series[0] = Complex::new(zpk.gain, 0.0);
        let mul_lin = |s: &mut Vec<Complex<f64>>, a: Complex<f64>| {
            // s * (a + t)
            for k in (0..s.len()).rev() {
                let prev = if k > 0 {
                    s[k - 1]
                } else {
                    Complex::new(0.0, 0.0)
                };
                s[k] = s[k] * a + prev;
            }
        };
        let div_lin = |s: &mut Vec<Complex<f64>>, b: Complex<f64>| {
            // s / (b + t): (b + t) q = s  =>  q_k = (s_k - q_{k-1}) / b
            let mut prev = Complex::new(0.0, 0.0);
            for v in s.iter_mut() {
                let q = (*v - prev) / b;
                prev = q;
                *v = q;
            }
        };
        for &z in &zpk.zeros {
            mul_lin(&mut series, p - z);
        }
        for &(q, mq) in &distinct {
            if q == p {
                continue;
            }
            for _ in 0..mq {
                div_lin(&mut series, p - q);
            }
        }
        // r_k = series[m - k]
        let coefs = (1..=m).map(|k| series[m - k]).collect();
        terms.push(PoleTerm {
            pole: p,
            multiplicity: m,
            coefs,
        });
    }
    (d, terms)
}

/// Groups poles and zeros into sections like scipy `zpk2sos` (`pairing='nearest'`):
/// complex pole pairs make a section each, real poles are paired in order of closeness to
/// the unit circle (an odd one out, the farthest, makes a first-order section); sections
/// take their zeros in order of closeness to the unit circle, each the nearest zeros (a
/// complex pair or the nearest reals). The sections come out by increasing pole radius.
/// Roots must be exact conjugates with real ones exactly real ([`exact_conjugates`]).
pub fn pair_sections(
    poles: &[Complex<f64>],
    zeros: &[Complex<f64>],
) -> Result<Vec<SectionRoots>, String> {
    let closeness = |p: Complex<f64>| (1.0 - p.norm()).abs();
    let upper = |v: &[Complex<f64>]| -> (Vec<Complex<f64>>, Vec<f64>) {
        let c: Vec<Complex<f64>> = v.iter().copied().filter(|p| p.im > 0.0).collect();
        let r: Vec<f64> = v.iter().filter(|p| p.im == 0.0).map(|p| p.re).collect();
        (c, r)
    };
    let (pc, mut pr) = upper(poles);
    if poles.iter().filter(|p| p.im < 0.0).count() != pc.len() {
        return Err("sos: poles do not come in conjugate pairs".into());
    }
    let (mut zc, mut zr) = upper(zeros);
    if zeros.iter().filter(|p| p.im < 0.0).count() != zc.len() {
        return Err("sos: zeros do not come in conjugate pairs".into());
    }
    pr.sort_by(|x, y| {
        closeness(Complex::new(*x, 0.0)).total_cmp(&closeness(Complex::new(*y, 0.0)))
    });
    let mut groups: Vec<Vec<Complex<f64>>> = pc.iter().map(|&p| vec![p, p.conj()]).collect();
    for ch in pr.chunks(2) {
        groups.push(ch.iter().map(|&x| Complex::new(x, 0.0)).collect());
    }
    let key = |g: &Vec<Complex<f64>>| {
        g.iter()
            .copied()
            .min_by(|a, b| closeness(*a).total_cmp(&closeness(*b)))
            .unwrap()
    };
    let mut gz: Vec<Vec<Complex<f64>>> = vec![vec![]; groups.len()];
    let nz = zc.len() * 2 + zr.len();
    let take_real = |zr: &mut Vec<f64>, p: Complex<f64>| -> Option<f64> {
        let i = (0..zr.len()).min_by(|&i, &j| {
            (Complex::new(zr[i], 0.0) - p)
                .norm()
                .total_cmp(&(Complex::new(zr[j], 0.0) - p).norm())
        })?;
        Some(zr.remove(i))
    };
    // A first-order section takes a real zero first when the zero count is odd.
    if nz % 2 == 1 {
        if let Some(gi) = groups.iter().position(|g| g.len() == 1) {
            let z = take_real(&mut zr, groups[gi][0])
                .ok_or("sos: odd zero count without a real zero")?;
            gz[gi].push(Complex::new(z, 0.0));
        }
    }
    let mut order: Vec<usize> = (0..groups.len()).collect();
    order.sort_by(|&i, &j| closeness(key(&groups[i])).total_cmp(&closeness(key(&groups[j]))));
    for &gi in &order {
        let cap = groups[gi].len() - gz[gi].len();
        if cap == 0 {
            continue;
        }
        let p = key(&groups[gi]);
        let dc = (0..zc.len()).min_by(|&i, &j| (zc[i] - p).norm().total_cmp(&(zc[j] - p).norm()));
        let dr = (0..zr.len()).min_by(|&i, &j| {
            (Complex::new(zr[i], 0.0) - p)
                .norm()
                .total_cmp(&(Complex::new(zr[j], 0.0) - p).norm())
        });
        let use_pair = match (dc, dr) {
            (Some(c), Some(r)) => {
                cap == 2
                    && ((zc[c] - p).norm() < (Complex::new(zr[r], 0.0) - p).norm() || zr.len() < 2)
            }
            (Some(_), None) => cap == 2,
            _ => false,
        };
        if use_pair {
            let z = zc.remove(dc.unwrap());
            gz[gi].push(z);
            gz[gi].push(z.conj());
        } else if dr.is_some() {
            for _ in 0..cap {
                if let Some(z) = take_real(&mut zr, p) {
                    gz[gi].push(Complex::new(z, 0.0));
                }
            }
        }
    }
    // Zeros left over (more zeros than the pole groups could take in order): give each
    // remaining pair or real to a section with room.
    for gi in 0..groups.len() {
        while groups[gi].len() > gz[gi].len() {
            let cap = groups[gi].len() - gz[gi].len();
            if cap >= 2 && !zc.is_empty() {
                let z = zc.remove(0);
                gz[gi].push(z);
                gz[gi].push(z.conj());
            } else if !zr.is_empty() {
                gz[gi].push(Complex::new(zr.remove(0), 0.0));
            } else {
                break;
            }
        }
    }
    if !zc.is_empty() || !zr.is_empty() {
        return Err("sos: could not assign every zero to a section".into());
    }
    let mut out: Vec<SectionRoots> = groups.into_iter().zip(gz).collect();
    out.sort_by(|x, y| {
        let r = |g: &Vec<Complex<f64>>| g.iter().map(|p| p.norm()).fold(0.0, f64::max);
        r(&x.0).total_cmp(&r(&y.0))
    });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn impulse(ss: &StateSpace, n: usize) -> Vec<f64> {
        ss.impulse_response(n).iter().map(|m| m[(0, 0)]).collect()
    }

    #[test]
    fn section_forms_realize_their_transfer_functions() {
        // Compare the normal forms with the direct recursion of each section's tf.
        let cases = vec![
            RootSection {
                poles: vec![Complex::new(0.6, 0.3), Complex::new(0.6, -0.3)],
                zeros: vec![Complex::new(-0.2, 0.9), Complex::new(-0.2, -0.9)],
                gain: 0.7,
            },
            RootSection {
                poles: vec![Complex::new(0.5, 0.0), Complex::new(0.5, 0.0)],
                zeros: vec![Complex::new(-1.0, 0.0)],
                gain: 1.5,
            },
            RootSection {
                poles: vec![Complex::new(0.9, 0.0), Complex::new(-0.3, 0.0)],
                zeros: vec![Complex::new(0.2, 0.0), Complex::new(-1.0, 0.0)],
                gain: -0.4,
            },
            RootSection {
                poles: vec![Complex::new(0.25, 0.0)],
                zeros: vec![],
                gain: 3.0,
            },
        ];
        for s in cases {
            let ss = s.state_space();
            // direct recursion of b(z)/a(z) with b, a from the roots
            let poly = |r: &[Complex<f64>]| {
                let mut p = vec![Complex::new(1.0, 0.0)];
                for &x in r {
                    let mut q = p.clone();
                    q.push(Complex::new(0.0, 0.0));
                    for i in 0..p.len() {
                        q[i + 1] -= x * p[i];
                    }
                    p = q;
                }
                p.iter().map(|c| c.re).collect::<Vec<f64>>()
            };
            let a = poly(&s.poles);
            let mut b = vec![0.0; s.poles.len() - s.zeros.len()];
            b.extend(poly(&s.zeros).iter().map(|v| v * s.gain));
            let n = 40;
            let mut y = vec![0.0; n];
            for k in 0..n {
                let mut v = if k < b.len() { b[k] } else { 0.0 };
                for j in 1..a.len() {
                    if k >= j {
                        v -= a[j] * y[k - j];
                    }
                }
                y[k] = v;
            }
            let h = impulse(&ss, n);
            for k in 0..n {
                assert!(
                    (h[k] - y[k]).abs() < 1e-14,
                    "{s:?} k={k}: {} vs {}",
                    h[k],
                    y[k]
                );
            }
        }
    }

    #[test]
    fn partial_fractions_with_a_double_pole() {
        // H = 1 / (z - 0.5)^2: r_2 = 1, r_1 = 0.
        let z = Zpk::new(&[], &[Complex::new(0.5, 0.0), Complex::new(0.5, 0.0)], 1.0).unwrap();
        let (d, t) = partial_fractions(&z);
        assert_eq!(d, 0.0);
        assert_eq!(t.len(), 1);
        assert_eq!(t[0].multiplicity, 2);
        assert!((t[0].coefs[1] - Complex::new(1.0, 0.0)).norm() < 1e-15);
        assert!(t[0].coefs[0].norm() < 1e-15);
        // H = (z + 1) / ((z - 0.5)^2 (z - 0.2)): r_2 = 1.5/0.3 = 5, r_1 = d/dz[(z+1)/(z-0.2)] at
        // 0.5 = -1.2/0.09.
        let z = Zpk::new(
            &[Complex::new(-1.0, 0.0)],
            &[
                Complex::new(0.5, 0.0),
                Complex::new(0.5, 0.0),
                Complex::new(0.2, 0.0),
            ],
            1.0,
        )
        .unwrap();
        let (_, t) = partial_fractions(&z);
        let t5 = t.iter().find(|t| t.pole.re == 0.5).unwrap();
        assert!((t5.coefs[1].re - 5.0).abs() < 1e-14);
        assert!((t5.coefs[0].re + 1.2 / 0.09).abs() < 1e-12);
    }

    #[test]
    fn tustin_maps_roots_and_gain() {
        // H(s) = w/(s + w): H(z) = K (z + 1)/(z - p), p = (1 - wT/2)/(1 + wT/2).
        let (w, t) = (1000.0, 1e-4);
        let z = Zpk::new(&[], &[Complex::new(-w, 0.0)], w)
            .unwrap()
            .tustin(t)
            .unwrap();
        let p = (1.0 - w * t / 2.0) / (1.0 + w * t / 2.0);
        assert!((z.poles[0].re - p).abs() < 1e-15);
        assert_eq!(z.zeros, vec![Complex::new(-1.0, 0.0)]);
        // DC gain 1: K * 2 / (1 - p) = 1
        assert!((z.gain * 2.0 / (1.0 - p) - 1.0).abs() < 1e-13);
    }
}
