//! Fixed-point formats `s<word>.<frac>` / `u<word>.<frac>` and quantization
//! exactly as `FIXED_POINT.md` defines them.

use crate::ModelError;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;
use std::str::FromStr;

/// Largest word length of anything stored (states, coefficients, ports).
pub const MAX_STORED_WORD: u32 = 64;

/// A two's-complement (`s`) or unsigned (`u`) fixed-point format: a raw integer `r` of
/// `word` bits whose value is `r * 2^-frac`. `frac` may be negative or exceed `word`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Format {
    /// Two's complement signed (`s`) or unsigned (`u`).
    pub signed: bool,
    /// Word length in bits, `1..=64`.
    pub word: u32,
    /// Fraction bits: the LSB weighs `2^-frac`.
    pub frac: i32,
}

impl Format {
    /// A signed format; panics never, checks nothing (see [`Format::new`]).
    pub const fn s(word: u32, frac: i32) -> Self {
        Format {
            signed: true,
            word,
            frac,
        }
    }

    /// An unsigned format.
    pub const fn u(word: u32, frac: i32) -> Self {
        Format {
            signed: false,
            word,
            frac,
        }
    }

    /// A checked format: `1 <= word <= 64`.
    pub fn new(signed: bool, word: u32, frac: i32) -> Result<Self, ModelError> {
        if word == 0 || word > MAX_STORED_WORD {
            return Err(ModelError::BadWordLength { word });
        }
        Ok(Format { signed, word, frac })
    }

    /// Smallest raw code.
    pub fn min_raw(&self) -> i128 {
        if self.signed {
            -(1i128 << (self.word - 1))
        } else {
            0
        }
    }

    /// Largest raw code.
    pub fn max_raw(&self) -> i128 {
        if self.signed {
            (1i128 << (self.word - 1)) - 1
        } else {
            (1i128 << self.word) - 1
        }
    }

    /// Weight of one LSB, `2^-frac`.
    pub fn lsb(&self) -> f64 {
        2f64.powi(-self.frac)
    }

    /// Weight of the MSB, `2^(word-1-frac)` (the sign bit when signed).
    pub fn msb_weight(&self) -> f64 {
        2f64.powi(self.word as i32 - 1 - self.frac)
    }

    /// Smallest real value.
    pub fn min_value(&self) -> f64 {
        self.min_raw() as f64 * self.lsb()
    }

    /// Largest real value.
    pub fn max_value(&self) -> f64 {
        self.max_raw() as f64 * self.lsb()
    }

    /// Largest magnitude, `max(|min|, |max|)`.
    pub fn max_abs(&self) -> f64 {
        self.min_value().abs().max(self.max_value().abs())
    }

    /// Real value of a raw code.
    pub fn to_real(&self, raw: i64) -> f64 {
        raw as f64 * self.lsb()
    }

    /// Whether a raw code fits.
    pub fn contains(&self, raw: i128) -> bool {
        raw >= self.min_raw() && raw <= self.max_raw()
    }

    /// Clamps a raw value into range; returns the clamped value and whether it saturated.
    pub fn saturate(&self, raw: i128) -> (i128, bool) {
        if raw < self.min_raw() {
            (self.min_raw(), true)
        } else if raw > self.max_raw() {
            (self.max_raw(), true)
        } else {
            (raw, false)
        }
    }

    /// Keeps the low `word` bits (two's complement when signed); returns whether it wrapped.
    pub fn wrap(&self, raw: i128) -> (i128, bool) {
        let w = self.word;
        let m = 1i128 << w;
        let mut v = raw.rem_euclid(m);
        if self.signed && v >= (1i128 << (w - 1)) {
            v -= m;
        }
        (v, v != raw)
    }

