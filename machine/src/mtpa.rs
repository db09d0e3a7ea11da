//! Maximum torque per ampere (MTPA) on a flux map: for a torque m*, the current of least
//! magnitude with m(i) = m* (torque by eq. 2), and a table of such points for the
//! controller's references (paper §II-E, Fig. 4; the authors' `rsm_za.MTPA` LUT).
//!
//! Method: the constraint is solved exactly along each ray: for a current angle theta,
//! r(theta) is the smallest r > 0 with m(r (cos theta, sin theta)) = m* (marching then
//! bracketed Newton). |i| = r(theta) is then minimised over theta: a scan of the quadrant
//! brackets the minimum, and the first-order optimality (KKT) condition of
//! min |i|^2 s.t. m(i) = m*, "i parallel to grad m", i.e.
//! `G(theta) = i_d dm/di_q - i_q dm/di_d = 0` on the contour (equivalently
//! dr/dtheta = 0), is solved for theta by Brent's method to machine precision. Only
//! first derivatives are needed, so the model must be C1 (use
//! [`crate::fem::Interpolation::Hermite`]); a non-stationary result is an error.
//!
//! Branch: the MTPA points are taken with `i_d >= 0` (the high-inductance d axis
//! magnetised positively): positive torque in the quadrant `i_q > 0`, negative torque in
//! `i_q < 0`. The FEM data are point-symmetric, psi(-i) = -psi(i), to 8.5 mWb, so the
//! other branch (-i) gives nearly the same torque; a table that switched between the
//! branches would jump.

use nalgebra::Vector2;
use serde::Serialize;

use crate::flux_model::{FluxModel, torque_gradient_nm_per_a, torque_nm};

/// One MTPA operating point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MtpaPoint {
    /// Torque m* in N*m.
    pub torque_nm: f64,
    /// d current in A.
    pub i_d_a: f64,
    /// q current in A.
    pub i_q_a: f64,
    /// psi_d(i) in Wb.
    pub psi_d_wb: f64,
    /// psi_q(i) in Wb.
    pub psi_q_wb: f64,
}

impl MtpaPoint {
    /// The current (i_d, i_q) in A.
    pub fn i_dq_a(&self) -> Vector2<f64> {
        Vector2::new(self.i_d_a, self.i_q_a)
    }

    /// The flux (psi_d, psi_q) in Wb.
    pub fn psi_dq_wb(&self) -> Vector2<f64> {
        Vector2::new(self.psi_d_wb, self.psi_q_wb)
    }
}

/// Why an MTPA point or table could not be computed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum MtpaError {
    /// A table needs at least two points.
    #[error("an MTPA table needs at least 2 points, got {points}")]
    TooFewPoints {
        /// Requested points.
        points: usize,
    },
    /// The torque (or the table's maximum torque) is not finite, or the maximum not positive.
    #[error("invalid torque {torque_nm} N*m")]
    InvalidTorque {
        /// The offending value.
        torque_nm: f64,
    },
    /// The torque is reached by no current of magnitude up to [`MAX_CURRENT_A`] on the
    /// scanned angles.
    #[error("torque {torque_nm} N*m is not reached by any current up to {MAX_CURRENT_A} A")]
    Unreachable {
        /// The torque.
        torque_nm: f64,
    },
    /// The scan found no bracket of a stationary point of |i| along the contour, or the
    /// optimality condition is not met at the result (e.g. a model that is not C1).
    #[error("no stationary point of |i| found on the {torque_nm} N*m contour")]
    NotStationary {
        /// The torque.
        torque_nm: f64,
    },
}

/// Largest current magnitude searched along a ray, in A.
pub const MAX_CURRENT_A: f64 = 120.0;
/// Radial marching step when bracketing the torque contour, in A.
const MARCH_STEP_A: f64 = 0.5;
/// Angles scanned in the open quadrant.
const SCAN_ANGLES: usize = 90;
/// Optimality tolerance at the result: |G| / (|i| |grad m|) (sine of the angle between
/// i and grad m).
const KKT_TOLERANCE: f64 = 1e-8;

