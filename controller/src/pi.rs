//! The gain-scheduled nonlinear PI current controller with anti-windup, exactly as in the
//! authors' simulation (authors-simulation §2; "PI Control System", SID 3294).
//!
//! Per sample k, with the measured current `i`, the reference `i_ref` and `e = i_ref - i`:
//!
//! - **Scheduling** (§2.1) on the FEM tables at the measured current, clipped to the table
//!   range (±40 A, Simulink `ExtrapMethod = Clip`): the flux `psi(i)` (bilinear FEM map) and
//!   the differential inductances `L_dd, L_dq, L_qd, L_qq` from the authors' `Ls` tables,
//!   which are the numerical gradients of the flux tables (central differences inside, one-
//!   sided at the edges, as MATLAB `gradient`), interpolated bilinearly (see
//!   [`PiSchedule`]). The reduced inductances `L_dy = L_dd - L_dq L_qd / L_qq`,
//!   `L_qy = L_qq - L_dq L_qd / L_dd` ([`rsm_machine::flux_model::reduced_inductances`]).
//! - **PI** (§2.2), per axis x: `u_PI,x = k_p,x e_x + I_x` with `k_p,x = omega_c L_xy(i)`
//!   (omega_c = 500 1/s) and `I_x[k+1] = I_x[k] + T_s k_i e_x[k] int_sw[k]`
//!   (forward Euler, `k_i = 225 V/(A s)`, constant, not scheduled).
//! - **Anti-windup** (§2.3), conditional integration: `int_sw = 0` if
//!   `|u_PI|^2 > u_dc^2 / 3` (the PI part only, without the feed-forward; both axes freeze
//!   together), else 1.
//! - **Feed-forward** (§2.4): `u_ff = omega J psi(i) - Ys (u_old - R_s i - omega J psi(i))`
//!   with `Ys = [0, -L_dq/L_qq; -L_qd/L_dd, 0]`, `u_old` the previous sample's saturated
//!   output and `R_s` = 0.45 Ohm.
//! - **Saturation** (§2.5): radial projection of `u_ff + u_PI` onto the disk of radius
//!   `u_dc / sqrt(3)` ([`rsm_inverter::project_onto_disk`]), keeping its angle.
//!
//! [`PiController`] wraps the law into a [`CurrentController`]: the measured current in the
//! rotor frame, the MTPA reference, and the dq -> alpha-beta transform with the one-period
//! angle advance `phi_el + T_s omega_el` (§2.5) and the SVM.

use std::time::Instant;

use nalgebra::{Matrix2, Vector2};
use rsm_config::{PiConfig, RunConfig};
use rsm_ipc::{Actuation, ControllerState, Measurement, Setpoint, actuation_status};
use rsm_machine::FluxModel;
use rsm_machine::fem::{FemFluxMap, FemTables, Interpolation, MachineData};
use rsm_machine::flux_model::{CurrentBox, reduced_inductances};

use crate::CurrentController;
use crate::actuation::{StageTiming, current_dq_from_abc, elapsed_ns, output_stage};
use crate::references::{ReferenceGenerator, SpeedFilter, electrical_angle_rad};

/// J = [0 -1; 1 0].
const J: Matrix2<f64> = Matrix2::new(0.0, -1.0, 1.0, 0.0);

/// Invalid PI parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PiSetupError {
    /// A gain, resistance or the sampling time is out of range.
    #[error("PI controller: {field} = {value}: {reason}")]
    Parameter {
        /// The parameter (configuration key).
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is required: the reason of the key's range in `rsm_config` (the one the
        /// configuration's message gives, e.g. `must be > 0`).
        reason: String,
    },
}

/// The scheduling tables of the PI (authors-simulation §2.1): the FEM flux map and the
/// authors' `Ls` tables, all interpolated bilinearly at the clipped measured current.
///
/// The `Ls` tables are the node-wise numerical gradients of the FEM flux tables
/// (`Ls.dd = d psi_d/d i_d` etc., §2.1 "numerical gradients of Psis, to machine
/// precision"). They are interpolated with the same bilinear, clipping interpolation as the
/// flux ([`FemFluxMap`] with [`Interpolation::Bilinear`]): one map holds the
/// `i_d`-derivatives `(L_dd, L_qd)`, the other the `i_q`-derivatives `(L_dq, L_qq)`, in place
/// of `(psi_d, psi_q)`.
#[derive(Debug, Clone, PartialEq)]
pub struct PiSchedule {
    flux: FemFluxMap,
    d_by_i_d: FemFluxMap,
    d_by_i_q: FemFluxMap,
    bounds: CurrentBox,
}

