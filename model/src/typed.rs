//! Typed I/O with the `fixed` crate, for the formats that fit its compile-time types
//! (`0 <= frac <= word <= 128`): a user's own Rust test bench can exchange `I1F15` values
//! with a design's `s16.15` port instead of raw integers. The run-time model itself works
//! on raw codes of any format the optimizer picks (negative `frac`, `frac > word`).
//!
//! ```
//! use fixed::types::I1F15;
//! use qforge_model::{typed, Format};
//! let port = Format::s(16, 15);
//! let x = I1F15::from_num(0.5);
//! let raw = typed::to_raw(port, x).unwrap();
//! assert_eq!(raw, 16384);
//! assert_eq!(typed::from_raw::<I1F15>(port, raw).unwrap(), x);
//! ```

use crate::{Format, ModelError};
use fixed::traits::Fixed;

/// Whether the `fixed` type `F` has exactly the layout of `format`.
pub fn matches<F: Fixed>(format: Format) -> bool {
    F::IS_SIGNED == format.signed
        && F::INT_NBITS + F::FRAC_NBITS == format.word
        && i64::from(F::FRAC_NBITS) == i64::from(format.frac)
}

fn check<F: Fixed>(format: Format) -> Result<(), ModelError> {
    if matches::<F>(format) {
        Ok(())
    } else {
        Err(ModelError::TypeLayoutMismatch)
    }
}

/// The value of a raw code of `format` as the `fixed` type `F` of the same layout.
pub fn from_raw<F: Fixed>(format: Format, raw: i64) -> Result<F, ModelError> {
    check::<F>(format)?;
    if !format.contains(raw as i128) {
        return Err(ModelError::InputOutOfRange { input: 0 });
    }
    let bits = F::Bits::try_from(raw).map_err(|_| ModelError::InputOutOfRange { input: 0 })?;
    Ok(F::from_bits(bits))
}

/// The raw code of a `fixed` value for a port of the same layout.
pub fn to_raw<F: Fixed>(format: Format, x: F) -> Result<i64, ModelError> {
    check::<F>(format)?;
    x.to_bits()
        .try_into()
        .map_err(|_| ModelError::InputOutOfRange { input: 0 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use fixed::types::{I1F15, I4F12, U8F8};

    #[test]
    fn layouts() {
        assert!(matches::<I1F15>(Format::s(16, 15)));
        assert!(!matches::<I1F15>(Format::s(16, 14)));
        assert!(!matches::<I4F12>(Format::u(16, 12)));
        assert!(matches::<U8F8>(Format::u(16, 8)));
        assert!(from_raw::<I1F15>(Format::s(18, 15), 1).is_err());
    }

    #[test]
    fn round_trip_every_code() {
        let f = Format::s(16, 12);
        for raw in f.min_raw()..=f.max_raw() {
            let x: I4F12 = from_raw(f, raw as i64).unwrap();
            assert_eq!(x.to_num::<f64>(), f.to_real(raw as i64));
            assert_eq!(to_raw(f, x).unwrap(), raw as i64);
        }
    }
}
