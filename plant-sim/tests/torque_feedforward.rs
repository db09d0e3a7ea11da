//! The speed excursion through the paper's 58 N*m torque step, without and with the
//! load machine's optional torque feed-forward (`plant.load_machine.torque_feedforward`).
//!
//! * Off (the authors' speed loop, §3.6): the excursion is predicted independently of the
//!   plant code from the loop's **linearised continuous-time dynamics** (below: shaft, the
//!   three measurement filters as first-order lags with their one-sample output delays as
//!   pure delays, the speed PI, the PMSM q-axis current loop with its PI, back-EMF
//!   feed-forward through its own filters and the 1.5-period actuation delay), driven by
//!   the plant's own RSM torque. The simulated peak must match the prediction to 3 %
//!   (the sampled loop differs from the continuous one by the Tustin warping, the
//!   zero-order hold approximated as half a period of delay and the Forward-Euler
//!   integrators: each well below 1 % at the loop's ~30 rad/s bandwidth and 250 us
//!   sampling; the 3 % also holds the first-order-in-time fine-step integration of the
//!   prediction).
//! * On: the speed stays within 1 % of 157 rad/s through the step (at speed, and in the
//!   paper's scenario from standstill through 0, 29, 14.5, 58, 0, -58 N*m).

mod common;

use nalgebra::Vector2;
use rsm_config::{Config, StartMode};
use rsm_machine::fem::MachineData;
use rsm_plant::Plant;

/// (t, speed, RSM torque) per period.
type Trace = Vec<(f64, f64, f64)>;

/// Runs the plant with the flux tracker following the MTPA current of `torque_at(t)`.
fn run(
    config: &Config,
    machine: &MachineData,
    duration_s: f64,
    torque_at: impl Fn(f64) -> f64,
) -> Trace {
    let mut plant = Plant::new(config, machine, 157.0).expect("plant builds");
    let period = plant.period_s();
    let mut tracker = common::FluxTracker::new(machine, period);
    let mut current_for = {
        let mut cache: Vec<(f64, Vector2<f64>)> = Vec::new();
        move |m: f64| {
            if let Some(&(_, i)) = cache.iter().find(|(t, _)| *t == m) {
                return i;
            }
            let i = common::mtpa_current_a(machine, m);
            cache.push((m, i));
            i
        }
    };
    let mut applied = common::zero_actuation();
    let mut pending = tracker.actuation(&plant.truth(), &current_for(torque_at(0.0)));
    let mut trace = Vec::new();
    for _ in 0..(duration_s / period).round() as usize {
        let (_m, truth) = plant.step(&applied, 157.0);
        applied = pending;
        pending = tracker.actuation(&truth, &current_for(torque_at(truth.t_s)));
        trace.push((truth.t_s, truth.omega_m_rad_s, truth.torque_rsm_nm));
    }
    trace
}

/// Speed range over `[t0, t1)`.
fn band(trace: &Trace, t0: f64, t1: f64) -> (f64, f64) {
    trace
        .iter()
        .filter(|(t, ..)| *t >= t0 && *t < t1)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, w, _)| {
            (lo.min(*w), hi.max(*w))
        })
}

/// Index and value of the largest sample.
fn peak(samples: &[f64]) -> (usize, f64) {
    samples
        .iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |(k_best, best), (k, &w)| {
            if w > best { (k, w) } else { (k_best, best) }
        })
}

fn percent(w: f64) -> f64 {
    100.0 * (w / 157.0 - 1.0)
}

