//! DC link (issue 3 item 3): the capacitor charges through the supply resistance as
//! `U_s - (U_s - u_0) exp(-t/RC)`, the diode blocks reverse current, a torque step of the
//! RSM produces the sag (10.9 V) and the recovery that `C`, `R` and the power the two
//! inverters draw predict, and with `ideal = true` the voltage is exactly constant.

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

/// The torque-step run, as the plant saw it.
struct StepRun {
    /// (t, true u_dc, measured u_dc) per period.
    trace: Vec<(f64, f64, f64)>,
    /// (t, u_dc, energy both inverters drew from the link so far) after every internal
    /// step, from t = 0 (the machine side of the link: `3/2 u . i` at the RSM terminals
    /// plus the load machine's, which are the meters' `rsm_dc_j + pmsm_dc_j`).
    internal: Vec<(f64, f64, f64)>,
    /// The time-mean DC-link voltage over the last 10 ms.
    u_mean_v: f64,
}

/// The torque-step run: 20 ms at zero torque, then 58 N*m (at speed, 157 rad/s).
fn torque_step(ideal: bool, vsi: VsiModel) -> StepRun {
    let (mut config, machine) = common::default_setup();
    // The internal steps resolve the link's ripple within a period, which the predictions
    // below are formed from: the authors' solver (ode3 at 10 us, 25 steps per period), not
    // the default's one step per period.
    config.plant.integrator = rsm_config::Integrator::BogackiShampine;
    config.plant.internal_step_s = 1e-5;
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
    let mut internal = vec![(0.0, plant.truth().u_dc_v, 0.0)];
    let periods = 2400; // 0.6 s: the speed loop settles.
    let mut window_start_s = 0.0;
    let mut u_integral = 0.0;
    for k in 0..periods {
        let in_window = k >= periods - 40;
        let (m, truth) = plant.step_observed(&applied, 157.0, &mut |s| {
            let &(t_prev, u_prev, _) = internal.last().expect("initial sample");
            if in_window {
                // Time integral of u_dc (the voltage ripples within a period).
                u_integral += 0.5 * (u_prev + s.u_dc_v) * (s.t_s - t_prev);
            }
            let e = s.energy.expect("energy meters on");
            internal.push((s.t_s, s.u_dc_v, e.rsm_dc_j + e.pmsm_dc_j));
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
            window_start_s = truth.t_s;
        }
    }
    let window_s = plant.time_s() - window_start_s;
    StepRun {
        trace,
        internal,
        u_mean_v: u_integral / window_s,
    }
}

/// The DC link predicted from the machine side alone: `C du/dt = (U_s - u)^+ / R - P(t) / u`
/// with `P(t)` the power both inverters drew over each internal step (their energy meters'
/// increment over the step, held over it), integrated by classical RK4 on the internal
/// steps. Returns the predicted voltage at every internal sample. Independent of the
/// plant's DC-link code: only the machine-side power, `C`, `R` and `U_s` enter.
fn predicted_link_voltage(internal: &[(f64, f64, f64)], u_s: f64, r: f64, c: f64) -> Vec<f64> {
    let mut u = internal[0].1;
    let mut out = vec![u];
    for w in internal.windows(2) {
        let h = w[1].0 - w[0].0;
        if h == 0.0 {
            // A sample repeated at the same instant (the switching model's interval ends).
            assert_eq!(w[1].2, w[0].2, "energy drawn in no time");
            out.push(u);
            continue;
        }
        let p = (w[1].2 - w[0].2) / h;
        let f = |u: f64| (((u_s - u) / r).max(0.0) - p / u) / c;
        let k1 = f(u);
        let k2 = f(u + 0.5 * h * k1);
        let k3 = f(u + 0.5 * h * k2);
        let k4 = f(u + h * k3);
        u += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        out.push(u);
    }
    out
}

/// The sag after the 58 N*m step and the level it recovers to, both predicted from the
/// machine side of the link (the power the two inverters draw, from their meters), `C`, `R`
/// and `U_s`, not from the supply's own power: a wrong DC-link load current (e.g. scaled)
/// or a wrong supply current makes the plant's voltage leave the prediction.
///
/// * The whole trace follows the link's ODE driven by that power, at every internal step,
///   to 1e-3 V (measured: 8e-5 V average model, 2.4e-4 V switching; what remains is the
///   power held constant over each 10 us step against the plant's stage-wise load current).
/// * The sag at the sampling instants is the README's 10.9 V (within 0.3 V); its minimum
///   between them (the switching model ripples within a period) is the prediction's (within
///   1e-3 V).
///   At the minimum `du/dt` changes sign, so the supply current there lies between the load
///   currents just before and just after it (they differ where the duties change, at a
///   period boundary): `u_min` lies between `u (U_s - u) / R = P` for the power of the
///   internal steps before and after the minimum (to 0.01 V), the quasi-static link.
/// * The recovered level: over the last 10 ms (speed loop settled) the supply delivers the
///   inverters' mean power plus the capacitor's energy change, `P_s`, and the mean voltage is
///   `u = (U_s + sqrt(U_s^2 - 4 R P_s)) / 2` (the variance term `var(u) / R` of
///   `mean(u (U_s - u)) / R` is below 1e-2 W: 1e-5 V), to 1e-3 V.
#[test]
fn torque_step_sags_and_recovers_consistently_with_r() {
    let (config, _) = common::default_setup();
    let (u_s, r, c) = (
        config.plant.dc_link.supply_voltage_v,
        config.plant.dc_link.source_resistance_ohm,
        config.plant.dc_link.capacitance_f,
    );
    for vsi in [VsiModel::Average, VsiModel::Switching] {
        let run = torque_step(false, vsi);
        let (t_min, u_min) =
            run.trace.iter().fold(
                (0.0, f64::INFINITY),
                |acc, &(t, u, _)| if u < acc.1 { (t, u) } else { acc },
            );
        // Against the machine-side prediction, at every internal step.
        let predicted = predicted_link_voltage(&run.internal, u_s, r, c);
        assert!(predicted.iter().all(|u| u.is_finite()));
        let worst = run
            .internal
            .iter()
            .zip(&predicted)
            .map(|(&(_, u, _), p)| (u - p).abs())
            .fold(0.0, f64::max);
        let (k_min, u_min_internal) =
            run.internal
                .iter()
                .enumerate()
                .fold(
                    (0, f64::INFINITY),
                    |acc, (k, &(_, u, _))| {
                        if u < acc.1 { (k, u) } else { acc }
                    },
                );
        let u_min_predicted = predicted.iter().copied().fold(f64::INFINITY, f64::min);
        // Quasi-static at the minimum: the inverters' power over the steps before and after
        // it (the duties change at period boundaries, so the load current may jump there).
        let power = |k: usize| {
            // The internal step ending at sample k + 1 (skipping repeated instants).
            let b = run.internal[k + 1];
            let a = run.internal[..=k]
                .iter()
                .rev()
                .find(|a| a.0 < b.0)
                .expect("an earlier sample");
            (b.2 - a.2) / (b.0 - a.0)
        };
        let quasi_static = |p: f64| 0.5 * (u_s + (u_s * u_s - 4.0 * r * p).sqrt());
        let (p_before, p_after) = (power(k_min - 1), power(k_min));
        let (u_qs_before, u_qs_after) = (quasi_static(p_before), quasi_static(p_after));
        // The recovered level from the inverters' power over the last 10 ms (40 periods).
        let n = run.internal.len();
        let window = run
            .internal
            .iter()
            .rposition(|&(t, ..)| t <= run.trace[run.trace.len() - 41].0 + 1e-12)
            .expect("window start");
        let (start, end) = (run.internal[window], run.internal[n - 1]);
        let window_s = end.0 - start.0;
        let capacitor_j = 0.5 * c * (end.1 * end.1 - start.1 * start.1);
        let supply_power_w = (end.2 - start.2 + capacitor_j) / window_s;
        let u_expected = 0.5 * (u_s + (u_s * u_s - 4.0 * r * supply_power_w).sqrt());
        let sag = u_s - u_min;
        println!(
            "{vsi:?}: sag {sag:.3} V to {u_min:.3} V (period samples) at t = {t_min:.4} s (step at \
             0.02 s), {:.3} V between them; predicted from the inverters' power {:.3} V, quasi-static at the minimum \
             [{:.3}, {:.3}] V ({p_before:.0} W before, {p_after:.0} W after); largest deviation from the prediction {worst:.2e} V; \
             final (10 ms mean) {:.4} V with the supply delivering {supply_power_w:.1} W \
             (expected {u_expected:.4} V)",
            u_s - u_min_internal,
            u_s - u_min_predicted,
            u_s - u_qs_after,
            u_s - u_qs_before,
            run.u_mean_v
        );
        assert!(
            worst < 1e-3,
            "{vsi:?}: u_dc leaves the prediction by {worst} V"
        );
        assert!(
            (sag - 10.9).abs() < 0.3,
            "{vsi:?}: sag {sag} V, the README's 10.9 V"
        );
        assert!(
            (u_min_internal - u_min_predicted).abs() < 1e-3,
            "{vsi:?}: sag to {u_min_internal} V, predicted {u_min_predicted} V"
        );
        assert!(
            u_min_internal > u_qs_before - 0.01 && u_min_internal < u_qs_after + 0.01,
            "{vsi:?}: sag to {u_min_internal} V, quasi-static [{u_qs_before}, {u_qs_after}] V"
        );
        assert!(
            t_min > 0.02 && t_min < 0.1,
            "the sag follows the step: {t_min} s"
        );
        assert!(
            (run.u_mean_v - u_expected).abs() < 1e-3,
            "{vsi:?}: recovered level {} vs {u_expected}",
            run.u_mean_v
        );
        assert!(
            u_s - run.u_mean_v < 0.25 * (u_s - u_min),
            "recovery from the sag"
        );
    }
}

#[test]
fn ideal_link_is_exactly_constant() {
    for vsi in [VsiModel::Average, VsiModel::Switching] {
        let run = torque_step(true, vsi);
        assert!(
            run.trace.iter().all(|&(_, u, m)| u == 556.0 && m == 556.0),
            "{vsi:?}"
        );
    }
}