impl PiSchedule {
    /// The tables of the (validated) machine data.
    pub fn from_machine_data(data: &MachineData) -> Self {
        let fem = &data.fem;
        let gradient_map = |psi_d: Vec<Vec<f64>>, psi_q: Vec<Vec<f64>>| {
            let mut tables = data.clone();
            tables.fem = FemTables {
                psi_d_wb: psi_d,
                psi_q_wb: psi_q,
                ..fem.clone()
            };
            FemFluxMap::from_machine_data(&tables, Interpolation::Bilinear)
        };
        let d_by_i_d = gradient_map(
            gradient_along_i_d(&fem.i_d_a, &fem.psi_d_wb),
            gradient_along_i_d(&fem.i_d_a, &fem.psi_q_wb),
        );
        let d_by_i_q = gradient_map(
            gradient_along_i_q(&fem.i_q_a, &fem.psi_d_wb),
            gradient_along_i_q(&fem.i_q_a, &fem.psi_q_wb),
        );
        let flux = FemFluxMap::from_machine_data(data, Interpolation::Bilinear);
        let bounds = flux.current_box();
        Self {
            flux,
            d_by_i_d,
            d_by_i_q,
            bounds,
        }
    }

    /// `psi(i)` in Wb and the inductance matrix `[L_dd L_dq; L_qd L_qq]` in H at `i_dq_a`
    /// clipped to the table range.
    pub fn evaluate(&self, i_dq_a: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let i_clipped = self.bounds.clamp(i_dq_a);
        let psi = self.flux.psi_dq_wb(&i_clipped);
        let by_d = self.d_by_i_d.psi_dq_wb(&i_clipped);
        let by_q = self.d_by_i_q.psi_dq_wb(&i_clipped);
        (psi, Matrix2::new(by_d.x, by_q.x, by_d.y, by_q.y))
    }
}

/// MATLAB `gradient` of one node value sequence: central differences inside, one-sided
/// differences at both ends.
fn gradient_1d(x: &[f64], f: impl Fn(usize) -> f64, n: usize) -> impl Fn(usize) -> f64 {
    move |j| {
        let (lo, hi) = match j {
            0 => (0, 1.min(n - 1)),
            _ if j + 1 == n => (j - 1, j),
            _ => (j - 1, j + 1),
        };
        (f(hi) - f(lo)) / (x[hi] - x[lo])
    }
}

/// `d table / d i_d` of a `[n_iq][n_id]` table at every node.
fn gradient_along_i_d(i_d: &[f64], table: &[Vec<f64>]) -> Vec<Vec<f64>> {
    table
        .iter()
        .map(|row| {
            let g = gradient_1d(i_d, |j| row[j], row.len());
            (0..row.len()).map(g).collect()
        })
        .collect()
}

/// `d table / d i_q` of a `[n_iq][n_id]` table at every node.
fn gradient_along_i_q(i_q: &[f64], table: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let n_iq = table.len();
    let n_id = table.first().map_or(0, Vec::len);
    let columns: Vec<Vec<f64>> = (0..n_id)
        .map(|j| {
            let g = gradient_1d(i_q, |k| table[k][j], n_iq);
            (0..n_iq).map(g).collect()
        })
        .collect();
    (0..n_iq)
        .map(|k| (0..n_id).map(|j| columns[j][k]).collect())
        .collect()
}

/// The parameters of the PI law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PiGains {
    /// omega_c in 1/s: `k_p,x = omega_c L_xy(i)` (500).
    pub bandwidth_rad_s: f64,
    /// k_i in V/(A s) (225).
    pub integral_gain_v_per_a_s: f64,
    /// R_s of the feed-forward in Ohm (0.45).
    pub stator_resistance_ohm: f64,
    /// Sampling time T_s in s (the forward-Euler step of the integrator).
    pub sampling_time_s: f64,
}

