//! `value_bits` of each sample type: every field is in it once (all fields but the
//! actuation's instants and durations), so the determinism checks built on it see any
//! field that differs.

use std::collections::HashSet;

use rsm_ipc::{Actuation, ControllerState, Measurement, PlantTruth, Setpoint};

/// Distinct values 1, 2, 3, ... for the fields, as `f64` or `u64`.
struct Counter(u64);

impl Counter {
    fn u(&mut self) -> u64 {
        self.0 += 1;
        self.0
    }
    fn f(&mut self) -> f64 {
        self.u() as f64
    }
    fn f2(&mut self) -> [f64; 2] {
        [self.f(), self.f()]
    }
}

/// `words` are as many as the fields and all distinct (no field left out or repeated).
fn assert_each_field_once(words: &[u64], fields: usize) {
    assert_eq!(words.len(), fields);
    assert_eq!(
        words.iter().collect::<HashSet<_>>().len(),
        fields,
        "{words:?}"
    );
}

#[test]
fn every_deterministic_field_is_in_the_value_bits() {
    let mut n = Counter(0);
    let measurement = Measurement {
        seq: n.u(),
        t_sample_ns: n.u(),
        i_abc_a: [n.f(), n.f(), n.f()],
        theta_m_rad: n.f(),
        omega_m_rad_s: n.f(),
        u_dc_v: n.f(),
    };
    assert_each_field_once(&measurement.value_bits(), 8);
    assert_eq!(size_of::<Measurement>(), 8 * 8);

    let setpoint = Setpoint {
        seq: n.u(),
        torque_ref_nm: n.f(),
        speed_ref_rad_s: n.f(),
    };
    assert_each_field_once(&setpoint.value_bits(), 3);
    assert_eq!(size_of::<Setpoint>(), 3 * 8);

    let actuation = Actuation {
        seq: n.u(),
        u_alpha_beta_v: n.f2(),
        duty_abc: [n.f(), n.f(), n.f()],
        t_ctrl_rx_ns: n.u(),
        t_ctrl_tx_ns: n.u(),
        ekf_ns: n.u(),
        feedback_ns: n.u(),
        preparation_ns: n.u(),
        qp_iterations: n.u(),
        status: n.u(),
    };
    let words = actuation.value_bits();
    assert_each_field_once(&words, 8);
    // The instants and durations are not in it; changing them changes nothing.
    let retimed = Actuation {
        t_ctrl_rx_ns: 0,
        t_ctrl_tx_ns: 0,
        ekf_ns: 0,
        feedback_ns: 0,
        preparation_ns: 0,
        ..actuation
    };
    assert_eq!(retimed.value_bits(), words);

    let state = ControllerState {
        seq: n.u(),
        i_meas_dq_a: n.f2(),
        psi_est_dq_wb: n.f2(),
        v_est_dq_v: n.f2(),
        i_ref_dq_a: n.f2(),
        psi_ref_dq_wb: n.f2(),
        u_ref_dq_v: n.f2(),
        u_cmd_dq_v: n.f2(),
        omega_el_rad_s: n.f(),
        u_dc_v: n.f(),
        qp_status: n.u(),
        qp_iterations: n.u(),
    };
    assert_each_field_once(&state.value_bits(), 19);
    assert_eq!(size_of::<ControllerState>(), 19 * 8);

    let truth = PlantTruth {
        seq: n.u(),
        t_s: n.f(),
        i_dq_a: n.f2(),
        psi_dq_wb: n.f2(),
        torque_rsm_nm: n.f(),
        torque_load_nm: n.f(),
        omega_m_rad_s: n.f(),
        theta_m_rad: n.f(),
        u_dc_v: n.f(),
        u_applied_dq_v: n.f2(),
    };
    assert_each_field_once(&truth.value_bits(), 13);
    assert_eq!(size_of::<PlantTruth>(), 13 * 8);
}
