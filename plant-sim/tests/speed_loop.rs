//! The load machine's speed loop as the authors' (authors-simulation.md §3.6: their gains,
//! limits and filters, `plant.load_machine.torque_feedforward = false`, the default; the
//! feed-forward is tested in `torque_feedforward.rs`): from standstill it spins the rig up
//! to 157 rad/s within the first 0.25 s
//! segment (the authors' scenario), holds it within 1 % before the torque steps, and
//! brings it back within 1 % after the paper's torque steps to 58 N*m (produced by the flux
//! tracker at the MTPA current, through the average inverter), settling before the next
//! segment where these gains allow it. The speed excursion during each step is printed:
//! with the authors' gains (speed P gain 1.54 A s/rad = 2.6 N m s/rad at the shaft, 8 + 5 ms
//! of feedback filtering) it is far above 1 % (see the crate README).
//!
//! The whole speed trace, from standstill, is checked against an independent reference:
//! the load machine, its speed **and current** loop and the shaft written out here from
//! §3.6 (see [`reference_speed`]: current PIs with the back-EMF feed-forward through LPF3,
//! the ±350 V and disk limits, the voltage held in the stator frame over the next period,
//! the current limit and both anti-windups), driven by the plant's own RSM torque at each of
//! its integration steps. The reference is the same physics as the plant, integrated
//! differently, so its speed must agree to the integration's accuracy:
//!
//! * the plant integrates by Bogacki-Shampine, the reference by RK4, both at the plant's
//!   10 us step (`ω_el h` = 0.005 rad at speed): their difference is below 1e-6 rad/s
//!   (measured 4e-7 rad/s over the spin-up, where the RSM torque is zero);
//! * the RSM torque enters the reference linearly interpolated between the plant's steps,
//!   whose stages see it exactly: an error `h²/12 · d²m/dt²` of the torque's integral per
//!   step, which the loop turns into a speed error like a load torque (largest after the
//!   58 N*m step, at the excursion's peak). It scales with the square of the interpolation
//!   interval: the test also drives the reference with the torque interpolated over whole
//!   periods (25 steps), where the difference is 0.030 rad/s, and 0.030 / 25² = 4.8e-5 rad/s
//!   is what remains at the step (measured: 4.8e-5 rad/s).
//!
//! The bound is 1e-4 rad/s (6e-5 % of 157 rad/s; twice that prediction), and the difference
//! with the torque over whole periods must be at least 300 times that at the step (the h²
//! law gives 625): a modelling difference does not shrink with the interpolation interval.
//! Either catches a 5 % error of the load machine's q-current gain (0.12 rad/s) or of
//! LPF3's time constant (0.046 rad/s), which the former 1 % bound (1.57 rad/s, against an
//! ideal first-order current loop that left 1.52 rad/s) did not.

mod common;

use nalgebra::Vector2;
use rsm_plant::Plant;
use rsm_plant::lpf::TustinLpf;

/// The PI of §3.6 with the authors' anti-windup: output `k_p e + I`, Forward Euler
/// `I += k_i T_s e` only when the previous output was unsaturated.
struct Pi {
    kp: f64,
    ki_ts: f64,
    integral: f64,
    previous_unsaturated: bool,
}

impl Pi {
    fn new(kp: f64, ki: f64, period_s: f64) -> Self {
        Self {
            kp,
            ki_ts: ki * period_s,
            integral: 0.0,
            previous_unsaturated: true,
        }
    }

    fn output(&self, e: f64) -> f64 {
        self.kp * e + self.integral
    }

    fn advance(&mut self, e: f64, saturated: bool) {
        if self.previous_unsaturated {
            self.integral += self.ki_ts * e;
        }
        self.previous_unsaturated = !saturated;
    }
}

