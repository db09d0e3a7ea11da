//! Latency of the estimation building blocks on the real-time path: one GL2 collocation
//! step of T_s (with sensitivities), one EKF update (prediction + correction), one PI law
//! sample. Each call is timed individually with `Instant` (the timer's own cost, about
//! 20-40 ns, is included); prints p50/p99/p99.9/max in ns.
//!
//! `cargo bench -p rsm-controller --bench estimation`

use std::hint::black_box;
use std::time::Instant;

use nalgebra::Vector2;
use rsm_config::{EkfConfig, NmpcConfig, PiConfig};
use rsm_controller::collocation::{Gl2Integrator, NewtonSettings, StepInputs};
use rsm_controller::ekf::Ekf;
use rsm_controller::pi::{PiGains, PiLaw, PiSchedule};
use rsm_machine::FluxModel;
use rsm_machine::fem::MachineData;
use rsm_machine::greybox::GreyBoxFile;

const T_S: f64 = 250e-6;
const SAMPLES: usize = 200_000;
const OMEGA: f64 = 314.0;

fn config_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config")
}

fn report(name: &str, mut ns: Vec<u64>) {
    ns.sort_unstable();
    let at = |q: f64| ns[((ns.len() - 1) as f64 * q).round() as usize];
    println!(
        "{name:<28} n = {:>7}  p50 {:>6} ns  p99 {:>6} ns  p99.9 {:>6} ns  max {:>8} ns",
        ns.len(),
        at(0.5),
        at(0.99),
        at(0.999),
        ns[ns.len() - 1]
    );
}

/// Current steps between the MTPA points of 14.5 and 58 N m every 50 ms, each a
/// first-order transition with a 2 ms time constant (steady state most of the time, as in
/// the paper's scenario).
fn current(k: usize) -> Vector2<f64> {
    let low = Vector2::new(7.66, 9.92);
    let high = Vector2::new(16.52, 31.86);
    let (from, to) = if (k / 200).is_multiple_of(2) {
        (low, high)
    } else {
        (high, low)
    };
    let t = (k % 200) as f64 * T_S;
    from + (to - from) * (1.0 - (-t / 2e-3).exp())
}

fn main() {
    let flux = GreyBoxFile::load(&config_dir().join("greybox_fit.toml"))
        .unwrap_or_else(|e| panic!("{e}"))
        .flux();
    // The controller's Newton settings (`[controller.nmpc]` defaults: 10 iterations, 1e-10 Wb).
    let nmpc = NmpcConfig::default();
    let newton = NewtonSettings {
        max_iterations: nmpc.newton_max_iterations as u32,
        tolerance_wb: nmpc.newton_tolerance,
        ..NewtonSettings::default()
    };
    let integrator = Gl2Integrator::new(T_S, 0.4, newton).unwrap_or_else(|e| panic!("{e}"));

    // GL2 step, warm-started from the previous stage current.
    let mut times = Vec::with_capacity(SAMPLES);
    let mut warm = Vector2::zeros();
    let mut iterations = [0_usize; 8];
    for k in 0..SAMPLES {
        let inputs = StepInputs {
            psi_dq_wb: flux.psi_dq_wb(&current(k)),
            u_dq_v: Vector2::new(-200.0, 250.0),
            v_dq_v: Vector2::new(8.0, 4.0),
            omega_el_rad_s: OMEGA,
        };
        let start = Instant::now();
        let step = integrator.step(black_box(&flux), black_box(&inputs), &warm);
        times.push(start.elapsed().as_nanos() as u64);
        if let Ok(s) = black_box(step) {
            warm = s.i_stage_dq_a;
            iterations[(s.iterations as usize).min(7)] += 1;
        }
    }
    report("GL2 step (T_s, warm)", times);
    println!("  Newton steps 0..7+: {iterations:?}");

    // EKF update on the pseudo-measurement of a moving current.
    let mut ekf = Ekf::new(&EkfConfig::default(), integrator).unwrap_or_else(|e| panic!("{e}"));
    let mut times = Vec::with_capacity(SAMPLES);
    for k in 0..SAMPLES {
        let psi_meas = flux.psi_dq_wb(&current(k));
        let start = Instant::now();
        let out = ekf.update(black_box(&flux), black_box(&psi_meas), OMEGA);
        times.push(start.elapsed().as_nanos() as u64);
        black_box(out);
        ekf.record_commanded_voltage(&Vector2::new(-200.0, 250.0));
    }
    report("EKF update", times);

    // PI law sample (scheduling on the FEM tables, feed-forward, projection).
    let machine =
        MachineData::load(config_dir().join("rsm_fem.json")).unwrap_or_else(|e| panic!("{e}"));
    let gains = PiGains::from_config(&PiConfig::default(), T_S).unwrap_or_else(|e| panic!("{e}"));
    let mut pi = PiLaw::new(PiSchedule::from_machine_data(&machine), gains);
    let mut times = Vec::with_capacity(SAMPLES);
    for k in 0..SAMPLES {
        let i = current(k);
        let start = Instant::now();
        let out = pi.step(black_box(&i), &Vector2::new(16.5, 31.9), OMEGA, 556.0);
        times.push(start.elapsed().as_nanos() as u64);
        black_box(out);
    }
    report("PI law", times);
}
