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
    let run = simulation.run().expect("simulate");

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

/// The plant-side cycle in one process (`rsm_hil::hil::cycle`), without processes or
/// transport: the emulator side over a link that calls the controller directly.
mod plant_side_cycle {
    use rsm_config::RunMode;
    use rsm_controller::{Controller, CurrentController, build_controller};
    use rsm_hil::hil::cycle::{EmulatorSide, Pacing, run_cycle};
    use rsm_hil::hil::monitor::{Received, SafeStateCause};
    use rsm_hil::hil::plant::{PlantLink, PlantProcessError, SafeStateReason};
    use rsm_hil::hil::setup::ProcessSetup;
    use rsm_hil::simulation::{Emulator, Simulation, setpoint_at};
    use rsm_ipc::{
        Actuation, CycleTiming, Measurement, PlantTruth, Setpoint, cycle_flags, monotonic_now_ns,
    };
    use rsm_plant::Plant;

    /// Cycles of each run: 0.35 s at 4 kHz, past the first torque step (29 N*m at 0.25 s).
    const CYCLES: u64 = 1400;

    /// A link whose "controller side" is a controller called in place: measurement k is
    /// answered at once (feedback, then prepare, as the `controller` process does), unless
    /// `answers` says no; from cycle `foreign_from` on it reports a second actuation
    /// publisher.
    struct DirectLink {
        controller: Controller,
        answers: fn(u64) -> bool,
        foreign_from: u64,
        pending: Option<Actuation>,
        last_seq: u64,
        measurements: Vec<Measurement>,
        actuations: Vec<Actuation>,
        truths: Vec<PlantTruth>,
        timings: Vec<CycleTiming>,
        safe_state_truths: Vec<PlantTruth>,
    }

    impl DirectLink {
        fn new(setup: &ProcessSetup, answers: fn(u64) -> bool, foreign_from: u64) -> Self {
            Self {
                controller: build_controller(&setup.config, &setup.machine).expect("controller"),
                answers,
                foreign_from,
                pending: None,
                last_seq: 0,
                measurements: Vec::new(),
                actuations: Vec::new(),
                truths: Vec::new(),
                timings: Vec::new(),
                safe_state_truths: Vec::new(),
            }
        }
    }

    impl PlantLink for DirectLink {
        fn connect(&mut self) -> Result<(), PlantProcessError> {
            Ok(())
        }

        fn publish_sample(
            &mut self,
            setpoint: Option<&Setpoint>,
            truth: Option<&PlantTruth>,
            measurement: &Measurement,
        ) -> Result<(), PlantProcessError> {
            let setpoint = setpoint.expect("the scenario has a setpoint for every sample");
            assert_eq!(
                setpoint.seq, measurement.seq,
                "setpoint k with measurement k"
            );
            self.last_seq = measurement.seq;
            self.measurements.push(*measurement);
            self.truths
                .push(*truth.expect("the emulator side has a truth"));
            let (actuation, _) = self.controller.feedback(measurement, setpoint);
            self.controller.prepare();
            self.actuations.push(actuation);
            self.pending = (self.answers)(measurement.seq).then_some(actuation);
            Ok(())
        }

        fn publish_timing(&mut self, timing: &CycleTiming) -> Result<(), PlantProcessError> {
            self.timings.push(*timing);
            Ok(())
        }

        fn publish_truth(&mut self, truth: &PlantTruth) -> Result<(), PlantProcessError> {
            self.safe_state_truths.push(*truth);
            Ok(())
        }

        fn wait_actuation(
            &mut self,
            seq: u64,
            deadline_ns: u64,
        ) -> Result<Option<Received>, PlantProcessError> {
            match self.pending.take() {
                Some(actuation) if actuation.seq == seq => Ok(Some(Received {
                    actuation,
                    t_act_rx_ns: monotonic_now_ns(),
                })),
                _ => {
                    // Nothing comes: the wait lasts until its deadline, as a real one.
                    while monotonic_now_ns() < deadline_ns {
                        std::hint::spin_loop();
                    }
                    Ok(None)
                }
            }
        }

        fn termination_requested(&self) -> bool {
            false
        }

