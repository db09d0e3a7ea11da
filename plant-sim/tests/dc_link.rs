//! DC link (issue 3 item 3): the capacitor charges through the supply resistance as
//! `U_s - (U_s - u_0) exp(-t/RC)`, the diode blocks reverse current, a torque step of the
//! RSM produces a visible sag that recovers to the level the supply resistance gives for
//! the remaining net load, and with `ideal = true` the voltage is exactly constant.

mod common;

use nalgebra::Vector2;
use rsm_config::{StartMode, VsiModel};
use rsm_plant::{Plant, ShaftMode};

#[test]
fn capacitor_charges_with_time_constant_rc_and_the_diode_blocks() {
    let (mut config, machine) = common::default_setup();
    config.plant.dc_link.ideal = false;
    config.plant.dc_link.initial_voltage_v = 500.0;
    let (u_s, r, c) = (
        config.plant.dc_link.supply_voltage_v,
        config.plant.dc_link.source_resistance_ohm,
        config.plant.dc_link.capacitance_f,
    );
    // No load: standstill, ideal speed source at zero speed, zero voltage vector.
    let mut plant = Plant::with_shaft_mode(&config, &machine, 0.0, ShaftMode::SpeedSource)
        .expect("plant builds");
    for _ in 0..40 {
        let (m, truth) = plant.step(&common::zero_actuation(), 0.0);
        let expected = u_s - (u_s - 500.0) * (-truth.t_s / (r * c)).exp();
        assert!(
            (truth.u_dc_v - expected).abs() < 1e-6,
            "t = {}: {} V vs {expected} V",
            truth.t_s,
            truth.u_dc_v
        );
        assert_eq!(m.u_dc_v, truth.u_dc_v);
    }
    // Above the supply voltage nothing discharges the link.
    config.plant.dc_link.initial_voltage_v = 600.0;
    let mut plant = Plant::with_shaft_mode(&config, &machine, 0.0, ShaftMode::SpeedSource)
        .expect("plant builds");
    for _ in 0..40 {
        let (_m, truth) = plant.step(&common::zero_actuation(), 0.0);
        assert_eq!(truth.u_dc_v, 600.0);
    }
}

/// The torque-step run: 20 ms at zero torque, then 58 N*m. Returns (t, true u_dc,
/// measured u_dc) per period, the net DC power (both inverters) over the last 10 ms in W
/// and the time-mean DC-link voltage over the same window.
fn torque_step(ideal: bool, vsi: VsiModel) -> (Vec<(f64, f64, f64)>, f64, f64) {
    let (mut config, machine) = common::default_setup();
    config.plant.dc_link.ideal = ideal;
    config.plant.vsi = vsi;
    config.plant.start.mode = StartMode::AtSpeed;
    let mut plant = Plant::new(&config, &machine, 157.0).expect("plant builds");
    let mut tracker = common::FluxTracker::new(&machine, plant.period_s());
    let i_58 = common::mtpa_current_a(&machine, 58.0);
    let mut applied = common::zero_actuation();
    let mut pending = tracker.actuation(&plant.truth(), &Vector2::zeros());
    let mut trace = Vec::new();
    let periods = 2400; // 0.6 s: the speed loop settles.
    let mut window_start = (0.0, 0.0);
    let mut u_integral = 0.0;
    let mut u_prev = (0.0, plant.truth().u_dc_v);
    for k in 0..periods {
        let in_window = k >= periods - 40;
        let (m, truth) = plant.step_observed(&applied, 157.0, &mut |s| {
            if in_window {
                // Time integral of u_dc (the voltage ripples within a period).
                u_integral += 0.5 * (u_prev.1 + s.u_dc_v) * (s.t_s - u_prev.0);
            }
            u_prev = (s.t_s, s.u_dc_v);
        });
        let i_ref = if truth.t_s >= 0.02 {
            i_58
        } else {
            Vector2::zeros()
        };
        applied = pending;
        pending = tracker.actuation(&truth, &i_ref);
        trace.push((truth.t_s, truth.u_dc_v, m.u_dc_v));
        if k == periods - 41 {
            let e = plant.energy();
            window_start = (truth.t_s, e.rsm_dc_j + e.pmsm_dc_j);
        }
    }
    let e = plant.energy();
    let t_end = plant.time_s();
    let window_s = t_end - window_start.0;
    let net_power_w = (e.rsm_dc_j + e.pmsm_dc_j - window_start.1) / window_s;
    (trace, net_power_w, u_integral / window_s)
}

#[test]
fn torque_step_sags_and_recovers_consistently_with_r() {
    let (config, _) = common::default_setup();
    let (u_s, r) = (
        config.plant.dc_link.supply_voltage_v,
        config.plant.dc_link.source_resistance_ohm,
    );
    for vsi in [VsiModel::Average, VsiModel::Switching] {
        let (trace, net_power_w, u_end) = torque_step(false, vsi);
        let (t_min, u_min) =
            trace.iter().fold(
                (0.0, f64::INFINITY),
                |acc, &(t, u, _)| if u < acc.1 { (t, u) } else { acc },
            );
        // Steady state over the window: u = U_s - R P / u, i.e. u = (U_s + sqrt(U_s^2 - 4 R P))/2
        // (u ripples by less than 0.1 V within a period, so mean(u i_s) = mean(u) mean(i_s)
        // to about 1e-5 relative).
        let u_expected = 0.5 * (u_s + (u_s * u_s - 4.0 * r * net_power_w).sqrt());
        println!(
            "{vsi:?}: sag to {u_min:.2} V at t = {t_min:.4} s (step at 0.02 s), final (10 ms mean) {u_end:.4} V \
             with net load {net_power_w:.1} W (expected {u_expected:.4} V)"
        );
        assert!(u_min < u_s - 5.0, "visible sag: {u_min} V");
        assert!(
            t_min > 0.02 && t_min < 0.1,
            "the sag follows the step: {t_min} s"
        );
        assert!(
            (u_end - u_expected).abs() < 1e-3,
            "recovered level {u_end} vs {u_expected}"
        );
        assert!(u_s - u_end < 0.25 * (u_s - u_min), "recovery from the sag");
    }
}

#[test]
fn ideal_link_is_exactly_constant() {
    for vsi in [VsiModel::Average, VsiModel::Switching] {
        let (trace, _, _) = torque_step(true, vsi);
        assert!(
            trace.iter().all(|&(_, u, m)| u == 556.0 && m == 556.0),
            "{vsi:?}"
        );
    }
}
