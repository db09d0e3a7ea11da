//! Issue 11, first test: the same lockstep run of the whole default scenario (paper-157,
//! NMPC, 9000 cycles) once with the emulator (`--plant emulator`: the `plant` process on
//! iceoryx2) and once through the wire (`--plant bridge`: the `bridge` process, UDP on
//! loopback, a local `rsm-hil io-endpoint`). One suite, run against both plant sides: every
//! recorded stream (measurements, setpoints, actuations, controller states and the truth the
//! endpoint sends in its MEAS frames) is bit-identical (`value_bits`) between the two and to
//! what `rsm_hil::simulation` computes in one process for the configuration stored in the
//! recording; the wire lost, duplicated, reordered or rejected nothing, and every ACT was
//! sent and applied in time.

mod hil_support;

use rsm_config::Config;
use rsm_hil::simulation::Simulation;
use rsm_ipc::{Actuation, ControllerState, Measurement, PlantTruth, Setpoint};
use rsm_machine::fem::MachineData;
use rsm_recordings::{Recording, read_recording};

/// Cycles of paper-157: nine segments of 0.25 s at 4 kHz.
const CYCLES: usize = 9000;

/// The plant sides the suite runs against.
const PLANT_SIDES: [&str; 2] = ["emulator", "bridge"];

struct Run {
    recording: Recording,
    summary: serde_json::Value,
}

fn lockstep_run(dir: &std::path::Path, plant: &str) -> Run {
    let record = dir.join(format!("{plant}.mcap"));
    let output = hil_support::run(&[
        "--mode",
        "lockstep",
        "--plant",
        plant,
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
    ]);
    assert!(
        output.status.success(),
        "run with --plant {plant} failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = hil_support::summary(&output);
    let recording = read_recording(&record).expect("recording");
    assert!(recording.integrity.complete, "{:?}", recording.integrity);
    assert_eq!(summary["cycles"].as_u64(), Some(CYCLES as u64), "{summary}");
    assert_eq!(summary["deadline_misses"].as_u64(), Some(0), "{summary}");
    assert_eq!(summary["lost_samples"].as_u64(), Some(0), "{summary}");
    assert_eq!(summary["plant"].as_str(), Some(plant), "{summary}");
    Run { recording, summary }
}

#[test]
fn lockstep_over_udp_is_bit_identical_to_the_emulator_run_and_to_simulate() {
    let dir = hil_support::scratch_dir("bridge-lockstep");
    let runs: Vec<(&str, Run)> = PLANT_SIDES
        .iter()
        .map(|plant| (*plant, lockstep_run(&dir, plant)))
        .collect();

    let config_toml = runs[1]
        .1
        .recording
        .config_toml
        .as_deref()
        .expect("config attachment");
    let config = Config::from_toml(config_toml, &dir.join("recorded.toml")).expect("config");
    let machine = MachineData::load(&config.machine.data_file).expect("machine data");
    let scenario = config.load_scenario().expect("scenario");
    let simulation = Simulation::new(&config, &machine, scenario).expect("simulation");
    assert_eq!(simulation.cycles(), CYCLES as u64);
    let sim = simulation.run().expect("simulate");

    macro_rules! compare {
        ($t:ty, $field:ident) => {{
            let s = hil_support::simulated_bits(&sim, |r| r.$field.value_bits());
            for (plant, run) in &runs {
                let a = hil_support::stream_bits::<$t, _>(&run.recording, <$t>::value_bits);
                assert_eq!(
                    a.len(),
                    CYCLES,
                    "{} samples with --plant {plant}",
                    stringify!($t)
                );
                assert_eq!(
                    hil_support::first_difference(&a, &s),
                    None,
                    "{} with --plant {plant} differs from simulate at that cycle",
                    stringify!($t)
                );
            }
        }};
    }
    compare!(Measurement, measurement);
    compare!(Setpoint, setpoint);
    compare!(Actuation, actuation);
    compare!(ControllerState, state);
    compare!(PlantTruth, truth);

    // The wire's counters: everything arrived once, in order, and every ACT was applied.
    let wire = &runs[1].1.summary["wire"];
    let count = |key: &str| wire[key].as_u64().unwrap_or(u64::MAX);
    assert_eq!(count("meas_received"), CYCLES as u64 + 1, "{wire}");
    assert_eq!(count("acts_sent"), CYCLES as u64, "{wire}");
    for key in [
        "frames_lost",
        "frames_duplicated",
        "frames_reordered",
        "frames_bad_crc",
        "frames_malformed",
        "frames_wrong_session",
        "acts_not_sent",
        "acts_late",
        "acts_missing",
        "periods_held",
        "periods_zeroed",
    ] {
        assert_eq!(count(key), 0, "{key}: {wire}");
    }
    assert!(runs[0].1.summary["wire"].is_null());
    // Not trivial: the voltage changes and the -58 N*m step is taken.
    assert!(sim.records.iter().any(|r| r.truth.torque_rsm_nm < -50.0));
}
