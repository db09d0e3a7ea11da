//! The switching inverter model against the average one (issue 3):
//!
//! * Fed the same actuation sequence (the flux tracker's, recorded on the average model;
//!   speed held at 157 rad/s, 58 N*m MTPA point), the period-averaged currents agree to
//!   better than 0.05 A (below 2 % of the ripple peak-to-peak and 0.15 % of the 36 A current),
//!   and so do the currents sampled at the period boundaries. Why they agree at all: the
//!   centre-aligned pattern makes the flux ripple `r(t) = ∫ (u_sw - u_avg) dt` vanish at the
//!   period boundaries and antisymmetric about the period centre, so its period mean is
//!   zero; what remains is second order (the 4.5 degree rotation of the rotor frame within
//!   a period, the curvature and cell kinks of the inverse map, the resistance acting on
//!   the ripple).
//! * The ripple within a period matches the prediction from the switching vectors alone
//!   (eq. 12): `Δi = L(i)^-1 T_p(φ(t))^-1 r(t)` with the differential inductance of the FEM
//!   map at the operating point, RMS difference below 15 % of its RMS (the rotation term
//!   `ω J Δψ` and the change of L within a cell are neglected in the prediction).

mod common;

use nalgebra::{Vector2, Vector3};
use rsm_config::VsiModel;
use rsm_inverter::{
    alpha_beta_from_switch_state, alpha_beta_mean_from_duty, dq_from_alpha_beta, segments_from_duty,
};
use rsm_ipc::Actuation;
use rsm_machine::FluxModel;
use rsm_plant::{InternalSample, Plant, ShaftMode};

const PERIODS: usize = 400;

fn plant(vsi: VsiModel) -> (Plant, rsm_machine::fem::MachineData) {
    let (mut config, machine) = common::default_setup();
    config.plant.vsi = vsi;
    let plant = Plant::with_shaft_mode(&config, &machine, 157.0, ShaftMode::SpeedSource)
        .expect("plant builds");
    (plant, machine)
}

/// Period-mean current by the trapezoidal rule over the internal samples of one period.
fn period_mean(
    samples: &[InternalSample],
    t0: f64,
    start: &Vector2<f64>,
    period: f64,
) -> Vector2<f64> {
    let mut integral = Vector2::zeros();
    let (mut t_prev, mut i_prev) = (t0, *start);
    for s in samples {
        integral += 0.5 * (i_prev + s.i_dq_a) * (s.t_s - t_prev);
        t_prev = s.t_s;
        i_prev = s.i_dq_a;
    }
    integral / period
}

#[test]
fn switching_agrees_with_average_and_shows_the_pwm_ripple() {
    // Record the actuation sequence on the average model.
    let (mut average, machine) = plant(VsiModel::Average);
    let period = average.period_s();
    let mut tracker = common::FluxTracker::new(&machine, period);
    let i_58 = common::mtpa_current_a(&machine, 58.0);
    let mut actuations: Vec<Actuation> = vec![common::zero_actuation()];
    let mut pending = tracker.actuation(&average.truth(), &i_58);
    let mut average_means = Vec::new();
    let mut average_samples = Vec::new();
    for k in 0..PERIODS {
        let start = Vector2::from(average.truth().i_dq_a);
        let t0 = average.time_s();
        let mut samples = Vec::new();
        let (_m, truth) = average.step_observed(&actuations[k], 157.0, &mut |s| samples.push(*s));
        average_means.push(period_mean(&samples, t0, &start, period));
        average_samples.push(Vector2::from(truth.i_dq_a));
        actuations.push(pending);
        pending = tracker.actuation(&truth, &i_58);
    }

    // Replay it on the switching model.
    let (mut switching, _) = plant(VsiModel::Switching);
    let mut worst_mean: f64 = 0.0;
    let mut worst_sample: f64 = 0.0;
    let mut ripple_period = Vec::new();
    let mut ripple_start = Vector2::zeros();
    let ripple_k = PERIODS - 50;
    for k in 0..PERIODS {
        let start = Vector2::from(switching.truth().i_dq_a);
        let t0 = switching.time_s();
        let mut samples = Vec::new();
        let (_m, truth) = switching.step_observed(&actuations[k], 157.0, &mut |s| samples.push(*s));
        if k >= 100 {
            let mean = period_mean(&samples, t0, &start, period);
            worst_mean = worst_mean.max((mean - average_means[k]).amax());
            worst_sample =
                worst_sample.max((Vector2::from(truth.i_dq_a) - average_samples[k]).amax());
        }
        if k == ripple_k {
            ripple_period = samples;
            ripple_start = start;
        }
    }

    // The ripple of period `ripple_k`, detrended between the boundary samples.
    let t0 = ripple_k as f64 * period;
    let end = ripple_period.last().expect("samples").i_dq_a;
    let simulated: Vec<(f64, Vector2<f64>)> = ripple_period
        .iter()
        .map(|s| {
            let tau = s.t_s - t0;
            (
                tau,
                s.i_dq_a - (ripple_start + (end - ripple_start) * (tau / period)),
            )
        })
        .collect();
    // Prediction from the switching vectors of the same duties.
    let duty = Vector3::from(actuations[ripple_k].duty_abc);
    let u_dc = 556.0;
    let u_mean = alpha_beta_mean_from_duty(&duty, u_dc);
    let segments = segments_from_duty(&duty);
    let flux_ripple = |tau: f64| {
        let mut r = Vector2::zeros();
        let mut t = 0.0;
        for segment in &segments {
            let length = segment.duration_ratio * period;
            let overlap = (tau - t).clamp(0.0, length);
            r += (alpha_beta_from_switch_state(segment.state, u_dc) - u_mean) * overlap;
            t += length;
        }
        r
    };
    let i_mean = average_means[ripple_k];
    let (_, inductance) = tracker.map.psi_and_jacobian(&i_mean);
    let inverse = inductance.try_inverse().expect("regular inductance");
    let theta_el0 = 2.0 * (157.0 * t0);
    let (mut err2, mut ref2, mut p2p_d, mut p2p_q) =
        (0.0, 0.0, (f64::MAX, f64::MIN), (f64::MAX, f64::MIN));
    for &(tau, di) in &simulated {
        let predicted = inverse * dq_from_alpha_beta(&flux_ripple(tau), theta_el0 + 314.0 * tau);
        err2 += (di - predicted).norm_squared();
        ref2 += predicted.norm_squared();
        p2p_d = (p2p_d.0.min(di.x), p2p_d.1.max(di.x));
        p2p_q = (p2p_q.0.min(di.y), p2p_q.1.max(di.y));
    }
    let rel = (err2 / ref2).sqrt();
    let ripple_pp = (p2p_d.1 - p2p_d.0).max(p2p_q.1 - p2p_q.0);
    println!(
        "period-mean current difference max {worst_mean:.4} A, sampled {worst_sample:.4} A; \
         ripple p-p d {:.3} A, q {:.3} A; ripple vs prediction RMS error {:.1} %",
        p2p_d.1 - p2p_d.0,
        p2p_q.1 - p2p_q.0,
        100.0 * rel
    );
    assert!(ripple_pp > 0.2, "a visible 4 kHz ripple: {ripple_pp} A");
    assert!(
        rel < 0.15,
        "ripple shape differs from the prediction by {rel}"
    );
    assert!(worst_mean < 0.05, "period means differ by {worst_mean} A");
    assert!(
        worst_sample < 0.05,
        "boundary samples differ by {worst_sample} A"
    );
}
