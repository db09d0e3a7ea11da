//! The grey-box flux-linkage model of eqs. 4-8 and its least-squares fit (eq. 9).
//!
//! # Model
//!
//! Both flux components have the same structure, an arctangent in the component's own
//! current scaled by a Gaussian in the other axis' current, plus a linear term (eqs. 4-6):
//!
//! ```text
//! Psi_d(i_d, i_q) = c0_d / sqrt(2 pi sigma_d^2) * exp(-1/2 (i_q / sigma_d)^2) * atan(c1_d i_d) + c2_d i_d
//! Psi_q(i_d, i_q) = c0_q / sqrt(2 pi sigma_q^2) * exp(-1/2 (i_d / sigma_q)^2) * atan(c1_q i_q) + c2_q i_q
//! ```
//!
//! **Parameter convention.** The paper is inconsistent: eq. 4 writes `sigma_q` in `Psi_d`
//! while eq. 7 puts `sigma_d` into `theta_d`. Here `theta_x = (c0, c1, c2, sigma)` holds
//! *everything* that enters `Psi_x` (eqs. 7-8 win), so `sigma` of `theta_d` is the width of
//! the Gaussian in `i_q` (the *other* axis' current) and `sigma` of `theta_q` is the width
//! of the Gaussian in `i_d`. The two axes are then fitted independently (eq. 9).
//!
//! Units (checked in the doc of [`GreyBoxFlux`]): `c0` in Wb*A, `c1` in 1/A, `c2` in H
//! (Wb/A), `sigma` in A.
//!
//! # Monotonicity and uniqueness of the current
//!
//! With `f(x, y) = c0 g(y) atan(c1 x) + c2 x`, `g(y) = exp(-y^2 / (2 sigma^2)) / sqrt(2 pi sigma^2)`,
//! the derivative in the own current is
//!
//! ```text
//! df/dx = c0 c1 g(y) / (1 + (c1 x)^2) + c2 .
//! ```
//!
//! `g > 0` everywhere, so if `c0 c1 >= 0` and `c2 >= 0`, and not both `c0 c1` and `c2`
//! are zero, `df/dx` is a sum of non-negative terms of which one is strictly positive:
//! `L_dd > 0` and `L_qq > 0` on all of R^2, not only on the table.
//! [`GreyBoxFlux::check_monotone_signs`] checks exactly these sign conditions and the fit
//! ([`fit`]) imposes them as bounds.
//!
//! The off-diagonal entries `df/dy = -c0 g(y) atan(c1 x) y / sigma^2` (see [`axis_eval`])
//! have the sign of `-y atan(c1 x)`, so `L_dq L_qd >= 0` and `det J = L_dd L_qq - L_dq L_qd`
//! is not positive by construction: it is checked on a fine grid
//! ([`GreyBoxFlux::check_p_matrix`]).
//! If `L_dd > 0`, `L_qq > 0` and `det J > 0` on a rectangle, the Jacobian is a P-matrix
//! there and by the Gale-Nikaido theorem `Psi` is injective on the rectangle, so the
//! algebraic equation `psi = Psi(i)` of eq. 3 has at most one solution in it.

pub mod file;
pub mod fit;

use nalgebra::{Matrix2, Vector2};
use num_dual::DualNum;

use crate::FluxModel;

pub use file::{GreyBoxFile, GreyBoxFileError};
pub use fit::{AxisFit, AxisSample, FitError, FitOptions, GreyBoxFit, fit_axis, fit_fem};

/// `1 / (2 pi)`.
const FRAC_1_2PI: f64 = 0.5 * std::f64::consts::FRAC_1_PI;

/// Index of `c0` (Wb*A) in a parameter vector `theta = (c0, c1, c2, sigma)`.
pub const C0: usize = 0;
/// Index of `c1` (1/A).
pub const C1: usize = 1;
/// Index of `c2` (H).
pub const C2: usize = 2;
/// Index of `sigma` (A), the Gaussian width in the other axis' current.
pub const SIGMA: usize = 3;

/// The grey-box flux map of eqs. 4-8.
///
/// `theta_d = (c0_d, c1_d, c2_d, sigma_d)` parametrises `Psi_d` and `theta_q` parametrises
/// `Psi_q`; `sigma_d` is the Gaussian width in `i_q`, `sigma_q` the one in `i_d` (see the
/// module doc for why). Units: `atan(c1 i)` is dimensionless, so `c1` is in 1/A;
/// `c2 i` is a flux, so `c2` is in Wb/A = H; `c0 / sqrt(2 pi sigma^2)` is a flux and
/// `sigma` a current, so `c0` is in Wb*A.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GreyBoxFlux {
    /// `(c0_d, c1_d, c2_d, sigma_d)` of eq. 7, units (Wb*A, 1/A, H, A).
    pub theta_d: [f64; 4],
    /// `(c0_q, c1_q, c2_q, sigma_q)` of eq. 8, units (Wb*A, 1/A, H, A).
    pub theta_q: [f64; 4],
}

