//! The flux-linkage map psi = Psi(i) in the rotor (d,q) frame (the algebraic equation of
//! eq. 3), its Jacobian (the differential inductances), torque by eq. 2, the reduced
//! inductances of the PI baseline and the guarded inverse i = Psi^-1(psi)
//! ([`current_from_flux`], Newton; [`FluxModel::inverse_with_jacobian`] and
//! [`FluxModel::inverse`], which a map may override with a closed form, as the bilinear
//! FEM map does).
//!
//! Implemented by the FEM table ([`crate::fem`]) and the grey-box model
//! ([`crate::greybox`]). All evaluations are allocation-free and deterministic.

use nalgebra::{Matrix2, Vector2};

/// A flux-linkage map psi(i) in the rotor (d,q) frame.
///
/// Currents in A, fluxes in Wb, Jacobian entries in H:
/// `jacobian[(r, c)] = d psi_r / d i_c` with index 0 = d, 1 = q, so
/// `[(0,0)] = L_dd`, `[(0,1)] = L_dq`, `[(1,0)] = L_qd`, `[(1,1)] = L_qq`.
pub trait FluxModel {
    /// psi(i) in Wb for the dq current `i_dq_a`.
    fn psi_dq_wb(&self, i_dq_a: &Vector2<f64>) -> Vector2<f64>;

    /// psi(i) and its Jacobian d psi / d i (H) in one evaluation.
    fn psi_and_jacobian(&self, i_dq_a: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>);

    /// The inverse `i = Psi^-1(psi_target_wb)` in `bounds` with the Jacobian at the
    /// returned current (zeros for [`FluxInverse::InvalidInput`]), under the contract of
    /// [`current_from_flux`] (same result variants and their meaning; `Converged` means
    /// the residual meets `settings.tolerance_wb`). The default is the guarded Newton
    /// inverse [`current_and_jacobian_from_flux`]; a map with a closed-form inverse
    /// overrides it (the bilinear [`crate::fem::FemFluxMap`]), so the iteration counts and
    /// the last bits may differ from [`current_from_flux`].
    fn inverse_with_jacobian(
        &self,
        psi_target_wb: &Vector2<f64>,
        i_guess_a: &Vector2<f64>,
        bounds: &CurrentBox,
        settings: &InverseSettings,
    ) -> (FluxInverse, Matrix2<f64>) {
        current_and_jacobian_from_flux(self, psi_target_wb, i_guess_a, bounds, settings)
    }

    /// The inverse of [`FluxModel::inverse_with_jacobian`] without the Jacobian: the same
    /// result, bit for bit (for callers that only need the current, e.g. the plant's flux
    /// integration, eq. 3). The default calls [`FluxModel::inverse_with_jacobian`]; a map
    /// with a closed-form inverse overrides it to skip the Jacobian's arithmetic.
    #[inline]
    fn inverse(
        &self,
        psi_target_wb: &Vector2<f64>,
        i_guess_a: &Vector2<f64>,
        bounds: &CurrentBox,
        settings: &InverseSettings,
    ) -> FluxInverse {
        self.inverse_with_jacobian(psi_target_wb, i_guess_a, bounds, settings)
            .0
    }
}

/// Electromagnetic torque in N*m by eq. 2: m = 3/2 n_p i' J psi with J = [0 -1; 1 0],
/// i.e. 3/2 n_p (psi_d i_q - psi_q i_d).
#[inline]
pub fn torque_nm(pole_pairs: f64, i_dq_a: &Vector2<f64>, psi_dq_wb: &Vector2<f64>) -> f64 {
    1.5 * pole_pairs * (psi_dq_wb.x * i_dq_a.y - psi_dq_wb.y * i_dq_a.x)
}

/// Gradient of the torque of eq. 2 with respect to the current, in N*m/A, from psi(i) and
/// its Jacobian at `i_dq_a`:
/// dm/di_d = 3/2 n_p (L_dd i_q - L_qd i_d - psi_q), dm/di_q = 3/2 n_p (psi_d + L_dq i_q - L_qq i_d).
pub fn torque_gradient_nm_per_a(
    pole_pairs: f64,
    i_dq_a: &Vector2<f64>,
    psi_dq_wb: &Vector2<f64>,
    jacobian_h: &Matrix2<f64>,
) -> Vector2<f64> {
    let c = 1.5 * pole_pairs;
    let (i_d, i_q) = (i_dq_a.x, i_dq_a.y);
    Vector2::new(
        c * (jacobian_h[(0, 0)] * i_q - jacobian_h[(1, 0)] * i_d - psi_dq_wb.y),
        c * (psi_dq_wb.x + jacobian_h[(0, 1)] * i_q - jacobian_h[(1, 1)] * i_d),
    )
}

