//! Same input, same bits: two runs of the switching model with dead time, sensor noise,
//! friction, the non-ideal DC link and the torque feed-forward give identical measurements
//! and truth, with either integrator; seeded sensor noise repeats bit for bit and
//! different seeds differ.

mod common;

use rsm_config::{Config, Integrator, StartMode, VsiModel};
use rsm_ipc::{Measurement, PlantTruth};
use rsm_machine::fem::MachineData;
use rsm_plant::Plant;

fn run(config: &Config, machine: &MachineData, periods: usize) -> Vec<(Measurement, PlantTruth)> {
    let mut plant = Plant::new(config, machine, 157.0).expect("plant builds");
    let mut tracker = common::FluxTracker::new(machine, plant.period_s());
    let i_ref = common::mtpa_current_a(machine, 58.0);
    let mut applied = common::zero_actuation();
    let mut pending = tracker.actuation(&plant.truth(), &i_ref);
    let mut out = vec![(plant.sample(), plant.truth())];
    for _ in 0..periods {
        let (m, truth) = plant.step(&applied, 157.0);
        applied = pending;
        pending = tracker.actuation(&truth, &i_ref);
        out.push((m, truth));
    }
    out
}

fn noisy_config() -> (Config, MachineData) {
    let (mut config, machine) = common::default_setup();
    config.plant.vsi = VsiModel::Switching;
    config.plant.start.mode = StartMode::AtSpeed;
    config.plant.dc_link.ideal = false;
    config.plant.dead_time_s = 2e-6;
    config.plant.shaft.friction = true;
    config.plant.load_machine.torque_feedforward = true;
    config
        .plant
        .load_machine
        .torque_feedforward_filter_time_constant_s = 1e-3;
    config.plant.sensors.current_noise_std_a = 0.2;
    config.plant.sensors.current_offset_a = [0.05, -0.02, 0.0];
    config.plant.sensors.current_lsb_a = 0.01;
    config.plant.sensors.speed_noise_std_rad_s = 0.3;
    config.plant.sensors.dc_link_noise_std_v = 1.0;
    config.plant.sensors.encoder_resolution_rad = std::f64::consts::TAU / 2048.0;
    config.plant.sensors.seed = 42;
    (config, machine)
}

#[test]
fn two_runs_give_the_same_bits() {
    let mut last_psi = Vec::new();
    for integrator in [Integrator::BogackiShampine, Integrator::Rk4] {
        let (mut config, machine) = noisy_config();
        config.plant.integrator = integrator;
        let a = run(&config, &machine, 300);
        assert_same_bits(&a, &run(&config, &machine, 300));
        last_psi.extend(a.last().map(|(_, truth)| truth.psi_dq_wb));
    }
    // The setting takes effect: the integrators differ in the last bits.
    assert_ne!(last_psi[0], last_psi[1]);
}

fn assert_same_bits(a: &[(Measurement, PlantTruth)], b: &[(Measurement, PlantTruth)]) {
    for ((ma, ta), (mb, tb)) in a.iter().zip(b) {
        assert_eq!(ma.value_bits(), mb.value_bits());
        assert_eq!(ta.value_bits(), tb.value_bits());
    }
}

/// Another seed changes every noisy channel (phase currents a, b, c, speed, DC link: the
/// channels with a non-zero noise standard deviation), in at least 46 of the 51 samples
/// each (a current channel repeats its quantised value with probability about
/// `lsb / (sqrt(2) std sqrt(2 pi))` = 1.4 % per sample), and by what the noise predicts:
/// the RMS of the difference of two independent draws is `sqrt(2) std` (plus the
/// quantisation's `lsb^2 / 6` in the variance), within 40 % (four standard errors of an RMS
/// over 51 samples, `1 / sqrt(2 * 51)` = 10 % each).
#[test]
fn seeded_noise_repeats_and_seeds_differ() {
    let (mut config, machine) = noisy_config();
    let a = run(&config, &machine, 50);
    let b = run(&config, &machine, 50);
    let sensors = config.plant.sensors.clone();
    config.plant.sensors.seed = 43;
    let c = run(&config, &machine, 50);
    let noisy_a: Vec<_> = a.iter().map(|(m, _)| m.value_bits()).collect();
    let noisy_b: Vec<_> = b.iter().map(|(m, _)| m.value_bits()).collect();
    let noisy_c: Vec<_> = c.iter().map(|(m, _)| m.value_bits()).collect();
    assert_eq!(noisy_a, noisy_b);
    // The seed changes the noise only: the true trajectories are the same.
    assert!(
        a.iter()
            .zip(&c)
            .all(|((_, ta), (_, tc))| ta.value_bits() == tc.value_bits())
    );
    let current_std =
        (2.0 * sensors.current_noise_std_a.powi(2) + sensors.current_lsb_a.powi(2) / 6.0).sqrt();
    // (field index in `Measurement::value_bits`, name, value, predicted RMS difference)
    type Channel = (usize, &'static str, fn(&Measurement) -> f64, f64);
    let channels: [Channel; 5] = [
        (2, "i_a", |m| m.i_abc_a[0], current_std),
        (3, "i_b", |m| m.i_abc_a[1], current_std),
        (4, "i_c", |m| m.i_abc_a[2], current_std),
        (
            6,
            "omega_m",
            |m| m.omega_m_rad_s,
            2f64.sqrt() * sensors.speed_noise_std_rad_s,
        ),
        (
            7,
            "u_dc",
            |m| m.u_dc_v,
            (2.0 * sensors.dc_link_noise_std_v.powi(2) + sensors.dc_link_lsb_v.powi(2) / 6.0)
                .sqrt(),
        ),
    ];
    for (index, name, value, predicted_rms) in channels {
        let differing = noisy_a
            .iter()
            .zip(&noisy_c)
            .filter(|(x, y)| x[index] != y[index])
            .count();
        let rms = (a
            .iter()
            .zip(&c)
            .map(|((ma, _), (mc, _))| (value(ma) - value(mc)).powi(2))
            .sum::<f64>()
            / a.len() as f64)
            .sqrt();
        println!(
            "{name}: {differing} of {} samples differ, RMS difference {rms:.4} (predicted {predicted_rms:.4})",
            a.len()
        );
        assert!(
            differing > 45,
            "{name}: only {differing} of 51 samples differ"
        );
        assert!(
            (rms / predicted_rms - 1.0).abs() < 0.4,
            "{name}: RMS difference {rms}, predicted {predicted_rms}"
        );
    }
    // The noiseless channels (seq, sample time, encoder angle) do not depend on the seed.
    for index in [0, 1, 5] {
        assert!(
            noisy_a
                .iter()
                .zip(&noisy_c)
                .all(|(x, y)| x[index] == y[index])
        );
    }
}