/// The MTPA point for `torque_nm` on `model` with `pole_pairs` (see the module doc).
/// Zero torque gives i = 0 (exactly |i| = 0 and m(0) = 0 by eq. 2).
pub fn mtpa_point<M: FluxModel + ?Sized>(
    model: &M,
    pole_pairs: f64,
    torque_nm: f64,
) -> Result<MtpaPoint, MtpaError> {
    if !torque_nm.is_finite() {
        return Err(MtpaError::InvalidTorque { torque_nm });
    }
    if torque_nm == 0.0 {
        return Ok(point(model, 0.0, Vector2::zeros()));
    }
    let contour = Contour {
        model,
        pole_pairs,
        torque_nm,
    };
    // Quadrant I for positive, IV for negative torque (i_d >= 0).
    let sign = torque_nm.signum();
    let angle = |k: usize| sign * std::f64::consts::FRAC_PI_2 * k as f64 / SCAN_ANGLES as f64;
    let mut best: Option<(usize, f64)> = None;
    for k in 1..SCAN_ANGLES {
        if let Some(r) = contour.radius(angle(k))
            && best.is_none_or(|(_, r_best)| r < r_best)
        {
            best = Some((k, r));
        }
    }
    let Some((k_best, _)) = best else {
        return Err(MtpaError::Unreachable { torque_nm });
    };
    let not_stationary = MtpaError::NotStationary { torque_nm };
    if k_best == 1 || k_best == SCAN_ANGLES - 1 {
        return Err(not_stationary);
    }
    let (lo, hi) = (angle(k_best - 1), angle(k_best + 1));
    let theta = brent_root(|theta| contour.optimality(theta), lo, hi).ok_or(not_stationary)?;
    let r = contour.radius(theta).ok_or(not_stationary)?;
    let i = Contour::<M>::current(r, theta);
    let (psi, jac) = model.psi_and_jacobian(&i);
    let grad = torque_gradient_nm_per_a(pole_pairs, &i, &psi, &jac);
    let sine = (i.x * grad.y - i.y * grad.x) / (i.norm() * grad.norm());
    // NaN (a degenerate gradient) fails too.
    if sine.abs().partial_cmp(&KKT_TOLERANCE) != Some(std::cmp::Ordering::Less) {
        return Err(not_stationary);
    }
    Ok(point(model, torque_nm, i))
}

fn point<M: FluxModel + ?Sized>(model: &M, torque_nm: f64, i: Vector2<f64>) -> MtpaPoint {
    let psi = model.psi_dq_wb(&i);
    MtpaPoint {
        torque_nm,
        i_d_a: i.x,
        i_q_a: i.y,
        psi_d_wb: psi.x,
        psi_q_wb: psi.y,
    }
}

/// The torque contour m(i) = m* in polar coordinates.
struct Contour<'a, M: ?Sized> {
    model: &'a M,
    pole_pairs: f64,
    torque_nm: f64,
}