/// The reduced ("decoupled") inductances that schedule the PI baseline
/// (authors-simulation §2.1): `L_dy = L_dd - L_dq L_qd / L_qq`, `L_qy = L_qq - L_dq L_qd / L_dd`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReducedInductances {
    /// L_dy in H.
    pub l_dy_h: f64,
    /// L_qy in H.
    pub l_qy_h: f64,
}

/// L_dy and L_qy from any flux model's Jacobian (see [`FluxModel`] for the layout).
///
/// `None` when L_dd or L_qq is zero or when the result is not finite (e.g. the clamped
/// region of [`crate::fem::Interpolation::Bilinear`], where the own-axis inductance is 0).
pub fn reduced_inductances(jacobian_h: &Matrix2<f64>) -> Option<ReducedInductances> {
    let (l_dd, l_dq, l_qd, l_qq) = (
        jacobian_h[(0, 0)],
        jacobian_h[(0, 1)],
        jacobian_h[(1, 0)],
        jacobian_h[(1, 1)],
    );
    if l_dd == 0.0 || l_qq == 0.0 {
        return None;
    }
    let reduced = ReducedInductances {
        l_dy_h: l_dd - l_dq * l_qd / l_qq,
        l_qy_h: l_qq - l_dq * l_qd / l_dd,
    };
    (reduced.l_dy_h.is_finite() && reduced.l_qy_h.is_finite()).then_some(reduced)
}

/// The box of currents the inverse searches, in A (for the FEM map: the table range).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurrentBox {
    /// Lower corner (i_d, i_q) in A.
    pub min_dq_a: Vector2<f64>,
    /// Upper corner (i_d, i_q) in A.
    pub max_dq_a: Vector2<f64>,
}

impl CurrentBox {
    /// Whether both corners are finite and `min <= max` on both axes.
    pub fn is_valid(&self) -> bool {
        (0..2).all(|k| {
            self.min_dq_a[k].is_finite()
                && self.max_dq_a[k].is_finite()
                && self.min_dq_a[k] <= self.max_dq_a[k]
        })
    }

    /// Whether `i_dq_a` lies in the box (boundary included).
    #[inline]
    pub fn contains(&self, i_dq_a: &Vector2<f64>) -> bool {
        self.min_dq_a.x <= i_dq_a.x
            && i_dq_a.x <= self.max_dq_a.x
            && self.min_dq_a.y <= i_dq_a.y
            && i_dq_a.y <= self.max_dq_a.y
    }

    /// The point of the box nearest to `i_dq_a` (component-wise clamp).
    #[inline]
    pub fn clamp(&self, i_dq_a: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(
            i_dq_a.x.clamp(self.min_dq_a.x, self.max_dq_a.x),
            i_dq_a.y.clamp(self.min_dq_a.y, self.max_dq_a.y),
        )
    }
}

/// Settings of [`current_from_flux`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InverseSettings {
    /// Converged when `|psi(i) - psi_target|_inf <= tolerance_wb`.
    pub tolerance_wb: f64,
    /// Newton iterations at most (each costs one `psi_and_jacobian` plus the line search).
    pub max_iterations: u32,
    /// Largest change of either current component in one step, in A.
    pub max_step_a: f64,
}

impl Default for InverseSettings {
    /// 1e-13 Wb (a few hundred ulps of the 1 Wb flux scale: the round trip psi(i) -> i
    /// of the FEM maps is then better than 1e-10 A), 50 iterations, 10 A steps.
    fn default() -> Self {
        Self {
            tolerance_wb: 1e-13,
            max_iterations: 50,
            max_step_a: 10.0,
        }
    }
}

/// Result of [`current_from_flux`]. Only `Converged` is a solution of psi(i) = psi_target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FluxInverse {
    /// `|psi(i_dq_a) - psi_target|_inf <= tolerance_wb`, `i_dq_a` inside the box.
    Converged {
        /// The current in A.
        i_dq_a: Vector2<f64>,
        /// Newton iterations used.
        iterations: u32,
        /// Final residual `|psi(i) - psi_target|_inf` in Wb.
        residual_wb: f64,
    },
    /// The target lies outside psi(box): the search stopped at a point on the box boundary
    /// that is stationary for `|psi(i) - psi_target|^2` over the box (the boundary pushes
    /// back along every direction that would reduce the residual). `i_dq_a` is that point,
    /// the nearest in flux, not a solution.
    Unreachable {
        /// The stationary boundary point in A.
        i_dq_a: Vector2<f64>,
        /// The residual left there in Wb (above the tolerance).
        residual_wb: f64,
    },
    /// Neither: the iteration cap was hit, or the line search could not reduce the residual
    /// away from the box boundary (e.g. a tolerance below the rounding floor). `i_dq_a`
    /// is the best iterate.
    NotConverged {
        /// The best iterate in A.
        i_dq_a: Vector2<f64>,
        /// Iterations used.
        iterations: u32,
        /// Its residual in Wb.
        residual_wb: f64,
    },
    /// The target, the initial guess, the box or the settings are not finite/valid, or the
    /// model returned a non-finite value at the initial point.
    InvalidInput,
}

