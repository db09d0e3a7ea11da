//! Sensor models at the plant boundary: current gain/offset/noise/quantisation, encoder
//! resolution and offset, speed noise, DC-link noise and quantisation, against the truth.

mod common;

use nalgebra::Vector2;
use rsm_config::StartMode;
use rsm_inverter::{abc_from_alpha_beta, alpha_beta_from_dq};
use rsm_plant::Plant;

fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

#[test]
fn measurement_errors_have_the_configured_statistics() {
    let (mut config, machine) = common::default_setup();
    config.plant.start.mode = StartMode::AtSpeed;
    let s = &mut config.plant.sensors;
    s.current_gain_error = [0.02, 0.0, -0.03];
    s.current_offset_a = [0.3, -0.2, 0.0];
    s.current_noise_std_a = 0.15;
    s.current_lsb_a = 0.01;
    s.encoder_resolution_rad = std::f64::consts::TAU / 2048.0;
    s.encoder_offset_rad = 0.1;
    s.speed_noise_std_rad_s = 0.5;
    s.dc_link_noise_std_v = 2.0;
    s.dc_link_lsb_v = 0.5;
    s.seed = 7;
    let lsb = 0.01;
    let mut plant = Plant::new(&config, &machine, 157.0).expect("plant builds");
    let mut tracker = common::FluxTracker::new(&machine, plant.period_s());
    let i_ref = common::mtpa_current_a(&machine, 29.0);
    let mut applied = common::zero_actuation();
    let mut pending = tracker.actuation(&plant.truth(), &i_ref);
    let n = 4000;
    let mut current_error: [Vec<f64>; 3] = Default::default();
    let (mut speed_error, mut dc_error) = (Vec::new(), Vec::new());
    for _ in 0..n {
        let (m, truth) = plant.step(&applied, 157.0);
        applied = pending;
        pending = tracker.actuation(&truth, &i_ref);
        let i_ab = alpha_beta_from_dq(&Vector2::from(truth.i_dq_a), 2.0 * truth.theta_m_rad);
        let i_abc = abc_from_alpha_beta(&i_ab);
        for phase in 0..3 {
            let gain = 1.0 + config.plant.sensors.current_gain_error[phase];
            current_error[phase].push(m.i_abc_a[phase] - gain * i_abc[phase]);
            let counts = m.i_abc_a[phase] / lsb;
            assert!(
                (counts - counts.round()).abs() < 1e-6,
                "current not quantised"
            );
        }
        speed_error.push(m.omega_m_rad_s - truth.omega_m_rad_s);
        dc_error.push(m.u_dc_v - truth.u_dc_v);
        assert!((m.u_dc_v / 0.5 - (m.u_dc_v / 0.5).round()).abs() < 1e-9);
        // Encoder: truncated count of (true + offset), wrapped.
        let resolution = std::f64::consts::TAU / 2048.0;
        let shifted = (truth.theta_m_rad + 0.1).rem_euclid(std::f64::consts::TAU);
        let lag = (shifted - m.theta_m_rad).rem_euclid(std::f64::consts::TAU);
        assert!(lag < resolution + 1e-12, "encoder lag {lag}");
    }
    let sigma_mean = |std: f64| 4.0 * std / (n as f64).sqrt();
    // Noise of std 0.15 A plus quantisation (LSB^2/12, negligible).
    let offsets = config.plant.sensors.current_offset_a;
    for (phase, (errors, offset)) in current_error.iter().zip(offsets).enumerate() {
        let (mean, std) = mean_std(errors);
        assert!(
            (mean - offset).abs() < sigma_mean(0.15),
            "phase {phase}: mean {mean}"
        );
        assert!((std - 0.15).abs() < 0.1 * 0.15, "phase {phase}: std {std}");
    }
    let (mean, std) = mean_std(&speed_error);
    assert!(
        mean.abs() < sigma_mean(0.5) && (std - 0.5).abs() < 0.05,
        "speed {mean} {std}"
    );
    // DC-link: std^2 = 2^2 + 0.5^2/12.
    let expected = (4.0f64 + 0.25 / 12.0).sqrt();
    let (mean, std) = mean_std(&dc_error);
    assert!(mean.abs() < sigma_mean(expected) && (std - expected).abs() < 0.1 * expected);
}
