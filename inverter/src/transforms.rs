//! Amplitude-invariant Clarke transform (kappa = 2/3, eq. 12) and Park transform (eq. 13).
//!
//! Pure arithmetic: non-finite inputs propagate into the outputs, nothing panics.

use nalgebra::{Vector2, Vector3};

/// sqrt(3)/2.
const HALF_SQRT_3: f64 = 0.866_025_403_784_438_6;

/// Amplitude-invariant Clarke transform, abc -> alpha-beta (kappa = 2/3, the matrix of eq. 12):
///
/// `u_ab = 2/3 [1  -1/2  -1/2; 0  sqrt(3)/2  -sqrt(3)/2] u_abc`.
///
/// A balanced set of amplitude `A` gives `|u_ab| = A`; the zero-sequence component
/// (common mode) is removed.
pub fn alpha_beta_from_abc(u_abc: &Vector3<f64>) -> Vector2<f64> {
    let (a, b, c) = (u_abc.x, u_abc.y, u_abc.z);
    Vector2::new((2.0 * a - b - c) / 3.0, (2.0 / 3.0) * HALF_SQRT_3 * (b - c))
}

/// Inverse amplitude-invariant Clarke transform, alpha-beta -> abc.
///
/// Returns the zero-sequence-free phase values
/// `u_a = u_alpha`, `u_b = -u_alpha/2 + sqrt(3)/2 u_beta`, `u_c = -u_alpha/2 - sqrt(3)/2 u_beta`
/// (they sum to zero), so `alpha_beta_from_abc(abc_from_alpha_beta(u)) == u`.
pub fn abc_from_alpha_beta(u_alpha_beta: &Vector2<f64>) -> Vector3<f64> {
    let (alpha, beta) = (u_alpha_beta.x, u_alpha_beta.y);
    Vector3::new(
        alpha,
        -0.5 * alpha + HALF_SQRT_3 * beta,
        -0.5 * alpha - HALF_SQRT_3 * beta,
    )
}

/// Counter-clockwise rotation by `angle_rad`: `T_p(angle) v` with
/// `T_p(phi) = [cos(phi)  -sin(phi); sin(phi)  cos(phi)]` (the inverse of the matrix in eq. 13).
pub fn rotate(v: &Vector2<f64>, angle_rad: f64) -> Vector2<f64> {
    let (sin, cos) = angle_rad.sin_cos();
    Vector2::new(cos * v.x - sin * v.y, sin * v.x + cos * v.y)
}

/// Park transform, stationary alpha-beta -> rotating dq frame at electrical angle `angle_rad`
/// (eq. 13): `u_dq = T_p(phi)^-1 u_ab = [cos(phi)  sin(phi); -sin(phi)  cos(phi)] u_ab`.
pub fn dq_from_alpha_beta(u_alpha_beta: &Vector2<f64>, angle_rad: f64) -> Vector2<f64> {
    rotate(u_alpha_beta, -angle_rad)
}

/// Inverse Park transform, dq at electrical angle `angle_rad` -> alpha-beta:
/// `u_ab = T_p(phi) u_dq` (inverse of eq. 13).
pub fn alpha_beta_from_dq(u_dq: &Vector2<f64>, angle_rad: f64) -> Vector2<f64> {
    rotate(u_dq, angle_rad)
}