/// Value and current derivatives of one flux component (eq. 4 or 5) at one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisEval {
    /// The flux component in Wb.
    pub psi_wb: f64,
    /// Derivative w.r.t. the component's own current (`L_dd` or `L_qq`), H.
    pub d_own_h: f64,
    /// Derivative w.r.t. the other axis' current (`L_dq` or `L_qd`), H.
    pub d_other_h: f64,
}

/// One flux component `f(x, y) = c0 g(y) atan(c1 x) + c2 x` (eq. 4 with `x = i_d`,
/// `y = i_q`, or eq. 5 with `x = i_q`, `y = i_d`), with its hand-derived current
/// derivatives:
///
/// ```text
/// df/dx = c0 g(y) c1 / (1 + (c1 x)^2) + c2
/// df/dy = -c0 g(y) atan(c1 x) y / sigma^2
/// ```
///
/// Allocation-free, no branches; for the real-time path.
#[inline]
pub fn axis_eval(theta: &[f64; 4], i_own_a: f64, i_other_a: f64) -> AxisEval {
    let [c0, c1, c2, sigma] = *theta;
    let inv_sigma2 = 1.0 / (sigma * sigma);
    let g = (FRAC_1_2PI * inv_sigma2).sqrt() * (-0.5 * i_other_a * i_other_a * inv_sigma2).exp();
    let gauss_wb = c0 * g;
    let u = c1 * i_own_a;
    let atan_u = u.atan();
    AxisEval {
        psi_wb: gauss_wb * atan_u + c2 * i_own_a,
        d_own_h: gauss_wb * c1 / (1.0 + u * u) + c2,
        d_other_h: -gauss_wb * atan_u * i_other_a * inv_sigma2,
    }
}

/// One flux component and its gradient w.r.t. the parameters `(c0, c1, c2, sigma)`, for the
/// least-squares fit (eq. 9):
///
/// ```text
/// df/dc0    = g(y) atan(c1 x)
/// df/dc1    = c0 g(y) x / (1 + (c1 x)^2)
/// df/dc2    = x
/// df/dsigma = c0 g(y) atan(c1 x) (y^2 / sigma^2 - 1) / sigma
/// ```
#[inline]
pub fn axis_eval_param_gradient(theta: &[f64; 4], i_own_a: f64, i_other_a: f64) -> (f64, [f64; 4]) {
    let [c0, c1, c2, sigma] = *theta;
    let inv_sigma2 = 1.0 / (sigma * sigma);
    let g = (FRAC_1_2PI * inv_sigma2).sqrt() * (-0.5 * i_other_a * i_other_a * inv_sigma2).exp();
    let u = c1 * i_own_a;
    let atan_u = u.atan();
    // Same operation order as `axis_eval`, so the value is bit-identical.
    let gauss_atan = (c0 * g) * atan_u;
    let psi = gauss_atan + c2 * i_own_a;
    let gradient = [
        g * atan_u,
        c0 * g * i_own_a / (1.0 + u * u),
        i_own_a,
        gauss_atan * (i_other_a * i_other_a * inv_sigma2 - 1.0) / sigma,
    ];
    (psi, gradient)
}

/// One flux component (eq. 4 or 5), generic over the scalar type so that dual numbers give
/// exact derivatives w.r.t. currents and/or parameters. Same formula as [`axis_eval`].
pub fn axis_flux<T: DualNum<Primitive = f64>>(theta: &[T; 4], i_own_a: T, i_other_a: T) -> T {
    let [c0, c1, c2, sigma] = theta.clone();
    let sigma2 = sigma.clone() * sigma;
    let z2 = i_other_a.clone() * i_other_a / sigma2.clone();
    let gauss = c0 / (sigma2 * (2.0 * std::f64::consts::PI)).sqrt() * (z2 * -0.5).exp();
    gauss * (c1 * i_own_a.clone()).atan() + c2 * i_own_a
}

/// Result of the grid check [`GreyBoxFlux::check_p_matrix`]: the minima of the three
/// P-matrix quantities over the grid and where they occur.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PMatrixReport {
    /// Half-width of the checked square `[-i_max, i_max]^2`, A.
    pub i_max_a: f64,
    /// Grid points per axis.
    pub points_per_axis: usize,
    /// Minimum of `L_dd` over the grid, H, and the current where it occurs.
    pub min_l_dd_h: (f64, Vector2<f64>),
    /// Minimum of `L_qq` over the grid, H, and the current where it occurs.
    pub min_l_qq_h: (f64, Vector2<f64>),
    /// Minimum of `det(d psi / d i)` over the grid, H^2, and the current where it occurs.
    pub min_det_h2: (f64, Vector2<f64>),
}

