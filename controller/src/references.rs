//! References and encoder signals of the controllers (paper §II-C, Fig. 4;
//! authors-simulation §4.2 and §3.8; architecture.md §4).
//!
//! # References
//!
//! - `i_ref` = the MTPA table (FEM map, [`rsm_machine::mtpa::MtpaTable`]) interpolated
//!   linearly at the torque reference (authors: 1-D lookup, linear inter- and
//!   extrapolation, not limited; here clamped to the table range, see
//!   [`MtpaTable::reference`]: the scenarios stay within it).
//! - `psi_ref = Psi_FEM(i_ref)` on the FEM table, bilinear (authors: `interp2(..., 'linear')`,
//!   the FEM table, not the grey-box fit).
//! - `u_ref` = the steady state of eq. 3 at the reference (d psi/dt = 0):
//!   `u_ref = R_s i_ref + omega_el J psi_ref - v_est`, with the model's `R_s` (0.4 Ohm),
//!   the current electrical speed and the current disturbance estimate (architecture.md §4).
//!
//! The authors' `u_ref[k] = omega_el[k-1] J psi_ref[k] + 0.45 i_alg(psi_ref[k-1]) - v_est[k-1]`
//! (one-sample delays, the plant's 0.45 Ohm, and the grey-box inverse `i_alg` of the
//! previous flux reference) is not reproduced: it is inconsistent with the prediction model
//! (0.4 Ohm), its delays only lag the reference by one sample, and it would put an inverse
//! solve on the real-time path. The choice hardly matters for the closed loop: the two
//! formulas differ (apart from the delays) by `0.45 i_alg - 0.4 i_ref`, 0.7 to 3.3 V over
//! the paper's torques (3.3 V at 58 N m with the fitted grey-box model), and with the stage
//! weights 312.5 1/Wb^2 and 1e-4 1/V^2 a 3.3 V voltage-reference error weighs as much as a
//! 1.9 mWb flux error.
//!
//! # Encoder signals
//!
//! - Electrical angle `phi_el = n_p theta_m` (exact, as the authors).
//! - Electrical speed `omega_el = n_p omega_m`, optionally through a first-order low-pass
//!   with time constant `tau = speed_filter_time_constant_s`, discretised exactly for a
//!   piecewise-constant input (`y_k = y_{k-1} + (1 - exp(-T_s/tau)) (x_k - y_{k-1})`),
//!   initialised with the first sample. `tau = 0` passes the speed through unchanged (the
//!   authors: exact and unfiltered, §3.8).

use nalgebra::{Matrix2, Vector2};
use rsm_config::{ReferencesConfig, RunConfig};
use rsm_machine::FluxModel;
use rsm_machine::fem::FemFluxMap;
use rsm_machine::mtpa::MtpaTable;

/// J = [0 -1; 1 0].
const J: Matrix2<f64> = Matrix2::new(0.0, -1.0, 1.0, 0.0);

/// Electrical angle `n_p theta_m` in rad.
pub fn electrical_angle_rad(pole_pairs: f64, theta_m_rad: f64) -> f64 {
    pole_pairs * theta_m_rad
}

/// Invalid reference or filter parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReferenceSetupError {
    /// A parameter is out of range.
    #[error("references: {field} = {value}: {reason}")]
    Parameter {
        /// The parameter (configuration key).
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is required (the configuration's reason, e.g. `must be >= 0`).
        reason: String,
    },
}

/// The electrical speed from the encoder's mechanical speed, with the optional low-pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedFilter {
    pole_pairs: f64,
    /// `1 - exp(-T_s/tau)`, 1 for `tau = 0`.
    gain: f64,
    state_rad_s: Option<f64>,
}

impl SpeedFilter {
    /// A filter for `pole_pairs`, sampling time `sampling_time_s` and time constant
    /// `time_constant_s` (0 = no filter), within
    /// [`ReferencesConfig::SPEED_FILTER_TIME_CONSTANT_S`] and [`RunConfig::PERIOD_S`].
    pub fn new(
        pole_pairs: f64,
        sampling_time_s: f64,
        time_constant_s: f64,
    ) -> Result<Self, ReferenceSetupError> {
        for (field, value, range) in [
            (
                "controller.references.speed_filter_time_constant_s",
                time_constant_s,
                ReferencesConfig::SPEED_FILTER_TIME_CONSTANT_S,
            ),
            (
                "run.rate_hz (sampling time)",
                sampling_time_s,
                RunConfig::PERIOD_S,
            ),
        ] {
            range
                .check(value)
                .map_err(|reason| ReferenceSetupError::Parameter {
                    field,
                    value,
                    reason,
                })?;
        }
        let gain = if time_constant_s == 0.0 {
            1.0
        } else {
            -(-sampling_time_s / time_constant_s).exp_m1()
        };
        Ok(Self {
            pole_pairs,
            gain,
            state_rad_s: None,
        })
    }

    /// The electrical speed in rad/s for the measured mechanical speed `omega_m_rad_s`.
    /// A non-finite measurement holds the previous value (0 before the first sample).
    pub fn update(&mut self, omega_m_rad_s: f64) -> f64 {
        let x = self.pole_pairs * omega_m_rad_s;
        let y = match (self.state_rad_s, x.is_finite()) {
            (_, true) if self.gain == 1.0 => x,
            (Some(y), true) => y + self.gain * (x - y),
            (None, true) => x,
            (Some(y), false) => y,
            (None, false) => 0.0,
        };
        self.state_rad_s = Some(y);
        y
    }

    /// Forget the state (the next sample initialises it).
    pub fn reset(&mut self) {
        self.state_rad_s = None;
    }
}

/// The references of one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct References {
    /// MTPA current reference (d, q) in A.
    pub i_ref_dq_a: Vector2<f64>,
    /// Flux reference `Psi_FEM(i_ref)` (d, q) in Wb.
    pub psi_ref_dq_wb: Vector2<f64>,
    /// Steady-state voltage reference (d, q) in V.
    pub u_ref_dq_v: Vector2<f64>,
}

/// Torque reference -> MTPA current -> FEM flux and steady-state voltage.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceGenerator {
    mtpa: MtpaTable,
    fem: FemFluxMap,
    stator_resistance_ohm: f64,
}

impl ReferenceGenerator {
    /// From the MTPA table, the FEM map for `psi_ref` (bilinear, as the authors) and the
    /// resistance of the steady-state voltage (the prediction model's).
    pub fn new(mtpa: MtpaTable, fem: FemFluxMap, stator_resistance_ohm: f64) -> Self {
        Self {
            mtpa,
            fem,
            stator_resistance_ohm,
        }
    }

    /// The references for `torque_ref_nm` at `omega_el_rad_s` with the disturbance
    /// estimate `v_est_dq_v` (zero for a controller without one).
    pub fn compute(
        &self,
        torque_ref_nm: f64,
        omega_el_rad_s: f64,
        v_est_dq_v: &Vector2<f64>,
    ) -> References {
        let i_ref = self.mtpa.reference(torque_ref_nm).i_dq_a();
        let psi_ref = self.fem.psi_dq_wb(&i_ref);
        References {
            i_ref_dq_a: i_ref,
            psi_ref_dq_wb: psi_ref,
            u_ref_dq_v: i_ref * self.stator_resistance_ohm + J * psi_ref * omega_el_rad_s
                - v_est_dq_v,
        }
    }
}