impl<M: FluxModel + ?Sized> Contour<'_, M> {
    fn current(r: f64, theta: f64) -> Vector2<f64> {
        Vector2::new(r * theta.cos(), r * theta.sin())
    }

    /// m(r e(theta)) - m* and its derivative in r.
    fn excess(&self, r: f64, theta: f64) -> (f64, f64) {
        let i = Self::current(r, theta);
        let (psi, jac) = self.model.psi_and_jacobian(&i);
        let grad = torque_gradient_nm_per_a(self.pole_pairs, &i, &psi, &jac);
        (
            torque_nm(self.pole_pairs, &i, &psi) - self.torque_nm,
            grad.x * theta.cos() + grad.y * theta.sin(),
        )
    }

    /// The smallest r in (0, MAX_CURRENT_A] with m = m* on the ray at `theta`.
    fn radius(&self, theta: f64) -> Option<f64> {
        // m(0) = 0, so the excess starts with the sign of -m*.
        let start_sign = -self.torque_nm.signum();
        let mut lo = 0.0;
        let mut hi = MARCH_STEP_A;
        loop {
            let (f, _) = self.excess(hi, theta);
            if !f.is_finite() {
                return None;
            }
            if f * start_sign <= 0.0 {
                break;
            }
            lo = hi;
            hi += MARCH_STEP_A;
            if hi > MAX_CURRENT_A {
                return None;
            }
        }
        Some(self.refine_radius(theta, lo, hi))
    }

    /// Bracketed Newton on the excess in r within `[lo, hi]` (sign change), to full
    /// precision: Newton from the better end, bisection whenever Newton leaves the bracket.
    fn refine_radius(&self, theta: f64, mut lo: f64, mut hi: f64) -> f64 {
        let start_sign = -self.torque_nm.signum();
        let tolerance_nm = 4.0 * f64::EPSILON * self.torque_nm.abs();
        let mut r = hi;
        for _ in 0..100 {
            let (f, df) = self.excess(r, theta);
            if f.abs() <= tolerance_nm {
                return r;
            }
            if f * start_sign > 0.0 {
                lo = r;
            } else {
                hi = r;
            }
            let newton = r - f / df;
            r = if newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if hi - lo <= 2.0 * f64::EPSILON * hi {
                return r;
            }
        }
        r
    }

    /// The optimality function G(theta) = i_d dm/di_q - i_q dm/di_d on the contour
    /// (zero where i is parallel to grad m); NaN where the ray misses the contour.
    fn optimality(&self, theta: f64) -> f64 {
        let Some(r) = self.radius(theta) else {
            return f64::NAN;
        };
        let i = Self::current(r, theta);
        let (psi, jac) = self.model.psi_and_jacobian(&i);
        let grad = torque_gradient_nm_per_a(self.pole_pairs, &i, &psi, &jac);
        i.x * grad.y - i.y * grad.x
    }
}

