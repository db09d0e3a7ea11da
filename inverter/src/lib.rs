//! Inverter mathematics: amplitude-invariant Clarke and Park transforms, two-level
//! space-vector modulation, and the voltage limits (disk, inverter hexagon, dq safety hexagon).
//!
//! Conventions (paper = Zanelli et al., `shared/reference/paper.md`):
//!
//! * All quantities are `f64` on fixed-size nalgebra vectors; nothing allocates and nothing
//!   panics, whatever the input (non-finite inputs have a documented result per function).
//! * Clarke factor kappa = 2/3 (amplitude-invariant, eq. 12): a balanced three-phase set of
//!   amplitude `A` maps to an alpha-beta vector of length `A`; the zero sequence is dropped.
//! * Park (eq. 13): `u_dq = T_p(phi)^-1 u_alpha_beta` with `T_p(phi)` the counter-clockwise
//!   rotation by `phi`.
//! * Switch state `[a, b, c]`: `true` = leg connected to the positive rail. Voltage vector
//!   `100` lies on the positive alpha axis with length `2/3 u_dc` (eq. 12).
//! * Duty cycles, segment durations and dwell ratios are fractions of the PWM period.
//!
//! ```
//! use nalgebra::Vector2;
//! use rsm_inverter::{alpha_beta_from_dq, segments_from_duty, svm_from_alpha_beta};
//!
//! let u_dc_v = 556.0;
//! let u_ab_v = alpha_beta_from_dq(&Vector2::new(50.0, 200.0), 0.3);
//! let svm = svm_from_alpha_beta(&u_ab_v, u_dc_v);
//! assert!(!svm.limited);
//! // Switching model: integrate piecewise over the 7 segments (durations * T_pwm).
//! let segments = segments_from_duty(&svm.duty_abc);
//! let total: f64 = segments.iter().map(|s| s.duration_ratio).sum();
//! assert!((total - 1.0).abs() < 1e-12);
//! ```

mod limits;
mod svm;
mod switching;
mod transforms;

pub use limits::{
    disk_radius_v, is_in_hexagon, is_in_safety_hexagon_dq, limit_to_hexagon, project_onto_disk,
    safety_hexagon_dq, safety_hexagon_vertices_dq,
};
pub use svm::{DwellRatios, Sector, SvmOutput, svm_from_alpha_beta};
pub use switching::{
    Segment, SwitchState, alpha_beta_from_switch_state, alpha_beta_mean_from_duty,
    segments_from_duty,
};
pub use transforms::{
    abc_from_alpha_beta, alpha_beta_from_abc, alpha_beta_from_dq, dq_from_alpha_beta, rotate,
};
