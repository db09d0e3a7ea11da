//! The lockstep loop of `rsm_hil::simulation`: same inputs, same bits; the cycle indices
//! and setpoints of every record; and the one-period actuation delay (eq. 11): the
//! actuation answering measurement k is what the plant applies over period k+1.

mod simulate_support;

use rsm_config::{ControllerKind, StartMode, VsiModel};
use rsm_hil::simulation::{Simulation, SimulationRun, setpoint_at};
use simulate_support::{config, custom_scenario, machine};

/// 14.5 -> 58 N*m (the paper's hardest step) in 50 ms segments, at speed.
fn run(kind: ControllerKind, vsi: VsiModel) -> SimulationRun {
    let mut config = config(kind, vsi);
    config.plant.start.mode = StartMode::AtSpeed;
    let scenario = custom_scenario("step-58", 157.0, 0.05, &[14.5, 58.0]);
    Simulation::new(&config, &machine(), scenario)
        .expect("simulation")
        .run()
        .expect("simulate")
}

#[test]
fn same_inputs_give_the_same_bits() {
    for kind in [ControllerKind::Nmpc, ControllerKind::Pi] {
        for vsi in [VsiModel::Average, VsiModel::Switching] {
            let a = run(kind, vsi);
            let b = run(kind, vsi);
            assert_eq!(a.records.len(), 400);
            assert_eq!(a.records.len(), b.records.len());
            for (k, (ra, rb)) in a.records.iter().zip(&b.records).enumerate() {
                assert_eq!(ra.bits(), rb.bits(), "{kind:?} {vsi:?}: cycle {k} differs");
            }
        }
    }
}

#[test]
fn records_are_cycles_in_order_with_the_scenario_setpoint() {
    let run = run(ControllerKind::Nmpc, VsiModel::Average);
    for (k, r) in run.records.iter().enumerate() {
        let k = k as u64;
        assert_eq!(r.measurement.seq, k);
        assert_eq!(r.truth.seq, k);
        assert_eq!(r.actuation.seq, k);
        assert_eq!(r.state.seq, k);
        assert_eq!(r.setpoint, setpoint_at(&run.scenario, k, run.period_s));
        assert_eq!(r.t_s(), k as f64 * run.period_s);
        assert_eq!(
            r.setpoint.torque_ref_nm,
            run.scenario.torque_ref_at(r.t_s())
        );
        assert_eq!(r.setpoint.speed_ref_rad_s, 157.0);
    }
    assert_eq!(run.records[199].setpoint.torque_ref_nm, 14.5);
    assert_eq!(run.records[200].setpoint.torque_ref_nm, 58.0);
}

/// With the average inverter, the mean rotor-frame voltage over period k+1 (reported by
/// the plant at t_{k+2}) has the magnitude of the alpha-beta reference of actuation k,
/// scaled by the rotation over the period, sinc(omega_el T_s / 2). A delay of zero or two
/// periods does not fit.
#[test]
fn actuation_k_is_applied_over_period_k_plus_1() {
    let run = run(ControllerKind::Nmpc, VsiModel::Average);
    let pole_pairs = f64::from(machine().rsm.pole_pairs);
    let r = &run.records;
    let mismatch = |delay: usize| {
        (1..r.len() - 3)
            .filter(|&k| !r[k].inverter_hexagon_limited())
            .map(|k| {
                let applied = &r[k + 1 + delay].truth;
                let omega_el =
                    pole_pairs * 0.5 * (r[k + 1].truth.omega_m_rad_s + applied.omega_m_rad_s);
                let half_angle = 0.5 * omega_el * run.period_s;
                let scale = half_angle.sin() / half_angle;
                let u_ab = r[k].actuation.u_alpha_beta_v;
                let expected = scale * u_ab[0].hypot(u_ab[1]);
                let got = applied.u_applied_dq_v[0].hypot(applied.u_applied_dq_v[1]);
                (got - expected).abs()
            })
            .fold(0.0, f64::max)
    };
    let (early, exact, late) = (mismatch(0), mismatch(1), mismatch(2));
    assert!(exact < 1e-3, "one-period delay: mismatch {exact} V");
    assert!(
        early > 1.0 && late > 1.0,
        "other delays fit too: {early} V, {late} V"
    );
}
