//! The flux-linkage map psi = Psi(i) in the rotor (d,q) frame, its Jacobian (the
//! differential inductances) and torque by eq. 2.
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
}

/// Electromagnetic torque in N*m by eq. 2: m = 3/2 n_p i' J psi with J = [0 -1; 1 0],
/// i.e. 3/2 n_p (psi_d i_q - psi_q i_d).
pub fn torque_nm(pole_pairs: f64, i_dq_a: &Vector2<f64>, psi_dq_wb: &Vector2<f64>) -> f64 {
    1.5 * pole_pairs * (psi_dq_wb.x * i_dq_a.y - psi_dq_wb.y * i_dq_a.x)
}
