//! Shared helpers of the plant tests and the benchmark: loading the default configuration
//! and machine data, and a simple model-based flux tracker that plays the controller
//! (it uses the plant's true flux, the exact FEM map and the exact resistance, so that the
//! tests exercise the plant, not a controller).
#![allow(dead_code)]

use std::path::PathBuf;

use nalgebra::Vector2;
use rsm_config::Config;
use rsm_inverter::{alpha_beta_from_dq, svm_from_alpha_beta};
use rsm_ipc::{Actuation, PlantTruth};
use rsm_machine::FluxModel;
use rsm_machine::fem::{FemFluxMap, Interpolation, MachineData};
use rsm_machine::mtpa::mtpa_point;

/// The workspace's `config/` directory.
pub fn config_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config")
}

/// `config/default.toml` and its machine data.
pub fn default_setup() -> (Config, MachineData) {
    let config = Config::load(config_dir().join("default.toml")).expect("default config loads");
    let machine = MachineData::load(&config.machine.data_file).expect("machine data loads");
    (config, machine)
}

/// The MTPA current for `torque_nm` (on the C1 map, as the controller's tables).
pub fn mtpa_current_a(machine: &MachineData, torque_nm: f64) -> Vector2<f64> {
    let smooth = FemFluxMap::from_machine_data(machine, Interpolation::Hermite);
    mtpa_point(&smooth, f64::from(machine.rsm.pole_pairs), torque_nm)
        .expect("MTPA point exists")
        .i_dq_a()
}

/// The zero-voltage actuation (all legs at the same duty).
pub fn zero_actuation() -> Actuation {
    Actuation {
        duty_abc: [0.5; 3],
        ..Actuation::default()
    }
}

/// The actuation realising the rotor-frame voltage `u_dq_v` on average over a period whose
/// mean electrical angle is `angle_mid_rad`, at DC-link voltage `u_dc_v`.
pub fn dq_actuation(u_dq_v: &Vector2<f64>, angle_mid_rad: f64, u_dc_v: f64) -> Actuation {
    let u_ab = alpha_beta_from_dq(u_dq_v, angle_mid_rad);
    let svm = svm_from_alpha_beta(&u_ab, u_dc_v);
    Actuation {
        u_alpha_beta_v: [svm.u_alpha_beta_v.x, svm.u_alpha_beta_v.y],
        duty_abc: [svm.duty_abc.x, svm.duty_abc.y, svm.duty_abc.z],
        ..Actuation::default()
    }
}

/// Drives the true flux to a reference with the one-period actuation delay: at sampling
/// instant k it predicts psi_{k+1} with the voltage already committed for period k, then
/// commands `u = R i* + w J psi* + (psi* - psi_{k+1}) / (gain_periods T)` for period k+1.
pub struct FluxTracker {
    pub map: FemFluxMap,
    pub resistance_ohm: f64,
    pub pole_pairs: f64,
    pub period_s: f64,
    pub gain_periods: f64,
    /// The voltage committed for the period being simulated (rotor frame).
    committed_u_dq_v: Vector2<f64>,
}

impl FluxTracker {
    pub fn new(machine: &MachineData, period_s: f64) -> Self {
        Self {
            map: FemFluxMap::from_machine_data(machine, Interpolation::Bilinear),
            resistance_ohm: machine.rsm.stator_resistance_ohm,
            pole_pairs: f64::from(machine.rsm.pole_pairs),
            period_s,
            gain_periods: 4.0,
            committed_u_dq_v: Vector2::zeros(),
        }
    }

    /// The actuation for period k+1 from the truth at sampling instant k, tracking the
    /// current `i_ref_a` (flux reference psi(i_ref) on the plant's map).
    pub fn actuation(&mut self, truth: &PlantTruth, i_ref_a: &Vector2<f64>) -> Actuation {
        let omega_el = self.pole_pairs * truth.omega_m_rad_s;
        let psi = Vector2::from(truth.psi_dq_wb);
        let i = Vector2::from(truth.i_dq_a);
        let j = |v: Vector2<f64>| Vector2::new(-v.y, v.x);
        let psi_next = psi
            + self.period_s * (self.committed_u_dq_v - self.resistance_ohm * i - omega_el * j(psi));
        let psi_ref = self.map.psi_dq_wb(i_ref_a);
        let u = self.resistance_ohm * i_ref_a
            + omega_el * j(psi_ref)
            + (psi_ref - psi_next) / (self.gain_periods * self.period_s);
        let theta_el = self.pole_pairs * truth.theta_m_rad;
        let angle_mid = theta_el + 1.5 * omega_el * self.period_s;
        let actuation = dq_actuation(&u, angle_mid, truth.u_dc_v);
        // What will really be applied (limited to the hexagon), back in the rotor frame.
        let u_ab = Vector2::from(actuation.u_alpha_beta_v);
        self.committed_u_dq_v = rsm_inverter::dq_from_alpha_beta(&u_ab, angle_mid);
        actuation
    }
}