        fn peer_gone(&self) -> bool {
            false
        }

        fn foreign_actuation_publishers(&self) -> Option<usize> {
            (self.last_seq >= self.foreign_from).then_some(2)
        }

        fn actuation_publisher_pids(&self) -> Vec<i32> {
            vec![1, 2]
        }
    }

    fn setup(mode: RunMode) -> ProcessSetup {
        super::hil_support::default_setup(mode)
    }

    fn run(
        setup: &ProcessSetup,
        link: &mut DirectLink,
    ) -> Result<rsm_hil::hil::plant::PlantReport, PlantProcessError> {
        let plant = Plant::new(
            &setup.config,
            &setup.machine,
            setup.scenario.speed_ref_rad_s,
        )
        .expect("plant");
        let mut pacing =
            Pacing::own_clock(setup.config.run.mode, setup.period_ns()).expect("pacing");
        let mut side = EmulatorSide::new(&setup.config, &setup.scenario, plant, &pacing);
        run_cycle(&setup.scenario, &mut side, link, &mut pacing, CYCLES)
    }

    /// The emulator side in the one plant-side cycle computes the bits `simulate` computes:
    /// measurements, actuations and truths, cycle by cycle.
    #[test]
    fn the_lockstep_cycle_of_the_emulator_side_is_bit_identical_to_simulate() {
        let setup = setup(RunMode::Lockstep);
        let mut link = DirectLink::new(&setup, |_| true, u64::MAX);
        let report = run(&setup, &mut link).expect("run");
        assert_eq!(report.cycles, CYCLES);
        assert_eq!((report.deadline_misses, report.fallback_periods), (0, 0));
        let mut simulation = Simulation::new(&setup.config, &setup.machine, setup.scenario.clone())
            .expect("simulation");
        for k in 0..CYCLES as usize {
            let r = simulation.step().expect("cycle");
            assert_eq!(
                link.measurements[k].value_bits(),
                r.measurement.value_bits(),
                "measurement {k}"
            );
            assert_eq!(
                link.actuations[k].value_bits(),
                r.actuation.value_bits(),
                "actuation {k}"
            );
            assert_eq!(
                link.truths[k].value_bits(),
                r.truth.value_bits(),
                "truth {k}"
            );
        }
        assert_eq!(link.timings.len(), CYCLES as usize, "every cycle closed");
        assert!(
            link.timings
                .iter()
                .enumerate()
                .all(|(k, t)| t.seq == k as u64)
        );
        // Not trivial: the machine spins up and the current follows the first torque step.
        assert!(link.truths.iter().any(|t| t.i_dq_a[1].abs() > 5.0));
        assert!(link.truths.iter().any(|t| t.omega_m_rad_s > 100.0));
    }

    /// `simulate` runs on the plant-side cycle; this is the closed loop of eq. 11 written
    /// out without it (the module documentation of `rsm_hil::simulation`): measurement k and
    /// setpoint k to feedback, prepare, period k with a_{k-1}, a_k over period k+1. Every
    /// record of `Simulation::step` (measurement, setpoint, actuation, controller state,
    /// truth) has the bits of that loop.
    #[test]
    fn simulate_is_the_closed_loop_of_eq_11() {
        let setup = setup(RunMode::Lockstep);
        let plant = Plant::new(
            &setup.config,
            &setup.machine,
            setup.scenario.speed_ref_rad_s,
        )
        .expect("plant");
        let mut emulator = Emulator::new(plant);
        let mut controller = build_controller(&setup.config, &setup.machine).expect("controller");
        let mut simulation = Simulation::new(&setup.config, &setup.machine, setup.scenario.clone())
            .expect("simulation");
        let period_s = simulation.period_s();
        for k in 0..CYCLES {
            let measurement = *emulator.measurement();
            let truth = *emulator.truth();
            let setpoint = setpoint_at(&setup.scenario, k, period_s);
            let (actuation, state) = controller.feedback(&measurement, &setpoint);
            controller.prepare();
            emulator.advance(setpoint.speed_ref_rad_s);
            emulator.apply(actuation);

            let r = simulation.step().expect("cycle");
            assert_eq!(measurement.seq, k);
            assert_eq!(
                r.measurement.value_bits(),
                measurement.value_bits(),
                "m {k}"
            );
            assert_eq!(r.setpoint.value_bits(), setpoint.value_bits(), "s {k}");
            assert_eq!(r.actuation.value_bits(), actuation.value_bits(), "a {k}");
            assert_eq!(r.state.value_bits(), state.value_bits(), "state {k}");
            assert_eq!(r.truth.value_bits(), truth.value_bits(), "truth {k}");
        }
        assert_eq!(simulation.next_cycle(), CYCLES);
        // Not trivial: the current follows the first torque step.
        assert!(emulator.truth().i_dq_a[1].abs() > 5.0);
    }