impl PMatrixReport {
    /// `true` when all three minima are strictly positive (and not NaN).
    pub fn is_p_matrix(&self) -> bool {
        self.min_l_dd_h.0 > 0.0 && self.min_l_qq_h.0 > 0.0 && self.min_det_h2.0 > 0.0
    }
}

impl GreyBoxFlux {
    /// Evaluates `Psi_d` and `Psi_q` generically over the scalar type (dual numbers give
    /// exact Jacobians, see [`axis_flux`]). Returns `[psi_d, psi_q]` in Wb.
    pub fn psi_dq_generic<T: DualNum<Primitive = f64>>(&self, i_d_a: T, i_q_a: T) -> [T; 2] {
        let theta_d = self.theta_d.map(T::from);
        let theta_q = self.theta_q.map(T::from);
        [
            axis_flux(&theta_d, i_d_a.clone(), i_q_a.clone()),
            axis_flux(&theta_q, i_q_a, i_d_a),
        ]
    }

    /// Checks the sign conditions `sigma > 0`, `c0 c1 >= 0`, `c2 >= 0`, `c0 c1 + c2 > 0` of
    /// both axes, under which both components are strictly monotone in their own current
    /// on all of R^2 (module doc). Returns the first violated condition, e.g.
    /// `"theta_d: c2 >= 0"`.
    pub fn check_monotone_signs(&self) -> Result<(), &'static str> {
        for (theta, names) in [
            (
                &self.theta_d,
                [
                    "theta_d: sigma > 0",
                    "theta_d: c0*c1 >= 0",
                    "theta_d: c2 >= 0",
                    "theta_d: c0*c1 + c2 > 0",
                ],
            ),
            (
                &self.theta_q,
                [
                    "theta_q: sigma > 0",
                    "theta_q: c0*c1 >= 0",
                    "theta_q: c2 >= 0",
                    "theta_q: c0*c1 + c2 > 0",
                ],
            ),
        ] {
            let c0c1 = theta[C0] * theta[C1];
            let checks = [
                theta[SIGMA] > 0.0,
                c0c1 >= 0.0,
                theta[C2] >= 0.0,
                c0c1 + theta[C2] > 0.0,
            ];
            if let Some(index) = checks.iter().position(|ok| !ok) {
                return Err(names[index]);
            }
        }
        Ok(())
    }

    /// Evaluates `L_dd`, `L_qq` and `det(d psi / d i)` on a `points_per_axis` x
    /// `points_per_axis` grid over `[-i_max_a, i_max_a]^2` and returns their minima. Where
    /// all three are positive the Jacobian is a P-matrix and the map is injective on the
    /// square (Gale-Nikaido, module doc). `points_per_axis` is clamped to at least 2.
    pub fn check_p_matrix(&self, i_max_a: f64, points_per_axis: usize) -> PMatrixReport {
        let n = points_per_axis.max(2);
        let step = 2.0 * i_max_a / (n - 1) as f64;
        let origin = Vector2::zeros();
        let mut report = PMatrixReport {
            i_max_a,
            points_per_axis: n,
            min_l_dd_h: (f64::INFINITY, origin),
            min_l_qq_h: (f64::INFINITY, origin),
            min_det_h2: (f64::INFINITY, origin),
        };
        for k in 0..n {
            for j in 0..n {
                let i_dq_a = Vector2::new(-i_max_a + step * j as f64, -i_max_a + step * k as f64);
                let (_, l) = self.psi_and_jacobian(&i_dq_a);
                for (value, slot) in [
                    (l[(0, 0)], &mut report.min_l_dd_h),
                    (l[(1, 1)], &mut report.min_l_qq_h),
                    (l.determinant(), &mut report.min_det_h2),
                ] {
                    // A NaN is recorded (and kept), so it can never pass the check.
                    if value.is_nan() || value < slot.0 {
                        *slot = (value, i_dq_a);
                    }
                }
            }
        }
        report
    }
}

impl FluxModel for GreyBoxFlux {
    /// Eqs. 4-5 at `i_dq_a`.
    #[inline]
    fn psi_dq_wb(&self, i_dq_a: &Vector2<f64>) -> Vector2<f64> {
        let d = axis_eval(&self.theta_d, i_dq_a.x, i_dq_a.y);
        let q = axis_eval(&self.theta_q, i_dq_a.y, i_dq_a.x);
        Vector2::new(d.psi_wb, q.psi_wb)
    }

    /// Eqs. 4-5 and the hand-derived Jacobian of [`axis_eval`]; allocation-free.
    #[inline]
    fn psi_and_jacobian(&self, i_dq_a: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let d = axis_eval(&self.theta_d, i_dq_a.x, i_dq_a.y);
        let q = axis_eval(&self.theta_q, i_dq_a.y, i_dq_a.x);
        (
            Vector2::new(d.psi_wb, q.psi_wb),
            Matrix2::new(d.d_own_h, d.d_other_h, q.d_other_h, q.d_own_h),
        )
    }
}

#[cfg(test)]
mod tests;
