//! Issue 5 point 8 (and the README's "bit-identical to `simulate`"): two lockstep HIL runs
//! (three processes over iceoryx2) of the whole default scenario (paper-157 from
//! standstill, NMPC: 9000 cycles, 2.25 s simulated) give bit-identical streams (timestamps
//! and stage durations aside: `value_bits`), equal cycle by cycle to what
//! `rsm_hil::simulation` computes in one process for the configuration and scenario stored
//! in the recording, with no deadline miss and the summary's RMS current error equal to
//! the one of `simulate`.

mod hil_support;

use rsm_config::Config;
use rsm_hil::simulation::{MetricsSettings, Simulation};
use rsm_ipc::{Actuation, ControllerState, Measurement, PlantTruth, Setpoint};
use rsm_machine::fem::MachineData;
use rsm_recordings::{Recording, read_recording};

/// Cycles of paper-157: nine segments of 0.25 s at 4 kHz.
const CYCLES: usize = 9000;

/// One lockstep run: its recording and its JSON summary.
struct Run {
    recording: Recording,
    summary: serde_json::Value,
}

fn lockstep_run(dir: &std::path::Path, name: &str) -> Run {
    let record = dir.join(format!("{name}.mcap"));
    let output = hil_support::run(&[
        "--mode",
        "lockstep",
        "--controller",
        "nmpc",
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
    ]);
    assert!(
        output.status.success(),
        "run {name} failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = hil_support::summary(&output);
    let recording = read_recording(&record).expect("recording");
    assert!(recording.integrity.complete, "{:?}", recording.integrity);
    assert_eq!(summary["cycles"].as_u64(), Some(CYCLES as u64), "{summary}");
    assert_eq!(summary["deadline_misses"].as_u64(), Some(0), "{summary}");
    Run { recording, summary }
}

#[test]
fn lockstep_runs_of_the_whole_scenario_are_bit_identical_to_each_other_and_to_simulate() {
    let dir = hil_support::scratch_dir("determinism");
    let first = lockstep_run(&dir, "first");
    let second = lockstep_run(&dir, "second");

    // The recording describes itself: simulate its own configuration in one process.
    let config_toml = first
        .recording
        .config_toml
        .as_deref()
        .expect("config attachment");
    let config = Config::from_toml(config_toml, &dir.join("recorded.toml")).expect("config");
    let machine = MachineData::load(&config.machine.data_file).expect("machine data");
    let scenario = config.load_scenario().expect("scenario");
    let simulation = Simulation::new(&config, &machine, scenario).expect("simulation");
    assert_eq!(simulation.cycles(), CYCLES as u64);
    let run = simulation.run();

    macro_rules! compare {
        ($t:ty, $field:ident) => {{
            let a = hil_support::stream_bits::<$t, _>(&first.recording, <$t>::value_bits);
            let b = hil_support::stream_bits::<$t, _>(&second.recording, <$t>::value_bits);
            let s = hil_support::simulated_bits(&run, |r| r.$field.value_bits());
            assert_eq!(a.len(), CYCLES, "{} samples", stringify!($t));
            assert_eq!(
                hil_support::first_difference(&a, &b),
                None,
                "{} streams differ between two lockstep runs at that cycle",
                stringify!($t)
            );
            assert_eq!(
                hil_support::first_difference(&a, &s),
                None,
                "{} of the HIL run differs from simulate at that cycle",
                stringify!($t)
            );
        }};
    }
    compare!(Measurement, measurement);
    compare!(Setpoint, setpoint);
    compare!(Actuation, actuation);
    compare!(ControllerState, state);
    compare!(PlantTruth, truth);

    // The summaries' RMS current error is the one of simulate (the README's 1.692428 A;
    // the recorder sums in arrival order: equal up to rounding).
    let rms = run.metrics(&MetricsSettings::default()).rms_current_error_a;
    for summary in [&first.summary, &second.summary] {
        let hil = summary["rms_current_error_a"].as_f64().expect("rms");
        assert!(
            (hil - rms).abs() <= 1e-9 * rms,
            "HIL RMS {hil} A, simulate {rms} A"
        );
    }
    eprintln!("9000 cycles bit-identical; RMS current error {rms:.6} A");
    // The run is not trivial: the voltage changes and every torque step is taken.
    let actuations =
        hil_support::stream_bits::<Actuation, _>(&first.recording, Actuation::value_bits);
    assert!(actuations.iter().any(|a| a[1] != actuations[0][1]));
    assert!(run.records.iter().any(|r| r.truth.torque_rsm_nm < -50.0));
}