/// The load machine, its controller and the shaft as §3.6 describes them, written out here
/// with the authors' values (checked against the configuration in [`paper_segments`]),
/// from standstill, driven by the RSM torque `rsm_torque_nm` at the end of each of the
/// `steps_per_period` integration steps per period (linearly interpolated within a step);
/// returns the shaft speed at the end of each period.
///
/// * per period at the sampling instant: LPF1 on the reference, `ω_meas =
///   LPF2(LPF4(n_p ω)/n_p)`, `ω̂_el = LPF3(LPF4(n_p ω))`; speed PI to `i_q*` within ±56 A;
///   current PIs (6.7 V/A, 300 V/(A s)) on the sampled rotor-frame current, `i_d* = 0`,
///   plus the back-EMF feed-forward `ω̂_el [-L i_q; ψ_PM + L i_d]` (each component within
///   ±350 V), the sum projected onto the disk `u_dc/√3` (the anti-windup flag);
/// * that voltage is held in the stator frame over the next period (the 1.5-period
///   delay), at the angle `n_p θ + T_s ω̂_el` of the sampling instant: in the rotor frame it
///   turns back by the angle the rotor travels;
/// * PMSM `L di/dt = u - R i - ω_el J (L i + [ψ_PM; 0])`, torque `3/2 n_p ψ_PM i_q`, shaft
///   `J dω/dt = m_rsm + m_pmsm`, integrated by RK4 with `steps_per_period` steps per period.
fn reference_speed(rsm_torque_nm: &[f64], steps_per_period: usize, period_s: f64) -> Vec<f64> {
    let (n_p, psi_pm, l, r) = (3.0, 0.3753, 3.35e-3, 0.15);
    let (kp_i, ki_i, u_ff_limit, u_disk) = (6.7, 300.0, 350.0, 556.0 / 3f64.sqrt());
    let (kp, ki, i_limit, inertia) = (1.54, 15.4, 56.0, 0.0352);
    let k_t = 1.5 * n_p * psi_pm;
    let mut lpf_ref = TustinLpf::new(0.025, period_s, f64::INFINITY);
    let mut lpf_pre = TustinLpf::new(0.008, period_s, f64::INFINITY);
    let mut lpf_fb = TustinLpf::new(0.005, period_s, f64::INFINITY);
    let mut lpf_el = TustinLpf::new(0.0025, period_s, f64::INFINITY);
    let mut speed_pi = Pi::new(kp, ki, period_s);
    let (mut pi_d, mut pi_q) = (Pi::new(kp_i, ki_i, period_s), Pi::new(kp_i, ki_i, period_s));
    // State: [i_d, i_q, ω, θ_el]; the voltage (rotor frame at its angle) of this period.
    let mut x = [0.0f64; 4];
    let (mut applied_u, mut applied_angle) = ([0.0f64; 2], 0.0f64);
    let sub = steps_per_period;
    let h = period_s / sub as f64;
    let periods = rsm_torque_nm.len() / sub;
    let mut out = Vec::with_capacity(periods);
    for k in 0..periods {
        // The controller at the sampling instant.
        let [i_d, i_q, omega, theta_el] = x;
        let w_ref = lpf_ref.update(157.0);
        let pre = lpf_pre.update(n_p * omega);
        let w_meas = lpf_fb.update(pre / n_p);
        let w_el_hat = lpf_el.update(pre);
        let e = w_ref - w_meas;
        let i_q_unsat = speed_pi.output(e);
        let i_q_ref = i_q_unsat.clamp(-i_limit, i_limit);
        speed_pi.advance(e, i_q_ref != i_q_unsat);
        let (e_d, e_q) = (-i_d, i_q_ref - i_q);
        let u_d = (-w_el_hat * l * i_q).clamp(-u_ff_limit, u_ff_limit) + pi_d.output(e_d);
        let u_q = (w_el_hat * (psi_pm + l * i_d)).clamp(-u_ff_limit, u_ff_limit) + pi_q.output(e_q);
        let magnitude = u_d.hypot(u_q);
        let saturated = magnitude > u_disk;
        let scale = if saturated { u_disk / magnitude } else { 1.0 };
        pi_d.advance(e_d, saturated);
        pi_q.advance(e_q, saturated);
        let command = ([scale * u_d, scale * u_q], theta_el + period_s * w_el_hat);
        // The period, with the voltage commanded one period earlier.
        for n in 0..sub {
            let j = k * sub + n;
            let m_start = if j == 0 { 0.0 } else { rsm_torque_nm[j - 1] };
            let m_end = rsm_torque_nm[j];
            let derivative = |x: &[f64; 4], s: f64| {
                let (sin, cos) = (applied_angle - x[3]).sin_cos();
                let u = [
                    cos * applied_u[0] - sin * applied_u[1],
                    sin * applied_u[0] + cos * applied_u[1],
                ];
                let omega_el = n_p * x[2];
                let m_rsm = m_start + s * (m_end - m_start);
                [
                    (u[0] - r * x[0] + omega_el * l * x[1]) / l,
                    (u[1] - r * x[1] - omega_el * (l * x[0] + psi_pm)) / l,
                    (m_rsm + k_t * x[1]) / inertia,
                    omega_el,
                ]
            };
            {
                let add =
                    |a: &[f64; 4], b: &[f64; 4], c: f64| std::array::from_fn(|j| a[j] + c * b[j]);
                let k1 = derivative(&x, 0.0);
                let k2 = derivative(&add(&x, &k1, h / 2.0), 0.5);
                let k3 = derivative(&add(&x, &k2, h / 2.0), 0.5);
                let k4 = derivative(&add(&x, &k3, h), 1.0);
                x = std::array::from_fn(|j| {
                    x[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
                });
            }
        }
        (applied_u, applied_angle) = command;
        out.push(x[2]);
    }
    out
}

/// (time, speed, RSM torque, load torque) per period.
type Trace = Vec<(f64, f64, f64, f64)>;

/// Runs the paper's first four segments (0, 29, 14.5, 58 N*m, 0.25 s each, the last one
/// held to 1.5 s) from standstill with the authors' speed loop and returns the trace per
/// period and the RSM torque (eq. 2 from the plant's flux and current) after each of the
/// plant's integration steps.
fn paper_segments() -> (Trace, Vec<f64>) {
    let (mut config, machine) = common::default_setup();
    // The reference loop below reads the RSM torque after each internal step (interpolated
    // within a period, an h^2 check against whole periods): the authors' solver (ode3 at
    // 10 us, 25 steps per period), not the default's one step per period.
    config.plant.integrator = rsm_config::Integrator::BogackiShampine;
    config.plant.internal_step_s = 1e-5;
    // The authors' loop: without the torque feed-forward (stated, not left to the default).
    config.plant.load_machine.torque_feedforward = false;
    // The reference writes out the authors' values: the configuration must hold them.
    let (lm, pm) = (&config.plant.load_machine, &machine.pmsm_load_machine);
    assert_eq!(
        [
            lm.current_kp_v_per_a,
            lm.current_ki_v_per_a_s,
            lm.feedforward_voltage_limit_v,
            lm.speed_kp_a_s_per_rad,
            lm.speed_ki_a_per_rad,
            lm.q_current_limit_a,
            lm.speed_ref_filter_time_constant_s,
            lm.speed_measurement_filter_time_constant_s,
            lm.speed_feedback_filter_time_constant_s,
            lm.feedforward_speed_filter_time_constant_s,
        ],
        [
            6.7, 300.0, 350.0, 1.54, 15.4, 56.0, 0.025, 0.008, 0.005, 0.0025
        ],
        "load-machine control"
    );
    assert_eq!(
        [
            f64::from(pm.pole_pairs),
            pm.stator_resistance_ohm,
            pm.stator_inductance_h,
            pm.permanent_magnet_flux_wb,
        ],
        [3.0, 0.15, 3.35e-3, 0.3753],
        "load machine"
    );
    assert!(config.plant.dc_link.ideal && config.plant.dc_link.supply_voltage_v == 556.0);
    assert!(!config.plant.shaft.friction && config.plant.shaft.total_inertia_kg_m2.is_none());
    assert!((machine.shaft.total_inertia_kg_m2 - 0.0352).abs() < 1e-12);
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
    let mut fine = Vec::new();
    let n_p = f64::from(machine.rsm.pole_pairs);
    let periods = (1.5 / period).round() as usize;
    for _ in 0..periods {
        let (_m, truth) = plant.step_observed(&applied, 157.0, &mut |s| {
            fine.push(1.5 * n_p * (s.psi_dq_wb.x * s.i_dq_a.y - s.psi_dq_wb.y * s.i_dq_a.x));
        });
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
    (trace, fine)
}

#[test]
fn spin_up_hold_and_recovery_through_the_torque_steps() {
    let (trace, fine) = paper_segments();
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
    // Against the reference loop, driven by the plant's RSM torque at each of its steps,
    // and (to show the difference is the torque's interpolation) at the end of each period.
    let period = trace[1].0 - trace[0].0;
    let sub = fine.len() / trace.len();
    assert_eq!(sub * trace.len(), fine.len(), "whole steps per period");
    let per_period: Vec<f64> = (0..fine.len())
        .map(|j| {
            let (k, s) = (j / sub, (j % sub + 1) as f64 / sub as f64);
            let m_start = if k == 0 { 0.0 } else { trace[k - 1].2 };
            m_start + s * (trace[k].2 - m_start)
        })
        .collect();
    let worst_against = |reference: &[f64]| {
        trace
            .iter()
            .zip(reference)
            .map(|(&(t, w, ..), w_ref)| ((w - w_ref).abs(), t))
            .fold((0.0, 0.0), |best, d| if d.0 > best.0 { d } else { best })
    };
    let (worst, t_worst) = worst_against(&reference_speed(&fine, sub, period));
    let (worst_period, t_worst_period) = worst_against(&reference_speed(&per_period, sub, period));
    println!(
        "largest speed difference to the reference loop from standstill: {worst:.2e} rad/s \
         at {t_worst:.4} s; with the RSM torque interpolated over whole periods: \
         {worst_period:.2e} rad/s at {t_worst_period:.4} s (ratio {:.0}, h^2 law {})",
        worst_period / worst,
        sub * sub
    );
    assert!(
        worst < 1e-4,
        "speed differs from the reference loop by {worst} rad/s at {t_worst} s"
    );
    assert!(
        worst_period > 300.0 * worst,
        "the difference does not shrink with the torque's interpolation interval: \
         {worst_period} rad/s over periods, {worst} rad/s over steps"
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