impl PiGains {
    /// The gains of `[controller.pi]` at the sampling time `sampling_time_s`, each checked
    /// against the range of its key ([`PiConfig::BANDWIDTH_RAD_S`], ...,
    /// [`RunConfig::PERIOD_S`]).
    pub fn from_config(config: &PiConfig, sampling_time_s: f64) -> Result<Self, PiSetupError> {
        let gains = Self {
            bandwidth_rad_s: config.bandwidth_rad_s,
            integral_gain_v_per_a_s: config.integral_gain_v_per_a_s,
            stator_resistance_ohm: config.stator_resistance_ohm,
            sampling_time_s,
        };
        let checks = [
            (
                "controller.pi.bandwidth_rad_s",
                gains.bandwidth_rad_s,
                PiConfig::BANDWIDTH_RAD_S,
            ),
            (
                "controller.pi.integral_gain_v_per_a_s",
                gains.integral_gain_v_per_a_s,
                PiConfig::INTEGRAL_GAIN_V_PER_A_S,
            ),
            (
                "controller.pi.stator_resistance_ohm",
                gains.stator_resistance_ohm,
                PiConfig::STATOR_RESISTANCE_OHM,
            ),
            (
                "run.rate_hz (sampling time)",
                gains.sampling_time_s,
                RunConfig::PERIOD_S,
            ),
        ];
        for (field, value, range) in checks {
            range
                .check(value)
                .map_err(|reason| PiSetupError::Parameter {
                    field,
                    value,
                    reason,
                })?;
        }
        Ok(gains)
    }
}

/// The result of one PI sample, all in the dq frame of the sampling instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PiOutput {
    /// The saturated output voltage (d, q) in V.
    pub u_dq_v: Vector2<f64>,
    /// The PI part `u_PI` (d, q) in V.
    pub u_pi_dq_v: Vector2<f64>,
    /// The feed-forward `u_ff` (d, q) in V.
    pub u_ff_dq_v: Vector2<f64>,
    /// The FEM flux at the (clipped) measured current (d, q) in Wb.
    pub psi_dq_wb: Vector2<f64>,
    /// Whether `u_ff + u_PI` was outside the disk and projected.
    pub saturated: bool,
    /// `int_sw`: whether the integrator integrated this sample.
    pub integrating: bool,
    /// Whether the scheduling failed (an own-axis inductance of zero); the output is then
    /// the previous saturated output and the integrator is held.
    pub schedule_failed: bool,
}

/// The PI law of authors-simulation §2 with its state (integrator, previous output).
#[derive(Debug, Clone, PartialEq)]
pub struct PiLaw {
    schedule: PiSchedule,
    gains: PiGains,
    /// The integrator state `I` (d, q) in V.
    integral_dq_v: Vector2<f64>,
    /// The previous saturated output `u_old` (d, q) in V.
    u_old_dq_v: Vector2<f64>,
}

impl PiLaw {
    /// A law with zero integrator and zero previous output (the authors' initial conditions).
    pub fn new(schedule: PiSchedule, gains: PiGains) -> Self {
        Self {
            schedule,
            gains,
            integral_dq_v: Vector2::zeros(),
            u_old_dq_v: Vector2::zeros(),
        }
    }

    /// Zero integrator and previous output.
    pub fn reset(&mut self) {
        self.integral_dq_v = Vector2::zeros();
        self.u_old_dq_v = Vector2::zeros();
    }

    /// The integrator state `I` (d, q) in V.
    pub fn integral_dq_v(&self) -> Vector2<f64> {
        self.integral_dq_v
    }

    /// The previous saturated output `u_old` (d, q) in V.
    pub fn previous_output_dq_v(&self) -> Vector2<f64> {
        self.u_old_dq_v
    }

    /// Sets the integrator and the previous output (e.g. to start from a known state).
    pub fn set_state(&mut self, integral_dq_v: Vector2<f64>, u_old_dq_v: Vector2<f64>) {
        self.integral_dq_v = integral_dq_v;
        self.u_old_dq_v = u_old_dq_v;
    }

    /// The scheduling tables.
    pub fn schedule(&self) -> &PiSchedule {
        &self.schedule
    }

