//! The terminal weight `W_N` of eq. 14 as the cost-to-go of the discrete LQR: the fixed
//! point of the Riccati iteration
//!
//! ```text
//! P <- Q + A'PA - A'PB (R + B'PB)^-1 B'PA
//! ```
//!
//! for the stage cost `1/2 x'Qx + 1/2 u'Ru` (so that `1/2 x'Px` is the infinite-horizon cost
//! and `W_N = P` in the OCP's `1/2 |psi_N - psi_ref|^2_{W_N}`).

use nalgebra::Matrix2;

/// Iteration cap of [`dare`].
pub const MAX_ITERATIONS: usize = 100_000;

/// Convergence: `|P_{k+1} - P_k|_max <= RELATIVE_TOLERANCE |P_{k+1}|_max`.
pub const RELATIVE_TOLERANCE: f64 = 1e-14;

/// Why the Riccati iteration failed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RiccatiError {
    /// `R + B'PB` became singular or a value non-finite.
    #[error("Riccati iteration broke down (non-finite or singular R + B'PB) at iteration {0}")]
    Breakdown(usize),
    /// No convergence within [`MAX_ITERATIONS`].
    #[error(
        "Riccati iteration did not converge in {MAX_ITERATIONS} iterations (last change {0:e})"
    )]
    NotConverged(f64),
}

/// The stabilising solution `P` of the discrete algebraic Riccati equation for
/// `x+ = A x + B u` with stage weights `Q`, `R` (symmetric, `Q >= 0`, `R > 0`), by the
/// Riccati iteration from `P = Q`.
pub fn dare(
    a: &Matrix2<f64>,
    b: &Matrix2<f64>,
    q: &Matrix2<f64>,
    r: &Matrix2<f64>,
) -> Result<Matrix2<f64>, RiccatiError> {
    let mut p = *q;
    let mut change = f64::INFINITY;
    for iteration in 0..MAX_ITERATIONS {
        let next = riccati_step(a, b, q, r, &p).ok_or(RiccatiError::Breakdown(iteration))?;
        // Exact symmetry.
        let next = (next + next.transpose()) * 0.5;
        change = (next - p).amax();
        p = next;
        if change <= RELATIVE_TOLERANCE * p.amax() {
            return Ok(p);
        }
    }
    Err(RiccatiError::NotConverged(change))
}

/// One Riccati step; `None` on breakdown.
pub fn riccati_step(
    a: &Matrix2<f64>,
    b: &Matrix2<f64>,
    q: &Matrix2<f64>,
    r: &Matrix2<f64>,
    p: &Matrix2<f64>,
) -> Option<Matrix2<f64>> {
    let pb = p * b;
    let s = r + b.transpose() * pb;
    let s_inv = s.try_inverse()?;
    let pa = p * a;
    let next = q + a.transpose() * pa - a.transpose() * pb * s_inv * pb.transpose() * a;
    next.iter().all(|v| v.is_finite()).then_some(next)
}

/// The LQR gain `K` of `u = -K x` for the cost-to-go `P`: `K = (R + B'PB)^-1 B'PA`.
pub fn lqr_gain(
    a: &Matrix2<f64>,
    b: &Matrix2<f64>,
    r: &Matrix2<f64>,
    p: &Matrix2<f64>,
) -> Option<Matrix2<f64>> {
    let s = r + b.transpose() * p * b;
    Some(s.try_inverse()? * b.transpose() * p * a)
}
