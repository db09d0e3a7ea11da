//! Shared test helpers: a small deterministic PRNG and geometry helpers.
// Each test binary uses a different subset of these helpers.
#![allow(dead_code)]

use std::f64::consts::PI;

use nalgebra::{Vector2, Vector3};
use rsm_inverter::{Segment, alpha_beta_from_switch_state};
use rsm_test_support::SplitMix64;

/// The shared SplitMix64 generator with the sampling helpers of these tests.
pub struct Rng(SplitMix64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(SplitMix64::new(seed))
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0.range(lo, hi)
    }

    pub fn angle(&mut self) -> f64 {
        self.uniform(-2.0 * PI, 2.0 * PI)
    }
}

/// DC-link voltages the properties are checked for.
pub const U_DC_V: [f64; 3] = [300.0, 556.0, 700.0];

pub fn polar(radius: f64, angle_rad: f64) -> Vector2<f64> {
    Vector2::new(radius * angle_rad.cos(), radius * angle_rad.sin())
}

/// Radius of the inverter hexagon (vertices 2/3 u_dc at k*60 deg) in direction `angle_rad`,
/// from the polar equation of a regular hexagon (independent of the crate's implementation).
pub fn hexagon_radius_v(angle_rad: f64, u_dc_v: f64) -> f64 {
    let sector_width = PI / 3.0;
    let within = angle_rad.rem_euclid(sector_width) - sector_width / 2.0;
    (u_dc_v / 3.0_f64.sqrt()) / within.cos()
}

/// Period-average alpha-beta voltage of a segment list, integrating the switch-state
/// voltages (eq. 12) over the segment durations.
pub fn segments_mean_alpha_beta(segments: &[Segment], u_dc_v: f64) -> Vector2<f64> {
    segments
        .iter()
        .map(|s| alpha_beta_from_switch_state(s.state, u_dc_v) * s.duration_ratio)
        .sum()
}

pub fn all_in_unit_interval(duty: &Vector3<f64>) -> bool {
    duty.iter().all(|d| (0.0..=1.0).contains(d))
}
