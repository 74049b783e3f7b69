//! Lab tools beside the flow: PSD / resolution analysis of measured data (`qforge
//! analyze`) and the sensor-fusion demo.

pub mod fusion_demo;
pub mod psd_analysis;
