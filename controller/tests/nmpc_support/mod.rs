//! Shared support of the NMPC tests and benches: the fitted grey-box model, the paper's
//! 58 N*m operating point, and a plant step with the same model.

#![allow(dead_code)]

use std::path::PathBuf;

use nalgebra::{Matrix2, Vector2};
use rsm_controller::collocation::{Gl2Integrator, NewtonSettings, StepInputs};
use rsm_controller::nmpc::{NmpcParams, NmpcReferences, NmpcSettings};
use rsm_machine::FluxModel;
use rsm_machine::greybox::{GreyBoxFile, GreyBoxFlux};

/// Model stator resistance (`[controller.model]`), Ohm.
pub const R_S_OHM: f64 = 0.4;
/// DC link, V.
pub const U_DC_V: f64 = 556.0;
/// 157 rad/s mechanical, 2 pole pairs.
pub const OMEGA_EL_RAD_S: f64 = 314.0;
/// The paper's MTPA point for 58 N*m (text after eq. 20).
pub const I_REF_58_A: [f64; 2] = [16.45, 31.99];
/// Its FEM flux, Wb.
pub const PSI_REF_58_WB: [f64; 2] = [0.819, 0.417];

/// The fitted grey-box model of `config/greybox_fit.toml`.
pub fn greybox() -> GreyBoxFlux {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/greybox_fit.toml");
    GreyBoxFile::load(&path)
        .expect("config/greybox_fit.toml")
        .flux()
}

/// The paper's settings with `n` intervals and sampling period `ts` (0: no shift).
pub fn settings(n: usize, ts: f64) -> NmpcSettings {
    NmpcSettings::builder()
        .shooting_intervals(n)
        .sample_period_s(ts)
        .build()
        .expect("valid NMPC settings")
}

/// [`settings`] with the Newton tolerance `tolerance_wb`.
pub fn settings_with_newton_tolerance(n: usize, ts: f64, tolerance_wb: f64) -> NmpcSettings {
    let base = settings(n, ts);
    base.to_builder()
        .newton(NewtonSettings {
            tolerance_wb,
            ..base.newton()
        })
        .build()
        .expect("valid NMPC settings")
}

/// The 58 N*m references at 314 rad/s: `psi_ref` (FEM) and `u_ref = R i_ref + omega J psi_ref`.
pub fn refs_58() -> NmpcReferences {
    let psi = Vector2::from(PSI_REF_58_WB);
    let i = Vector2::from(I_REF_58_A);
    NmpcReferences {
        psi_ref_dq_wb: psi,
        u_ref_dq_v: i * R_S_OHM + j() * psi * OMEGA_EL_RAD_S,
    }
}

/// The parameters at the operating point (no disturbance).
pub fn params() -> NmpcParams {
    NmpcParams {
        omega_el_rad_s: OMEGA_EL_RAD_S,
        v_dq_v: Vector2::zeros(),
        u_dc_v: U_DC_V,
    }
}

/// `J = [0 -1; 1 0]`.
pub fn j() -> Matrix2<f64> {
    Matrix2::new(0.0, -1.0, 1.0, 0.0)
}

/// A lower-torque initial flux (the grey-box flux at i = (8, 12) A).
pub fn psi_low() -> Vector2<f64> {
    greybox().psi_dq_wb(&Vector2::new(8.0, 12.0))
}

/// A model plant: the same DAE integrated by GL2 with `substeps` steps per period `ts`.
pub struct ModelPlant {
    integrator: Gl2Integrator,
    flux: GreyBoxFlux,
    substeps: usize,
    i_warm: Vector2<f64>,
    pub psi: Vector2<f64>,
}

impl ModelPlant {
    pub fn new(psi0: Vector2<f64>, ts: f64, substeps: usize) -> Self {
        Self {
            integrator: Gl2Integrator::new(
                ts / substeps as f64,
                R_S_OHM,
                NewtonSettings::default(),
            )
            .expect("integrator"),
            flux: greybox(),
            substeps,
            i_warm: Vector2::zeros(),
            psi: psi0,
        }
    }

    /// Applies `u` for one period.
    pub fn step(&mut self, u: &Vector2<f64>, params: &NmpcParams) {
        for _ in 0..self.substeps {
            let inputs = StepInputs {
                psi_dq_wb: self.psi,
                u_dq_v: *u,
                v_dq_v: params.v_dq_v,
                omega_el_rad_s: params.omega_el_rad_s,
            };
            let step = self
                .integrator
                .step(&self.flux, &inputs, &self.i_warm)
                .expect("plant step");
            self.psi = step.psi_next_dq_wb;
            self.i_warm = step.i_stage_dq_a;
        }
    }
}

/// References at the grey-box operating point `i`: `psi_ref = Psi(i)`,
/// `u_ref = R i + omega J psi_ref`.
pub fn refs_at(i_dq_a: &Vector2<f64>) -> NmpcReferences {
    let psi = greybox().psi_dq_wb(i_dq_a);
    NmpcReferences {
        psi_ref_dq_wb: psi,
        u_ref_dq_v: i_dq_a * R_S_OHM + j() * psi * OMEGA_EL_RAD_S,
    }
}