impl FluxInverse {
    /// The current if converged, `None` otherwise.
    pub fn converged(&self) -> Option<Vector2<f64>> {
        match self {
            Self::Converged { i_dq_a, .. } => Some(*i_dq_a),
            _ => None,
        }
    }
}

/// Backtracking halvings per iteration before the line search gives up.
const MAX_HALVINGS: u32 = 40;
/// Armijo constant: accepted steps reduce `|r|^2` by this fraction of the predicted decrease.
const ARMIJO: f64 = 1e-4;
/// A held boundary point is stationary when the free component of `J' r` is at most this
/// fraction of `|J_free| |r|` (the residual is orthogonal to the free direction to ~1e-9 rad).
const STATIONARITY: f64 = 1e-9;

/// Guarded inverse of the flux map: the current `i` in `bounds` with
/// `psi(i) = psi_target_wb` (the algebraic equation of eq. 3 solved for i).
///
/// Projected Newton on `r(i) = psi(i) - psi_target` starting from `bounds.clamp(i_guess_a)`
/// (pass the previous solution): a full Newton step when no bound is active; when the
/// iterate sits on a bound and the gradient `J' r` of `|r|^2 / 2` points out of the box
/// there, that component is held and the other takes the 1-D Gauss-Newton step. Steps are
/// limited to `max_step_a` per component, projected onto the box and backtracked (halved)
/// until `|r|^2` decreases by the Armijo fraction. The result says which way it ended (see
/// [`FluxInverse`]); a boundary point is never reported as converged unless the residual
/// there meets the tolerance.
///
/// Allocation-free and panic-free; deterministic. Cost: at most
/// `max_iterations * MAX_HALVINGS + 1` model evaluations; on the FEM maps (tests in
/// `tests/flux_inverse.rs`) at most 3 iterations from the previous solution of a nearby
/// target, at most 16 from a cold start at zero or at the opposite table corner.
pub fn current_from_flux<M: FluxModel + ?Sized>(
    model: &M,
    psi_target_wb: &Vector2<f64>,
    i_guess_a: &Vector2<f64>,
    bounds: &CurrentBox,
    settings: &InverseSettings,
) -> FluxInverse {
    current_and_jacobian_from_flux(model, psi_target_wb, i_guess_a, bounds, settings).0
}

/// [`current_from_flux`] with the Jacobian of the model at the returned current (the last
/// evaluation of the iteration, no extra cost; zeros for [`FluxInverse::InvalidInput`]).
pub fn current_and_jacobian_from_flux<M: FluxModel + ?Sized>(
    model: &M,
    psi_target_wb: &Vector2<f64>,
    i_guess_a: &Vector2<f64>,
    bounds: &CurrentBox,
    settings: &InverseSettings,
) -> (FluxInverse, Matrix2<f64>) {
    let settings_valid = settings.tolerance_wb.is_finite()
        && settings.tolerance_wb >= 0.0
        && settings.max_step_a.is_finite()
        && settings.max_step_a > 0.0;
    if !finite(psi_target_wb) || !finite(i_guess_a) || !bounds.is_valid() || !settings_valid {
        return (FluxInverse::InvalidInput, Matrix2::zeros());
    }
    let mut i = bounds.clamp(i_guess_a);
    let (psi, mut jac) = model.psi_and_jacobian(&i);
    let mut r = psi - psi_target_wb;
    if !finite(&r) || !jac.iter().all(|v| v.is_finite()) {
        return (FluxInverse::InvalidInput, Matrix2::zeros());
    }
    let mut r2 = r.norm_squared();
    for iteration in 0..settings.max_iterations {
        let residual_wb = r.amax();
        if residual_wb <= settings.tolerance_wb {
            return (
                FluxInverse::Converged {
                    i_dq_a: i,
                    iterations: iteration,
                    residual_wb,
                },
                jac,
            );
        }
        let gradient = jac.transpose() * r;
        let held = [0, 1].map(|k| {
            (i[k] <= bounds.min_dq_a[k] && gradient[k] > 0.0)
                || (i[k] >= bounds.max_dq_a[k] && gradient[k] < 0.0)
        });
        if boundary_stationary(&jac, &r, &gradient, held) {
            return (
                FluxInverse::Unreachable {
                    i_dq_a: i,
                    residual_wb,
                },
                jac,
            );
        }
        let Some(step) = search_direction(&jac, &r, &gradient, held) else {
            return (
                FluxInverse::Unreachable {
                    i_dq_a: i,
                    residual_wb,
                },
                jac,
            );
        };
        let scale = (settings.max_step_a / step.amax()).min(1.0);
        let step = step * scale;
        let slope = 2.0 * gradient.dot(&step);
        match line_search(model, psi_target_wb, bounds, &i, &step, r2, slope) {
            Some((i_next, r_next, jac_next)) => {
                i = i_next;
                r = r_next;
                jac = jac_next;
                r2 = r.norm_squared();
            }
            None if held[0] || held[1] => {
                return (
                    FluxInverse::Unreachable {
                        i_dq_a: i,
                        residual_wb,
                    },
                    jac,
                );
            }
            None => {
                return (
                    FluxInverse::NotConverged {
                        i_dq_a: i,
                        iterations: iteration + 1,
                        residual_wb,
                    },
                    jac,
                );
            }
        }
    }
    let residual_wb = r.amax();
    let result = if residual_wb <= settings.tolerance_wb {
        FluxInverse::Converged {
            i_dq_a: i,
            iterations: settings.max_iterations,
            residual_wb,
        }
    } else {
        FluxInverse::NotConverged {
            i_dq_a: i,
            iterations: settings.max_iterations,
            residual_wb,
        }
    };
    (result, jac)
}