    /// The real-valued CSV conversion of FIXED_POINT.md: `floor(x * 2^f + 0.5)`, saturated.
    /// Returns the code and whether it saturated. Non-finite input is an error.
    pub fn from_real(&self, x: f64) -> Result<(i64, bool), ModelError> {
        if !x.is_finite() {
            return Err(ModelError::NonFinite);
        }
        // x * 2^f is exact in binary floating point (a power-of-two scaling) unless it
        // over- or underflows; adding 0.5 may round, but only when |x 2^f| >= 2^52,
        // where every representable value is already an integer or the code saturates.
        let scaled = x * 2f64.powi(self.frac);
        let r = if scaled.abs() >= 4.5e15 {
            scaled
        } else {
            (scaled + 0.5).floor()
        };
        let (lo, hi) = (self.min_raw() as f64, self.max_raw() as f64);
        if r < lo {
            Ok((self.min_raw() as i64, true))
        } else if r > hi {
            Ok((self.max_raw() as i64, true))
        } else {
            Ok((r as i64, false))
        }
    }

    /// Number of raw codes is `2^word`; the uniform full-range RMS of this format's values
    /// (codes uniform over the whole range), `sqrt(E[x^2])`.
    pub fn uniform_rms(&self) -> f64 {
        // Discrete uniform over [min, max] raw: mean m, variance (N^2 - 1)/12.
        let n = (self.max_raw() - self.min_raw() + 1) as f64;
        let mean = (self.max_raw() + self.min_raw()) as f64 / 2.0;
        ((n * n - 1.0) / 12.0 + mean * mean).sqrt() * self.lsb()
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}{}.{}",
            if self.signed { 's' } else { 'u' },
            self.word,
            self.frac
        )
    }
}

impl FromStr for Format {
    type Err = ModelError;
    /// Parses `^[su]\d+\.-?\d+$` with `1 <= word <= 64`.
    fn from_str(s: &str) -> Result<Self, ModelError> {
        let bad = || ModelError::BadFormatString;
        let mut chars = s.chars();
        let signed = match chars.next() {
            Some('s') => true,
            Some('u') => false,
            _ => return Err(bad()),
        };
        let rest = chars.as_str();
        let (w, f) = rest.split_once('.').ok_or_else(bad)?;
        if w.is_empty() || !w.bytes().all(|b| b.is_ascii_digit()) {
            return Err(bad());
        }
        let fd = f.strip_prefix('-').unwrap_or(f);
        if fd.is_empty() || !fd.bytes().all(|b| b.is_ascii_digit()) {
            return Err(bad());
        }
        let word: u32 = w
            .parse()
            .map_err(|_| ModelError::BadWordLength { word: u32::MAX })?;
        let frac: i32 = f.parse().map_err(|_| bad())?;
        if !(-4096..=4096).contains(&frac) {
            return Err(bad());
        }
        Format::new(signed, word, frac)
    }
}

impl Serialize for Format {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for Format {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse()
            .map_err(|e: ModelError| serde::de::Error::custom(format!("`{s}`: {e}")))
    }
}

/// Rounding of a quantization that drops bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Rounding {
    /// Arithmetic shift right: toward minus infinity.
    Floor,
    /// Add half an output LSB, then floor: round half up (toward plus infinity).
    Nearest,
}

/// What happens when a quantized value leaves its format's range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Overflow {
    /// Keep the low bits (only where the design proves the value stays in range).
    Wrap,
    /// Clamp to the range.
    Saturate,
}

/// Outcome of one quantization: the stored raw code and whether the range was left.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Quantized {
    /// Raw code in the target format.
    pub raw: i128,
    /// The rounded value was outside the format (it saturated or wrapped).
    pub overflowed: bool,
}

