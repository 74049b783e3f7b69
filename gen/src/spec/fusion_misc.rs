//! Spec types of the complementary filters, the Kalman variants and the model-inversion
//! compensator (`docs/SCHEMA.md`, "Complementary filters", "Kalman variants",
//! "Model-inversion compensator").

use super::KalmanSpec;

/// A continuous (or, for a discrete Kalman plant, discrete) rational function
/// `{ num, den }`, descending powers.
#[derive(Debug, Clone, PartialEq)]
pub struct RationalSpec {
    /// Numerator, descending powers (leading zeros removed).
    pub num: Vec<f64>,
    /// Denominator, descending powers, leading coefficient non-zero.
    pub den: Vec<f64>,
}

/// How a complementary filter is built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ComplementaryMethod {
    /// IIR of order 1 or 2, Tustin prewarped at the crossover.
    Iir {
        /// 1 or 2.
        order: u32,
    },
    /// Linear-phase equiripple FIR low-pass (Parks-McClellan); high-pass = delay - low-pass.
    Fir {
        /// Odd number of taps.
        taps: usize,
        /// Width of the transition band, centred on the crossover, Hz.
        transition_hz: f64,
    },
}

/// `type = "complementary"`: slow sensor low-passed, fast sensor high-passed, summed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComplementarySpec {
    /// Crossover frequency, Hz (below Nyquist).
    pub crossover_hz: f64,
    /// IIR or FIR.
    pub method: ComplementaryMethod,
}

/// A colored measurement-noise model of one sensor (thesis 3.24-3.26).
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseModelSpec {
    /// Strictly proper shaping filter `N_i` (in the plant's time domain) driven by unit
    /// white noise: `v_i = N_i n_i`.
    pub shape: RationalSpec,
}

/// `type = "kalman"` with `variant = "weighted"` or `[[filter.noise_model]]`.
#[derive(Debug, Clone)]
pub struct KalmanExtSpec {
    /// The plain Kalman description (plant, noise, estimated outputs).
    pub base: KalmanSpec,
    /// `variant = "weighted"`: one SISO filter per measurement, inverse-variance combined.
    pub weighted: bool,
    /// One colored-noise model per measurement (empty: white measurement noise only).
    pub noise_models: Vec<NoiseModelSpec>,
}

/// The DC relation of a model-inversion compensator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InverseDc {
    /// `F(0) G(0) = 1`, added poles all real at the bandwidth.
    Unity,
    /// The thesis' G4: DC and high-frequency gain of `G3 = 1/(1 + G)`
    /// (`F(0) G(0) = G(0)/(1 + G(0))`, `F(inf) = lim D/N`), real part of the added poles
    /// at the bandwidth.
    Loop,
}

/// `type = "inverse"`: `F(s) = 1/G(s)` made proper by added poles.
#[derive(Debug, Clone, PartialEq)]
pub struct InverseSpec {
    /// The continuous, minimum-phase sensor model `G(s)`.
    pub model: RationalSpec,
    /// Where the added poles go, Hz (`w_b = 2 pi bandwidth_hz` rad/s).
    pub bandwidth_hz: f64,
    /// The DC relation (default unity).
    pub dc: InverseDc,
}
