//! Noise schedules and the closed-form quantities of each method (no tensors here: plain f64 maths that the
//! networks and samplers broadcast).

pub mod ddpm;
pub mod karras;
