//! DC link (issue 3 item 3): the capacitor charges through the supply resistance as
//! `U_s - (U_s - u_0) exp(-t/RC)`, the diode blocks reverse current, a torque step of the
//! RSM produces a visible sag that recovers to the level the supply resistance gives for
//! the power the supply delivers, and with `ideal = true` the voltage is exactly constant.

mod common;

use nalgebra::Vector2;
use rsm_config::{Integrator, StartMode, VsiModel};
use rsm_plant::{Plant, ShaftMode};

/// The stability polynomial `R(z)` of an explicit Runge-Kutta method of order `p` with
/// `p` stages (`p <= 4`; Bogacki-Shampine: 3, RK4: 4): one step of `y' = y/τ`, `z = h/τ`,
/// multiplies `y` by the Taylor polynomial of `exp(z)` to degree `p`.
fn stability_polynomial(z: f64, order: i32) -> f64 {
    (0..=order)
        .fold((0.0, 1.0), |(sum, term), k| {
            (sum + term, term * z / f64::from(k + 1))
        })
        .0
}

#[test]
fn capacitor_charges_with_time_constant_rc_and_the_diode_blocks() {
    for (integrator, order) in [(Integrator::BogackiShampine, 3), (Integrator::Rk4, 4)] {
        let (mut config, machine) = common::default_setup();
        config.plant.integrator = integrator;
        config.plant.dc_link.ideal = false;
        config.plant.dc_link.initial_voltage_v = 500.0;
        let (u_s, r, c) = (
            config.plant.dc_link.supply_voltage_v,
            config.plant.dc_link.source_resistance_ohm,
            config.plant.dc_link.capacitance_f,
        );
        let h = config.plant.internal_step_s;
        let z = -h / (r * c);
        // The method's local error per step is |exp(z) - R(z)| < |z|^(p+1) / (p+1)! (the
        // first omitted Taylor term, alternating series), relative to U_s - u.
        let local_error = z.abs().powi(order + 1) / (1..=order + 1).map(f64::from).product::<f64>();
        // No load: standstill, ideal speed source at zero speed, zero voltage vector: the
        // link is the linear ODE C du/dt = (U_s - u) / R.
        let mut plant = Plant::with_shaft_mode(&config, &machine, 0.0, ShaftMode::SpeedSource)
            .expect("plant builds");
        let mut worst_exact: f64 = 0.0;
        for _ in 0..40 {
            let (m, truth) = plant.step(&common::zero_actuation(), 0.0);
            // The integrator's exact discrete solution: R(z)^steps.
            let steps = (truth.t_s / h).round() as i32;
            let discrete = u_s - (u_s - 500.0) * stability_polynomial(z, order).powi(steps);
            assert!(
                (truth.u_dc_v - discrete).abs() < 1e-9,
                "{integrator:?} t = {}: {} V vs the discrete solution {discrete} V",
                truth.t_s,
                truth.u_dc_v
            );
            // Against the exact solution: at most the local errors summed.
            let exact = u_s - (u_s - 500.0) * (-truth.t_s / (r * c)).exp();
            let bound = f64::from(steps) * local_error * (u_s - 500.0);
            assert!(
                (truth.u_dc_v - exact).abs() < bound,
                "{integrator:?} t = {}: {} V vs {exact} V (bound {bound} V)",
                truth.t_s,
                truth.u_dc_v
            );
            worst_exact = worst_exact.max((truth.u_dc_v - exact).abs());
            assert_eq!(m.u_dc_v, truth.u_dc_v);
        }
        println!("{integrator:?}: largest deviation from exp(-t/RC) {worst_exact:.3e} V");
    }
    let (mut config, machine) = common::default_setup();
    config.plant.dc_link.ideal = false;
    // Above the supply voltage nothing discharges the link.
    config.plant.dc_link.initial_voltage_v = 600.0;
    let mut plant = Plant::with_shaft_mode(&config, &machine, 0.0, ShaftMode::SpeedSource)
        .expect("plant builds");
    for _ in 0..40 {
        let (_m, truth) = plant.step(&common::zero_actuation(), 0.0);
        assert_eq!(truth.u_dc_v, 600.0);
    }
}

/// The supply's energy meter (the meters are on in [`torque_step`]).
fn supply_energy_j(plant: &Plant) -> f64 {
    plant.energy().expect("energy meters on").supply_j
}

/// The torque-step run: 20 ms at zero torque, then 58 N*m. Returns (t, true u_dc,
/// measured u_dc) per period, the power the supply delivers over the last 10 ms in W and
/// the time-mean DC-link voltage over the same window.
fn torque_step(ideal: bool, vsi: VsiModel) -> (Vec<(f64, f64, f64)>, f64, f64) {
    let (mut config, machine) = common::default_setup();
    config.plant.dc_link.ideal = ideal;
    config.plant.vsi = vsi;
    config.plant.start.mode = StartMode::AtSpeed;
    config.plant.energy_meters = true;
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
            window_start = (truth.t_s, supply_energy_j(&plant));
        }
    }
    let t_end = plant.time_s();
    let window_s = t_end - window_start.0;
    let supply_power_w = (supply_energy_j(&plant) - window_start.1) / window_s;
    (trace, supply_power_w, u_integral / window_s)
}

#[test]
fn torque_step_sags_and_recovers_consistently_with_r() {
    let (config, _) = common::default_setup();
    let (u_s, r) = (
        config.plant.dc_link.supply_voltage_v,
        config.plant.dc_link.source_resistance_ohm,
    );
    for vsi in [VsiModel::Average, VsiModel::Switching] {
        let (trace, supply_power_w, u_end) = torque_step(false, vsi);
        let (t_min, u_min) =
            trace.iter().fold(
                (0.0, f64::INFINITY),
                |acc, &(t, u, _)| if u < acc.1 { (t, u) } else { acc },
            );
        // The supply delivers P = mean(u (U_s - u) / R) = u (U_s - u) / R for the mean u, i.e.
        // u = (U_s + sqrt(U_s^2 - 4 R P)) / 2 (u varies by less than 0.05 V over the window,
        // so the variance term var(u) / R is below 1e-2 W: 1e-5 V). The supply's power, not
        // the inverters' net load: the switching model's link keeps a beat of some 10 mV
        // (5 ms), so over 10 ms the capacitor's energy changes by about 1 J/s.
        let u_expected = 0.5 * (u_s + (u_s * u_s - 4.0 * r * supply_power_w).sqrt());
        println!(
            "{vsi:?}: sag to {u_min:.2} V at t = {t_min:.4} s (step at 0.02 s), final (10 ms mean) {u_end:.4} V \
             with the supply delivering {supply_power_w:.1} W (expected {u_expected:.4} V)"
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
