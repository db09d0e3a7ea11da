//! Issue 5 point 8: two lockstep HIL runs (three processes over iceoryx2) of the same
//! configuration give bit-identical Actuation and PlantTruth streams (timestamps and stage
//! durations aside), equal to what `rsm_hil::simulation` computes in one process for the
//! configuration stored in the recording.

mod hil_support;

use rsm_config::{Config, Scenario};
use rsm_hil::simulation::Simulation;
use rsm_ipc::{Actuation, PlantTruth};
use rsm_machine::fem::MachineData;
use rsm_recordings::read_recording;

/// Per cycle the actuation's and the truth's deterministic words, and the summary.
type Streams = (Vec<[u64; 8]>, Vec<[u64; 13]>, String);

fn lockstep_run(dir: &std::path::Path, scenario: &std::path::Path, name: &str) -> Streams {
    let record = dir.join(format!("{name}.mcap"));
    let output = hil_support::run(&[
        "--mode",
        "lockstep",
        "--controller",
        "nmpc",
        "--scenario",
        scenario.to_str().expect("utf-8 path"),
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
    let actuations: Vec<_> = recording
        .samples::<Actuation>()
        .map(|a| a.value_bits())
        .collect();
    let truths: Vec<_> = recording
        .samples::<PlantTruth>()
        .map(|t| t.value_bits())
        .collect();
    assert_eq!(summary["cycles"].as_u64(), Some(actuations.len() as u64));
    (
        actuations,
        truths,
        recording.config_toml.expect("config attachment"),
    )
}

#[test]
fn lockstep_runs_are_bit_identical_to_each_other_and_to_simulate() {
    let dir = hil_support::scratch_dir("determinism");
    // 3 torque steps of 10 ms: transients in every segment, 120 cycles at 4 kHz.
    let scenario_path = hil_support::write_scenario(&dir, "steps", 0.01, &[0.0, 29.0, -58.0]);
    let (a1, t1, config_toml) = lockstep_run(&dir, &scenario_path, "first");
    let (a2, t2, _) = lockstep_run(&dir, &scenario_path, "second");
    assert_eq!(a1.len(), 120);
    assert_eq!(t1.len(), 120);
    assert_eq!(a1, a2, "actuation streams differ between two lockstep runs");
    assert_eq!(
        t1, t2,
        "plant truth streams differ between two lockstep runs"
    );

    // The recording describes itself: simulate its own configuration in one process.
    let config = Config::from_toml(&config_toml, &dir.join("recorded.toml")).expect("config");
    let machine = MachineData::load(&config.machine.data_file).expect("machine data");
    let scenario = Scenario::load(&scenario_path).expect("scenario");
    let mut simulation = Simulation::new(&config, &machine, scenario).expect("simulation");
    let mut sim_actuations = Vec::new();
    let mut sim_truths = Vec::new();
    while !simulation.is_finished() {
        let record = simulation.step();
        sim_actuations.push(record.actuation.value_bits());
        sim_truths.push(record.truth.value_bits());
    }
    assert_eq!(a1, sim_actuations, "HIL actuations differ from simulate");
    assert_eq!(t1, sim_truths, "HIL plant truth differs from simulate");
    // The run is not trivial: the voltage changes.
    assert!(a1.iter().any(|a| a[1] != a1[0][1]));
}