/// The linearised speed loop in continuous time (deviations from the operating point at
/// 157 rad/s), integrated by Forward Euler at `dt = T_s / 250`, driven by the RSM torque
/// deviation `torque_nm` (per period, linearly interpolated). Returns the speed deviation
/// at the end of each period.
///
/// * shaft: `J dω/dt = ΔM + k_t i_q`;
/// * LPF4 on `n_p ω` (8 ms), then after one period LPF2 on `LPF4 / n_p` (5 ms) and LPF3 on
///   `LPF4` (2.5 ms), each output one period late: `ω_meas`, `ω̂_el`;
/// * speed PI: `i_q* = k_p e + k_i ∫ e + i_ff`, `e = -ω_meas`, `i_ff = -ΔM / k_t` with the
///   feed-forward;
/// * current PI on the sampled current, plus the back-EMF feed-forward `ψ_PM ω̂_el`, the
///   voltage applied 1.5 periods later (next period, zero-order hold):
///   `L di_q/dt = u_q(t - 1.5 T_s) - R i_q - ψ_PM n_p ω`.
fn linear_prediction(torque_nm: &[f64], period_s: f64, feedforward: bool) -> Vec<f64> {
    let (n_p, psi_pm, l, r) = (3.0, 0.3753, 3.35e-3, 0.15);
    let (kp_i, ki_i) = (6.7, 300.0);
    let (kp, ki, inertia) = (1.54, 15.4, 0.0352);
    let (t4, t2, t3) = (0.008, 0.005, 0.0025);
    let k_t = 1.5 * n_p * psi_pm;
    const SUB: usize = 250;
    let dt = period_s / SUB as f64;
    let (delay_1, delay_u) = (SUB, SUB + SUB / 2);
    // Histories (index = step) of the delayed signals.
    let total = torque_nm.len() * SUB;
    let (mut y4_hist, mut y2_hist, mut y3_hist, mut u_hist) = (
        vec![0.0; total + 1],
        vec![0.0; total + 1],
        vec![0.0; total + 1],
        vec![0.0; total + 1],
    );
    let delayed = |hist: &[f64], n: usize, d: usize| if n >= d { hist[n - d] } else { 0.0 };
    let (mut omega, mut y4, mut y2, mut y3, mut z, mut z_i, mut i_q) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut out = Vec::with_capacity(torque_nm.len());
    for n in 0..total {
        let (k, frac) = (n / SUB, (n % SUB) as f64 / SUB as f64);
        let m_prev = if k == 0 { 0.0 } else { torque_nm[k - 1] };
        let delta_m = m_prev + frac * (torque_nm[k] - m_prev);
        y4_hist[n] = y4;
        y2_hist[n] = y2;
        y3_hist[n] = y3;
        let omega_meas = delayed(&y2_hist, n, delay_1);
        let omega_el_hat = delayed(&y3_hist, n, delay_1);
        let e = -omega_meas;
        let i_ff = if feedforward { -delta_m / k_t } else { 0.0 };
        let i_q_ref = kp * e + z + i_ff;
        let e_i = i_q_ref - i_q;
        u_hist[n] = kp_i * e_i + z_i + psi_pm * omega_el_hat;
        let u_q = delayed(&u_hist, n, delay_u);
        let d_omega = (delta_m + k_t * i_q) / inertia;
        let d_y4 = (n_p * omega - y4) / t4;
        let d_y2 = (delayed(&y4_hist, n, delay_1) / n_p - y2) / t2;
        let d_y3 = (delayed(&y4_hist, n, delay_1) - y3) / t3;
        let d_i_q = (u_q - r * i_q - psi_pm * n_p * omega) / l;
        omega += dt * d_omega;
        y4 += dt * d_y4;
        y2 += dt * d_y2;
        y3 += dt * d_y3;
        z += dt * ki * e;
        z_i += dt * ki_i * e_i;
        i_q += dt * d_i_q;
        if (n + 1) % SUB == 0 {
            out.push(omega);
        }
    }
    out
}

/// At speed, at rest at 157 rad/s, the paper's 58 N*m applied at 0.05 s.
fn step_at_speed(feedforward: bool) -> Trace {
    let (mut config, machine) = common::default_setup();
    config.plant.start.mode = StartMode::AtSpeed;
    config.plant.load_machine.torque_feedforward = feedforward;
    run(
        &config,
        &machine,
        0.45,
        |t| if t < 0.05 { 0.0 } else { 58.0 },
    )
}