    /// One sample from the measured current, the reference, the electrical speed and the
    /// measured DC-link voltage.
    pub fn step(
        &mut self,
        i_meas_dq_a: &Vector2<f64>,
        i_ref_dq_a: &Vector2<f64>,
        omega_el_rad_s: f64,
        u_dc_v: f64,
    ) -> PiOutput {
        let g = &self.gains;
        let (psi, l) = self.schedule.evaluate(i_meas_dq_a);
        let Some(reduced) = reduced_inductances(&l) else {
            return PiOutput {
                u_dq_v: self.u_old_dq_v,
                u_pi_dq_v: self.integral_dq_v,
                u_ff_dq_v: Vector2::zeros(),
                psi_dq_wb: psi,
                saturated: false,
                integrating: false,
                schedule_failed: true,
            };
        };
        let error = i_ref_dq_a - i_meas_dq_a;
        let k_p = Vector2::new(reduced.l_dy_h, reduced.l_qy_h) * g.bandwidth_rad_s;
        let u_pi = k_p.component_mul(&error) + self.integral_dq_v;
        let integrating = u_pi.norm_squared() <= u_dc_v * u_dc_v / 3.0;
        if integrating {
            self.integral_dq_v += error * (g.sampling_time_s * g.integral_gain_v_per_a_s);
        }
        let (l_dd, l_dq, l_qd, l_qq) = (l[(0, 0)], l[(0, 1)], l[(1, 0)], l[(1, 1)]);
        let ys = Matrix2::new(0.0, -l_dq / l_qq, -l_qd / l_dd, 0.0);
        let back_emf = J * psi * omega_el_rad_s;
        let u_ff =
            back_emf - ys * (self.u_old_dq_v - i_meas_dq_a * g.stator_resistance_ohm - back_emf);
        let (u, saturated) = rsm_inverter::project_onto_disk(&(u_ff + u_pi), u_dc_v);
        self.u_old_dq_v = u;
        PiOutput {
            u_dq_v: u,
            u_pi_dq_v: u_pi,
            u_ff_dq_v: u_ff,
            psi_dq_wb: psi,
            saturated,
            integrating,
            schedule_failed: false,
        }
    }
}

/// The PI baseline as a complete current controller: encoder signals, MTPA reference, the
/// PI law and the output stage with the one-period angle advance.
///
/// Telemetry: `psi_est` is the FEM flux of the (clipped) measured current, `v_est` zero,
/// `u_ref` the steady state of eq. 3 at the reference with the PI's `R_s` (0.45 Ohm) and
/// `v = 0` (not used by the law), `qp_status` and `qp_iterations` zero; the actuation's
/// `SOLVER_FAILED` bit marks a failed scheduling (see [`PiOutput::schedule_failed`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PiController {
    law: PiLaw,
    references: ReferenceGenerator,
    speed: SpeedFilter,
    pole_pairs: f64,
    sampling_time_s: f64,
}

impl PiController {
    /// From its parts; `sampling_time_s` must be the law's.
    pub fn new(
        law: PiLaw,
        references: ReferenceGenerator,
        speed: SpeedFilter,
        pole_pairs: f64,
    ) -> Self {
        let sampling_time_s = law.gains.sampling_time_s;
        Self {
            law,
            references,
            speed,
            pole_pairs,
            sampling_time_s,
        }
    }

    /// The PI law (its state).
    pub fn law(&self) -> &PiLaw {
        &self.law
    }
}

impl CurrentController for PiController {
    fn feedback(&mut self, m: &Measurement, s: &Setpoint) -> (Actuation, ControllerState) {
        let start = Instant::now();
        let phi_el = electrical_angle_rad(self.pole_pairs, m.theta_m_rad);
        let omega_el = self.speed.update(m.omega_m_rad_s);
        let i_meas = current_dq_from_abc(&m.i_abc_a, phi_el);
        let refs = self
            .references
            .compute(s.torque_ref_nm, omega_el, &Vector2::zeros());
        let out = self.law.step(&i_meas, &refs.i_ref_dq_a, omega_el, m.u_dc_v);
        let stage = output_stage(
            &out.u_dq_v,
            phi_el,
            omega_el,
            self.sampling_time_s,
            m.u_dc_v,
        );
        let status = if out.schedule_failed {
            actuation_status::SOLVER_FAILED
        } else {
            0
        };
        let timing = StageTiming {
            feedback_ns: elapsed_ns(start),
            ..StageTiming::default()
        };
        let state = ControllerState {
            seq: m.seq,
            i_meas_dq_a: i_meas.into(),
            psi_est_dq_wb: out.psi_dq_wb.into(),
            v_est_dq_v: [0.0; 2],
            i_ref_dq_a: refs.i_ref_dq_a.into(),
            psi_ref_dq_wb: refs.psi_ref_dq_wb.into(),
            u_ref_dq_v: refs.u_ref_dq_v.into(),
            u_cmd_dq_v: out.u_dq_v.into(),
            omega_el_rad_s: omega_el,
            u_dc_v: m.u_dc_v,
            qp_status: 0,
            qp_iterations: 0,
        };
        (stage.actuation(m.seq, &timing, 0, status), state)
    }

    /// Nothing to prepare.
    fn prepare(&mut self) {}

    fn reset(&mut self) {
        self.law.reset();
        self.speed.reset();
    }
}