fn finite(v: &Vector2<f64>) -> bool {
    v.x.is_finite() && v.y.is_finite()
}

/// Whether a boundary point with a held component is a stationary point of `|r|^2` over
/// the box: both held, or the free component of the gradient negligible.
fn boundary_stationary(
    jac: &Matrix2<f64>,
    r: &Vector2<f64>,
    gradient: &Vector2<f64>,
    held: [bool; 2],
) -> bool {
    match held {
        [false, false] => false,
        [true, true] => true,
        [held_d, _] => {
            let free = if held_d { 1 } else { 0 };
            gradient[free].abs() <= STATIONARITY * jac.column(free).norm() * r.norm()
        }
    }
}

/// The step for one iteration; `None` when no descent direction is left (both components
/// held, or the free column's Gauss-Newton step is zero).
fn search_direction(
    jac: &Matrix2<f64>,
    r: &Vector2<f64>,
    gradient: &Vector2<f64>,
    held: [bool; 2],
) -> Option<Vector2<f64>> {
    match held {
        [false, false] => {
            let det = jac.determinant();
            let newton = if det != 0.0 && det.is_finite() {
                // J^-1 r by the explicit 2x2 inverse.
                Vector2::new(
                    jac[(1, 1)] * r.x - jac[(0, 1)] * r.y,
                    jac[(0, 0)] * r.y - jac[(1, 0)] * r.x,
                ) / -det
            } else {
                Vector2::zeros()
            };
            // A singular or non-descending Newton step falls back to steepest descent
            // scaled by the Gauss-Newton curvature along it.
            if finite(&newton) && newton.dot(gradient) < 0.0 {
                Some(newton)
            } else {
                let curvature = (jac * gradient).norm_squared();
                let g2 = gradient.norm_squared();
                (curvature > 0.0 && g2 > 0.0).then(|| -gradient * (g2 / curvature))
            }
        }
        [true, true] => None,
        [held_d, _] => {
            let free = if held_d { 1 } else { 0 };
            let column = jac.column(free);
            let curvature = column.norm_squared();
            let g = gradient[free];
            if curvature > 0.0 && g != 0.0 {
                let mut step = Vector2::zeros();
                step[free] = -g / curvature;
                Some(step)
            } else {
                None
            }
        }
    }
}

/// Backtracking along `step` from `i`, projected onto the box: the first trial with
/// `|r|^2 <= |r0|^2 + ARMIJO * alpha * slope` (`slope`: the derivative of `|r|^2` along
/// `step`, negative) and finite values, with its residual and Jacobian.
fn line_search<M: FluxModel + ?Sized>(
    model: &M,
    psi_target_wb: &Vector2<f64>,
    bounds: &CurrentBox,
    i: &Vector2<f64>,
    step: &Vector2<f64>,
    r2: f64,
    slope: f64,
) -> Option<(Vector2<f64>, Vector2<f64>, Matrix2<f64>)> {
    let mut alpha = 1.0;
    for _ in 0..MAX_HALVINGS {
        let trial = bounds.clamp(&(i + step * alpha));
        if trial == *i {
            return None;
        }
        let (psi, jac) = model.psi_and_jacobian(&trial);
        let r = psi - psi_target_wb;
        let r2_trial = r.norm_squared();
        if r2_trial.is_finite()
            && jac.iter().all(|v| v.is_finite())
            && r2_trial <= r2 + ARMIJO * alpha * slope
        {
            return Some((trial, r, jac));
        }
        alpha *= 0.5;
    }
    None
}
