//! The load machine's speed loop as the authors' (authors-simulation.md §3.6: their gains,
//! limits and filters, `plant.load_machine.torque_feedforward = false`, the default; the
//! feed-forward is tested in `torque_feedforward.rs`): from standstill it spins the rig up
//! to 157 rad/s within the first 0.25 s
//! segment (the authors' scenario), holds it within 1 % before the torque steps, and
//! brings it back within 1 % after the paper's torque steps to 58 N*m (produced by the flux
//! tracker at the MTPA current, through the average inverter), settling before the next
//! segment where these gains allow it. The speed excursion during each step is printed:
//! with the authors' gains (speed P gain 1.54 A s/rad = 2.6 N m s/rad at the shaft, 8 + 5 ms
//! of feedback filtering) it is far above 1 % (see the crate README). The whole speed
//! trace is checked against an independent reference: the same speed loop written out here
//! with an ideal first-order current loop (time constant L/k_p), driven by the plant's own
//! RSM torque.

mod common;

use nalgebra::Vector2;
use rsm_plant::Plant;
use rsm_plant::lpf::TustinLpf;

/// The speed loop of authors-simulation.md §3.6 with an ideal current loop: per period,
/// LPF1 on the reference, LPF2(LPF4(n_p w)/n_p) on the speed, PI with the authors'
/// anti-windup, i_q following its reference one period later through a first-order lag
/// `L/k_p`, shaft `J dw/dt = m_rsm + 3/2 n_p psi_pm i_q`.
fn reference_speed(rsm_torque_nm: &[f64], period_s: f64) -> Vec<f64> {
    let (n_p, psi_pm, l, kp_i) = (3.0, 0.3753, 3.35e-3, 6.7);
    let (kp, ki, limit, inertia) = (1.54, 15.4, 56.0, 0.0352);
    let k_t = 1.5 * n_p * psi_pm;
    let mut lpf_ref = TustinLpf::new(0.025, period_s, f64::INFINITY);
    let mut lpf_pre = TustinLpf::new(0.008, period_s, f64::INFINITY);
    let mut lpf_fb = TustinLpf::new(0.005, period_s, f64::INFINITY);
    let lag = 1.0 - (-period_s * kp_i / l).exp();
    let (mut omega, mut integral, mut unsaturated) = (0.0, 0.0, true);
    let (mut i_q, mut i_q_ref_prev) = (0.0, 0.0);
    let mut out = Vec::with_capacity(rsm_torque_nm.len());
    for &m_rsm in rsm_torque_nm {
        let w_ref = lpf_ref.update(157.0);
        let w_meas = lpf_fb.update(lpf_pre.update(n_p * omega) / n_p);
        let e = w_ref - w_meas;
        let u = kp * e + integral;
        let i_q_ref = u.clamp(-limit, limit);
        if unsaturated {
            integral += ki * period_s * e;
        }
        unsaturated = i_q_ref == u;
        // Over the period: the shaft with the current of the period, then the lag.
        omega += period_s * (m_rsm + k_t * i_q) / inertia;
        i_q += lag * (i_q_ref_prev - i_q);
        i_q_ref_prev = i_q_ref;
        out.push(omega);
    }
    out
}

/// Runs the paper's first four segments (0, 29, 14.5, 58 N*m, 0.25 s each, the last one
/// held to 1.5 s) from standstill with the authors' speed loop and returns (time, speed,
/// RSM torque, load torque) per period.
fn paper_segments() -> Vec<(f64, f64, f64, f64)> {
    let (mut config, machine) = common::default_setup();
    // The authors' loop: without the torque feed-forward (stated, not left to the default).
    config.plant.load_machine.torque_feedforward = false;
    let mut plant = Plant::new(&config, &machine, 157.0).expect("plant builds");
    let period = plant.period_s();
    let mut tracker = common::FluxTracker::new(&machine, period);
    let torques = [0.0, 29.0, 14.5, 58.0];
    let currents: Vec<Vector2<f64>> = torques
        .iter()
        .map(|&m| common::mtpa_current_a(&machine, m))
        .collect();
    let mut applied = common::zero_actuation();
    let mut pending = tracker.actuation(&plant.truth(), &currents[0]);
    let mut trace = Vec::new();
    let periods = (1.5 / period).round() as usize;
    for _ in 0..periods {
        let (_m, truth) = plant.step(&applied, 157.0);
        let segment = ((truth.t_s / 0.25).floor() as usize).min(3);
        applied = pending;
        pending = tracker.actuation(&truth, &currents[segment]);
        trace.push((
            truth.t_s,
            truth.omega_m_rad_s,
            truth.torque_rsm_nm,
            truth.torque_load_nm,
        ));
    }
    trace
}

#[test]
fn spin_up_hold_and_recovery_through_the_torque_steps() {
    let trace = paper_segments();
    let band = |t0: f64, t1: f64| {
        trace.iter().filter(|(t, ..)| *t >= t0 && *t < t1).fold(
            (f64::INFINITY, f64::NEG_INFINITY),
            |(lo, hi), (_, w, ..)| (lo.min(*w), hi.max(*w)),
        )
    };
    for (start, label) in [(0.25, "0 -> 29"), (0.5, "29 -> 14.5"), (0.75, "14.5 -> 58")] {
        let (lo, hi) = band(start, start + 0.25);
        println!(
            "torque step {label} N*m at {start} s: speed range [{lo:.2}, {hi:.2}] rad/s \
             ({:+.2} % / {:+.2} % of 157)",
            100.0 * (lo / 157.0 - 1.0),
            100.0 * (hi / 157.0 - 1.0)
        );
    }
    // Against the reference loop, driven by the plant's RSM torque.
    let period = trace[1].0 - trace[0].0;
    let torque: Vec<f64> = trace.iter().map(|&(_, _, m, _)| m).collect();
    let reference = reference_speed(&torque, period);
    // From 0.2 s on: during the spin-up the current is limited and the feed-forward lags
    // the back EMF, which the ideal current loop of the reference does not have.
    let worst = trace
        .iter()
        .zip(&reference)
        .filter(|&(&(t, ..), _)| t >= 0.2)
        .map(|(&(_, w, ..), w_ref)| (w - w_ref).abs())
        .fold(0.0, f64::max);
    println!("largest speed difference to the reference loop: {worst:.3} rad/s");
    assert!(
        worst < 0.01 * 157.0,
        "speed differs from the reference loop by {worst} rad/s"
    );
    let within = |(lo, hi): (f64, f64)| lo > 0.99 * 157.0 && hi < 1.01 * 157.0;
    // Spin-up: in the band from 0.2 s on, through the end of the zero-torque segment.
    assert!(within(band(0.2, 0.25)), "spin-up: {:?}", band(0.2, 0.25));
    // After the step to 58 N*m, held for 0.75 s, the speed is back in the band.
    assert!(
        within(band(1.2, 1.5)),
        "after the 58 N*m step: {:?}",
        band(1.2, 1.5)
    );
    // The step to 58 N*m happened and the load machine holds it at the end.
    let &(_, speed, torque_rsm, torque_load) = trace.last().expect("trace");
    assert!(torque_rsm > 56.0, "RSM torque {torque_rsm}");
    assert!((torque_rsm + torque_load).abs() < 0.01 * torque_rsm);
    assert!((speed - 157.0).abs() < 0.002 * 157.0, "final speed {speed}");
}