#[test]
fn without_feedforward_the_excursion_matches_the_linear_prediction() {
    let trace = step_at_speed(false);
    let period = trace[1].0 - trace[0].0;
    let torque: Vec<f64> = trace.iter().map(|&(_, _, m)| m).collect();
    let predicted = linear_prediction(&torque, period, false);
    let (lo, hi) = band(&trace, 0.05, 0.45);
    let simulated: Vec<f64> = trace.iter().map(|&(_, w, _)| w - 157.0).collect();
    let (k_sim, peak_simulated) = peak(&simulated);
    let (k_pred, peak_predicted) = peak(&predicted);
    println!(
        "feed-forward off, 0 -> 58 N*m at speed: speed [{lo:.2}, {hi:.2}] rad/s \
         ({:+.2} % / {:+.2} %), peak +{peak_simulated:.3} rad/s {:.1} ms after the step; \
         linear prediction +{peak_predicted:.3} rad/s {:.1} ms after the step",
        percent(lo),
        percent(hi),
        1e3 * (period * (k_sim + 1) as f64 - 0.05),
        1e3 * (period * (k_pred + 1) as f64 - 0.05),
    );
    // The excursion is the authors' loop's, far outside the 1 % band.
    assert!(hi > 1.05 * 157.0, "peak {hi}");
    let error = (peak_simulated - peak_predicted).abs() / peak_predicted;
    assert!(
        error < 0.03,
        "simulated peak {peak_simulated} vs predicted {peak_predicted} rad/s ({:.2} %)",
        100.0 * error
    );
    // The whole trace follows the prediction (to 3 % of the peak).
    let worst = simulated
        .iter()
        .zip(&predicted)
        .map(|(s, p)| (s - p).abs())
        .fold(0.0, f64::max);
    println!("largest deviation from the prediction: {worst:.3} rad/s");
    assert!(worst < 0.03 * peak_predicted, "{worst} rad/s");
}

#[test]
fn with_feedforward_the_speed_stays_within_one_percent_at_speed() {
    let trace = step_at_speed(true);
    let period = trace[1].0 - trace[0].0;
    let torque: Vec<f64> = trace.iter().map(|&(_, _, m)| m).collect();
    let predicted = linear_prediction(&torque, period, true);
    let (lo, hi) = band(&trace, 0.0, 0.45);
    let (p_lo, p_hi) = predicted
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &w| {
            (a.min(w), b.max(w))
        });
    println!(
        "feed-forward on, 0 -> 58 N*m at speed: speed [{lo:.3}, {hi:.3}] rad/s \
         ({:+.3} % / {:+.3} %); linear prediction [{p_lo:+.3}, {p_hi:+.3}] rad/s",
        percent(lo),
        percent(hi)
    );
    assert!(
        lo > 0.99 * 157.0 && hi < 1.01 * 157.0,
        "speed range [{lo}, {hi}]"
    );
    // The step really happened and the load machine took it over.
    let &(_, _, torque_end) = trace.last().expect("trace");
    assert!(torque_end > 56.0, "RSM torque {torque_end}");
}

#[test]
fn with_feedforward_the_paper_scenario_stays_within_one_percent() {
    let (mut config, machine) = common::default_setup();
    config.plant.load_machine.torque_feedforward = true;
    let torques = [0.0, 29.0, 14.5, 58.0, 0.0, -58.0];
    let trace = run(&config, &machine, 1.5, |t| {
        torques[((t / 0.25).floor() as usize).min(torques.len() - 1)]
    });
    for (k, pair) in torques.windows(2).enumerate() {
        let start = 0.25 * (k + 1) as f64;
        let (lo, hi) = band(&trace, start, start + 0.25);
        println!(
            "feed-forward on, {} -> {} N*m at {start} s: speed [{lo:.3}, {hi:.3}] rad/s \
             ({:+.3} % / {:+.3} %)",
            pair[0],
            pair[1],
            percent(lo),
            percent(hi)
        );
    }
    // From the end of the spin-up (0.2 s, as without the feed-forward) to the end.
    let (lo, hi) = band(&trace, 0.2, 1.5);
    assert!(
        lo > 0.99 * 157.0 && hi < 1.01 * 157.0,
        "speed range [{lo}, {hi}] from 0.2 s"
    );
    let &(_, _, torque_end) = trace.last().expect("trace");
    assert!(torque_end < -56.0, "RSM torque {torque_end}");
}