    /// Missing answers (realtime, periodic pacing): each is held (`run.miss_policy` = hold)
    /// and flagged; the `max_consecutive_misses`-th in a row puts the emulator in its safe
    /// state, whose periods bring the load machine's torque down.
    #[test]
    fn missing_answers_are_held_then_end_in_the_safe_state() {
        let setup = setup(RunMode::Realtime);
        let max = setup.config.run.max_consecutive_misses;
        const FIRST_MISSING: u64 = 100;
        let mut link = DirectLink::new(&setup, |k| k < FIRST_MISSING, u64::MAX);
        let error = run(&setup, &mut link).expect_err("the safe state stops the run");
        let PlantProcessError::SafeState {
            seq,
            cause,
            periods,
            torque_load_nm,
        } = error
        else {
            panic!("not the safe state: {error}");
        };
        assert_eq!(seq, FIRST_MISSING + max - 1, "the {max}-th miss in a row");
        assert_eq!(
            cause,
            SafeStateReason::Monitor(SafeStateCause::ConsecutiveMisses(max))
        );
        let held: Vec<u64> = link
            .timings
            .iter()
            .filter(|t| t.flags & cycle_flags::HELD != 0)
            .map(|t| t.seq)
            .collect();
        assert_eq!(held, (FIRST_MISSING..=seq).collect::<Vec<_>>());
        let safe: Vec<u64> = link
            .timings
            .iter()
            .filter(|t| t.flags & cycle_flags::SAFE_STATE != 0)
            .map(|t| t.seq)
            .collect();
        assert_eq!(safe, [seq]);
        // 10 ms of the safe state at 4 kHz.
        assert_eq!(periods, 40);
        assert_eq!(link.safe_state_truths.len() as u64, periods + 1);
        assert!(
            torque_load_nm.abs() < 0.01 * 58.0,
            "load torque {torque_load_nm} N*m after the safe state"
        );
    }

    /// A second actuation publisher is a safe-state cause of the loop itself, whatever the
    /// plant side decided: the cycle closed when it is first seen is the last one.
    #[test]
    fn a_foreign_publisher_ends_the_run_at_the_cycle_it_is_seen() {
        let setup = setup(RunMode::Lockstep);
        const FOREIGN_FROM: u64 = 150;
        let mut link = DirectLink::new(&setup, |_| true, FOREIGN_FROM);
        let error = run(&setup, &mut link).expect_err("the safe state stops the run");
        let PlantProcessError::SafeState { seq, cause, .. } = error else {
            panic!("not the safe state: {error}");
        };
        // Seen after sample FOREIGN_FROM was published: before its actuation is handed on.
        assert_eq!(seq, FOREIGN_FROM);
        assert_eq!(
            cause,
            SafeStateReason::ForeignActuationPublisher {
                publishers: 2,
                pids: vec![1, 2]
            }
        );
        let last = link.timings.last().expect("timings");
        assert_eq!(last.seq, seq);
        assert_ne!(last.flags & cycle_flags::SAFE_STATE, 0);
        // Its actuation came, but with a second publisher on the run it is not handed on:
        // the cycle closes on the fallback, then the safe state.
        assert_ne!(
            last.flags & cycle_flags::HELD,
            0,
            "the actuation was handed on"
        );
        // Every earlier cycle was answered and applied.
        assert!(
            link.timings
                .iter()
                .filter(|t| t.seq < seq)
                .all(|t| t.flags & cycle_flags::HELD == 0)
        );
    }
}