/// Brent's root finder (inverse quadratic interpolation, secant, bisection) for `f` on
/// `[a, b]` with a sign change, to the resolution of f64; `None` without a sign change
/// or with a non-finite value.
fn brent_root(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> Option<f64> {
    let (mut fa, mut fb) = (f(a), f(b));
    if !(fa.is_finite() && fb.is_finite()) || fa * fb > 0.0 {
        return None;
    }
    let (mut c, mut fc) = (a, fa);
    let mut d = b - a;
    let mut e = d;
    for _ in 0..200 {
        if fb * fc > 0.0 {
            (c, fc) = (a, fa);
            d = b - a;
            e = d;
        }
        if fc.abs() < fb.abs() {
            (a, fa) = (b, fb);
            (b, fb) = (c, fc);
            (c, fc) = (a, fa);
        }
        let tolerance = 2.0 * f64::EPSILON * b.abs() + 1e-300;
        let m = 0.5 * (c - b);
        if m.abs() <= tolerance || fb == 0.0 {
            return Some(b);
        }
        if e.abs() >= tolerance && fa.abs() > fb.abs() {
            let s = fb / fa;
            let (mut p, mut q) = if a == c {
                (2.0 * m * s, 1.0 - s)
            } else {
                let q = fa / fc;
                let r = fb / fc;
                (
                    s * (2.0 * m * q * (q - r) - (b - a) * (r - 1.0)),
                    (q - 1.0) * (r - 1.0) * (s - 1.0),
                )
            };
            if p > 0.0 {
                q = -q;
            } else {
                p = -p;
            }
            if 2.0 * p < (3.0 * m * q - (tolerance * q).abs()).min((e * q).abs()) {
                e = d;
                d = p / q;
            } else {
                d = m;
                e = m;
            }
        } else {
            d = m;
            e = m;
        }
        (a, fa) = (b, fb);
        b += if d.abs() > tolerance {
            d
        } else {
            tolerance.copysign(m)
        };
        fb = f(b);
        if !fb.is_finite() {
            return None;
        }
    }
    Some(b)
}

/// MTPA points at evenly spaced torques over `[-max, max]`, interpolated by
/// [`MtpaTable::reference`].
#[derive(Debug, Clone, PartialEq)]
pub struct MtpaTable {
    points: Vec<MtpaPoint>,
    max_torque_nm: f64,
    step_nm: f64,
}

impl MtpaTable {
    /// Default number of points (as the authors' LUT).
    pub const DEFAULT_POINTS: usize = 41;
    /// Default torque range ±72 N*m (the authors' LUT spans ±72.21 N*m).
    pub const DEFAULT_MAX_TORQUE_NM: f64 = 72.0;

    /// The table of `points` MTPA points at m_k = max (2k - (points-1)) / (points-1),
    /// k = 0..points (so ±m_k are exact mirrors and an odd count holds 0 exactly).
    pub fn compute<M: FluxModel + ?Sized>(
        model: &M,
        pole_pairs: f64,
        points: usize,
        max_torque_nm: f64,
    ) -> Result<Self, MtpaError> {
        if points < 2 {
            return Err(MtpaError::TooFewPoints { points });
        }
        if !(max_torque_nm.is_finite() && max_torque_nm > 0.0) {
            return Err(MtpaError::InvalidTorque {
                torque_nm: max_torque_nm,
            });
        }
        let intervals = (points - 1) as f64;
        let points = (0..points)
            .map(|k| {
                let torque = max_torque_nm * (2.0 * k as f64 - intervals) / intervals;
                mtpa_point(model, pole_pairs, torque)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            points,
            max_torque_nm,
            step_nm: 2.0 * max_torque_nm / intervals,
        })
    }

    /// The points, in increasing torque.
    pub fn points(&self) -> &[MtpaPoint] {
        &self.points
    }

    /// The table's torque range is `[-max_torque_nm, max_torque_nm]`.
    pub fn max_torque_nm(&self) -> f64 {
        self.max_torque_nm
    }

    /// The reference for `torque_nm`: every field linearly interpolated between the two
    /// neighbouring table points (so psi is the interpolated table flux, not psi(i) of the
    /// interpolated current). Beyond the table range the request is clamped to
    /// ±max_torque_nm (no extrapolation beyond the data: the authors' LUT extrapolates
    /// linearly, which the paper's scenario, at most 58 N*m, never uses); NaN is treated
    /// as 0 N*m. Allocation-free, O(1), called by the controller every cycle.
    pub fn reference(&self, torque_nm: f64) -> MtpaPoint {
        let torque = if torque_nm.is_nan() {
            0.0
        } else {
            torque_nm.clamp(-self.max_torque_nm, self.max_torque_nm)
        };
        let last = self.points.len() - 1;
        let u = (torque + self.max_torque_nm) / self.step_nm;
        // `as` saturates; u is finite and in [0, last] up to rounding, which the two
        // corrections below undo, so the table torques select their own cell start.
        let mut k = (u.floor() as usize).min(last - 1);
        if k + 1 < last && torque >= self.points[k + 1].torque_nm {
            k += 1;
        }
        if k > 0 && torque < self.points[k].torque_nm {
            k -= 1;
        }
        let (p0, p1) = (&self.points[k], &self.points[k + 1]);
        // Exactly 0 at p0 and 1 at p1, so table points are returned bit for bit.
        let t = ((torque - p0.torque_nm) / (p1.torque_nm - p0.torque_nm)).clamp(0.0, 1.0);
        let lerp = |a: f64, b: f64| (1.0 - t) * a + t * b;
        MtpaPoint {
            torque_nm: lerp(p0.torque_nm, p1.torque_nm),
            i_d_a: lerp(p0.i_d_a, p1.i_d_a),
            i_q_a: lerp(p0.i_q_a, p1.i_q_a),
            psi_d_wb: lerp(p0.psi_d_wb, p1.psi_d_wb),
            psi_q_wb: lerp(p0.psi_q_wb, p1.psi_q_wb),
        }
    }
}
