//! Test fixtures shared by the estimation tests (collocation, EKF, references, PI).

#![allow(dead_code)] // each test binary uses a different part of the fixtures

use nalgebra::{Matrix2, Vector2};
use rsm_machine::FluxModel;

/// A saturating, cross-coupled flux map derived from the co-energy
/// `W(i) = A_d log cosh(b_d i_d) + A_q log cosh(b_q i_q) + c_d i_d^2/2 + c_q i_q^2/2 -
/// K tanh(b_d i_d)^2 tanh(b_q i_q)^2`, so `psi = grad W` and the Jacobian is symmetric.
/// Its magnitudes resemble the RSM (L_dd(0) = 0.1 H, L_qq(0) = 0.023 H, psi_d(40 A) = 1 Wb);
/// the coupling's Hessian is bounded below the linear terms, so the map is strongly
/// monotone on the whole plane. A test fixture independent of the production models.
#[derive(Debug, Clone, Copy)]
pub struct CoEnergyFlux;

const A_D: f64 = 4.0;
const B_D: f64 = 0.15;
const C_D: f64 = 0.01;
const A_Q: f64 = 6.0;
const B_Q: f64 = 0.05;
const C_Q: f64 = 0.008;
const K: f64 = 0.05;

impl FluxModel for CoEnergyFlux {
    fn psi_dq_wb(&self, i: &Vector2<f64>) -> Vector2<f64> {
        self.psi_and_jacobian(i).0
    }

    fn psi_and_jacobian(&self, i: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let td = (B_D * i.x).tanh();
        let tq = (B_Q * i.y).tanh();
        let (sd, sq) = (1.0 - td * td, 1.0 - tq * tq);
        let psi = Vector2::new(
            A_D * B_D * td + C_D * i.x - 2.0 * K * B_D * td * sd * tq * tq,
            A_Q * B_Q * tq + C_Q * i.y - 2.0 * K * B_Q * tq * sq * td * td,
        );
        let l_dd =
            A_D * B_D * B_D * sd + C_D - 2.0 * K * B_D * B_D * tq * tq * sd * (1.0 - 3.0 * td * td);
        let l_qq =
            A_Q * B_Q * B_Q * sq + C_Q - 2.0 * K * B_Q * B_Q * td * td * sq * (1.0 - 3.0 * tq * tq);
        let l_dq = -4.0 * K * B_D * B_Q * td * sd * tq * sq;
        (psi, Matrix2::new(l_dd, l_dq, l_dq, l_qq))
    }
}

/// A constant-inductance (linear) flux map psi = L i, L symmetric positive definite.
#[derive(Debug, Clone, Copy)]
pub struct LinearFlux(pub Matrix2<f64>);

impl FluxModel for LinearFlux {
    fn psi_dq_wb(&self, i: &Vector2<f64>) -> Vector2<f64> {
        self.0 * i
    }

    fn psi_and_jacobian(&self, i: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        (self.0 * i, self.0)
    }
}

/// J = [0 -1; 1 0].
pub fn j() -> Matrix2<f64> {
    Matrix2::new(0.0, -1.0, 1.0, 0.0)
}

/// Fine-step reference of the flux DAE (eq. 3): classical RK4 on the current form
/// di/dt = L(i)^-1 (u - R i - omega J Psi(i) + v) (the DAE differentiated once, index 1),
/// which needs no inverse of the flux map. Returns the current after `duration_s`.
pub fn reference_current_after<F: FluxModel>(
    model: &F,
    i0: Vector2<f64>,
    u_plus_v: Vector2<f64>,
    omega: f64,
    r_s: f64,
    duration_s: f64,
    dt_s: f64,
) -> Vector2<f64> {
    let rhs = |i: &Vector2<f64>| {
        let (psi, l) = model.psi_and_jacobian(i);
        let dpsi = u_plus_v - i * r_s - j() * psi * omega;
        l.try_inverse()
            .expect("fixture flux map has a regular Jacobian")
            * dpsi
    };
    let steps = (duration_s / dt_s).round() as usize;
    let h = duration_s / steps as f64;
    let mut i = i0;
    for _ in 0..steps {
        let k1 = rhs(&i);
        let k2 = rhs(&(i + k1 * (0.5 * h)));
        let k3 = rhs(&(i + k2 * (0.5 * h)));
        let k4 = rhs(&(i + k3 * h));
        i += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    }
    i
}