/// Quantizes an exact value `x` with `fx` fraction bits to `to`, as FIXED_POINT.md says:
/// shift (`floor` or `nearest`), then wrap or saturate to `to.word` bits.
///
/// `x` must leave headroom for the rounding constant (the design's accumulator widths
/// guarantee it); the shift itself is exact in `i128`.
pub fn quantize(x: i128, fx: i32, to: Format, rounding: Rounding, overflow: Overflow) -> Quantized {
    let s = fx - to.frac;
    let shifted = if s <= 0 {
        let l = (-s) as u32;
        if l >= 127 {
            if x == 0 {
                0
            } else if x > 0 {
                i128::MAX
            } else {
                i128::MIN
            }
        } else {
            x.checked_shl(l)
                .filter(|v| v >> l == x)
                .unwrap_or(if x > 0 { i128::MAX } else { i128::MIN })
        }
    } else {
        let s = s as u32;
        if s >= 127 {
            match rounding {
                Rounding::Floor => {
                    if x < 0 {
                        -1
                    } else {
                        0
                    }
                }
                // (x + 2^(s-1)) >> s with |x| < 2^126 <= 2^(s-1): 0 for x >= -2^(s-1).
                Rounding::Nearest => 0,
            }
        } else {
            match rounding {
                Rounding::Floor => x >> s,
                Rounding::Nearest => (x + (1i128 << (s - 1))) >> s,
            }
        }
    };
    let (raw, overflowed) = match overflow {
        Overflow::Saturate => to.saturate(shifted),
        Overflow::Wrap => to.wrap(shifted),
    };
    Quantized { raw, overflowed }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_and_display_round_trip() {
        for s in ["s16.15", "u8.0", "s18.34", "s4.-3", "u64.70", "s1.0"] {
            let f: Format = s.parse().unwrap();
            assert_eq!(f.to_string(), s);
        }
        for bad in [
            "", "s", "s16", "s16.", "x16.15", "s0.0", "s65.0", "s16.1.5", "s-1.0", "S16.15",
            "s16.+1", " s16.15",
        ] {
            assert!(bad.parse::<Format>().is_err(), "{bad:?} parsed");
        }
    }

    #[test]
    fn ranges() {
        let f = Format::s(16, 15);
        assert_eq!((f.min_raw(), f.max_raw()), (-32768, 32767));
        assert_eq!(f.min_value(), -1.0);
        let u = Format::u(8, 0);
        assert_eq!((u.min_raw(), u.max_raw()), (0, 255));
    }

    #[test]
    fn from_real_rounds_half_up_and_saturates() {
        let f = Format::s(16, 15);
        assert_eq!(f.from_real(0.5).unwrap(), (16384, false));
        // -1.5 LSB rounds half up to -1 LSB (not Rust's round-half-away to -2).
        assert_eq!(f.from_real(-1.5 / 32768.0).unwrap(), (-1, false));
        assert_eq!(f.from_real(2.5 / 32768.0).unwrap(), (3, false));
        assert_eq!(f.from_real(1.0).unwrap(), (32767, true));
        assert_eq!(f.from_real(-3.0).unwrap(), (-32768, true));
        assert!(f.from_real(f64::NAN).is_err());
    }

    #[test]
    fn quantize_modes() {
        let to = Format::s(4, 0);
        // 2.5 with one fraction bit = raw 5
        assert_eq!(quantize(5, 1, to, Rounding::Nearest, Overflow::Wrap).raw, 3);
        assert_eq!(quantize(5, 1, to, Rounding::Floor, Overflow::Wrap).raw, 2);
        assert_eq!(
            quantize(-5, 1, to, Rounding::Nearest, Overflow::Wrap).raw,
            -2
        );
        assert_eq!(quantize(-5, 1, to, Rounding::Floor, Overflow::Wrap).raw, -3);
        // 9 wraps to -7 in s4, saturates to 7
        let q = quantize(9, 0, to, Rounding::Floor, Overflow::Wrap);
        assert_eq!((q.raw, q.overflowed), (-7, true));
        let q = quantize(9, 0, to, Rounding::Floor, Overflow::Saturate);
        assert_eq!((q.raw, q.overflowed), (7, true));
        // left shift
        assert_eq!(
            quantize(3, 0, Format::s(8, 2), Rounding::Floor, Overflow::Wrap).raw,
            12
        );
    }
}
