//! The pieces of eq. 14 that enter the SQP subproblem (eqs. 15-16) besides the dynamics:
//! the stage weights with the `T_h/(2N)` factor, the disk constraint `h(u) = u'u <= rho^2`
//! linearised at the iterate with its multiplier-weighted curvature (SCQP, Verschueren et
//! al. 2016), the safety hexagon rows, and the objective of eq. 14 itself.

use nalgebra::{Matrix2, Vector2};

/// The weights of the QP: with `dt = T_h/N`, the stage cost `T_h/(2N) (q |dpsi|^2 + r |du|^2)`
/// is `1/2 dpsi' (dt q I) dpsi + 1/2 du' (dt r I) du`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OcpWeights {
    /// `dt q` in 1/Wb^2 (stage Hessian on the flux).
    pub flux: f64,
    /// `dt r` in 1/V^2 (stage Hessian on the voltage, before the disk's curvature).
    pub voltage: f64,
    /// `W_N` in 1/Wb^2.
    pub terminal: Matrix2<f64>,
}

impl OcpWeights {
    /// The weights for interval `dt_s` and the paper's `q` (1/(Wb^2 s)), `r` (1/(V^2 s)).
    pub fn new(dt_s: f64, q: f64, r: f64, terminal: Matrix2<f64>) -> Self {
        Self {
            flux: dt_s * q,
            voltage: dt_s * r,
            terminal,
        }
    }

    /// The objective of eq. 14 for the trajectory `psi` (N+1 nodes) and `u` (N controls).
    pub fn objective(
        &self,
        psi: &[Vector2<f64>],
        u: &[Vector2<f64>],
        psi_ref: &Vector2<f64>,
        u_ref: &Vector2<f64>,
    ) -> f64 {
        let stages: f64 = psi
            .iter()
            .zip(u)
            .map(|(p, v)| {
                0.5 * self.flux * (p - psi_ref).norm_squared()
                    + 0.5 * self.voltage * (v - u_ref).norm_squared()
            })
            .sum();
        let terminal = psi.get(u.len()).map_or(0.0, |p| {
            let e = p - psi_ref;
            0.5 * e.dot(&(self.terminal * e))
        });
        stages + terminal
    }
}

/// `h(u) = u'u`, the left-hand side of the disk constraint `h(u) <= (u_dc/sqrt3)^2`.
pub fn disk_value(u_dq_v: &Vector2<f64>) -> f64 {
    u_dq_v.norm_squared()
}

/// `grad h(u) = 2u`: the disk's row in the QP, `h(u_bar) + grad h(u_bar)' du <= rho^2`.
pub fn disk_gradient(u_dq_v: &Vector2<f64>) -> Vector2<f64> {
    u_dq_v * 2.0
}

/// The disk's contribution `mu * hess h = 2 mu` (times I) to the Hessian of the Lagrangian,
/// added to the Gauss-Newton Hessian of the stage (SCQP). `mu >= 0` is the disk's
/// multiplier from the previous QP; negative values are clipped to 0.
pub fn disk_curvature(mu: f64) -> f64 {
    2.0 * mu.max(0.0)
}

/// Right-hand side of the linearised disk for the increment `du`: `rho^2 - h(u_bar)`.
pub fn disk_offset(u_bar_dq_v: &Vector2<f64>, radius_v: f64) -> f64 {
    radius_v * radius_v - disk_value(u_bar_dq_v)
}
