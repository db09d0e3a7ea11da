//! The acceptance criteria of issue 4 in closed-loop simulation (`rsm_hil::simulation`,
//! the default configuration: FEM plant with R_s = 0.45 Ohm against the grey-box
//! controller model with 0.4 Ohm, standstill start, the paper's scenarios), with both
//! inverter models. Definitions of the figures: `rsm_hil::simulation::metrics`.

mod simulate_support;

use std::sync::OnceLock;

use rsm_config::{ControllerKind, VsiModel};
use rsm_hil::simulation::{MetricsSettings, RunMetrics, SimulationRun, StepMetrics, vsi_name};
use simulate_support::run_paper;

const SCENARIOS: [&str; 2] = ["paper-157", "paper-165"];
const VSI: [VsiModel; 2] = [VsiModel::Average, VsiModel::Switching];
/// The offset-free bound: 0.5 % of the reference.
const OFFSET_FREE_FRACTION: f64 = 0.005;

/// One run and its figures.
struct Case {
    run: SimulationRun,
    metrics: RunMetrics,
}

/// Each (scenario, controller, inverter) runs once per test binary.
fn case(scenario: &str, kind: ControllerKind, vsi: VsiModel) -> &'static Case {
    static CASES: [OnceLock<Case>; 8] = [const { OnceLock::new() }; 8];
    let s = SCENARIOS
        .iter()
        .position(|n| *n == scenario)
        .expect("known scenario");
    let k = usize::from(kind == ControllerKind::Pi);
    let v = usize::from(vsi == VsiModel::Switching);
    CASES[4 * s + 2 * k + v].get_or_init(|| {
        let run = run_paper(scenario, kind, vsi);
        let metrics = run.metrics(&MetricsSettings::default());
        eprintln!(
            "{scenario} {:?} {}: rms {:.4} A, max {:.3} A, {} hexagon / {} disk violations, \
             {} QP failures",
            kind,
            vsi_name(vsi),
            metrics.rms_current_error_a,
            metrics.max_current_error_a,
            metrics.hexagon_violations,
            metrics.disk_violations,
            metrics.qp_failures
        );
        Case { run, metrics }
    })
}

/// The step of the paper's hardest transient, 14.5 -> 58 N*m (t = 0.75 s).
fn step_to_58(metrics: &RunMetrics) -> &StepMetrics {
    let index = metrics
        .steps
        .windows(2)
        .position(|w| w[0].torque_ref_nm == 14.5 && w[1].torque_ref_nm == 58.0)
        .expect("a 14.5 -> 58 N*m step");
    &metrics.steps[index + 1]
}

/// NMPC follows every step of paper-157: the error stays in the 2 % band over the last
/// 20 % of each of the nine steps.
#[test]
fn nmpc_follows_every_step_of_paper_157() {
    for vsi in VSI {
        let m = &case("paper-157", ControllerKind::Nmpc, vsi).metrics;
        assert_eq!(m.steps.len(), 9);
        for step in &m.steps {
            assert!(
                step.reached,
                "{}: step at {} s ({} N*m) not reached: steady error {} A, band {} A",
                vsi_name(vsi),
                step.t_s,
                step.torque_ref_nm,
                step.steady_error_a,
                step.band_a
            );
        }
    }
}

/// In the 14.5 -> 58 N*m step of paper-157 the NMPC starts voltage-saturated, reaches the
/// current reference (error below 2 % of |i_ref| for the rest of the step) within the
/// first half of the step, and is off the voltage limit in steady state.
#[test]
fn nmpc_reaches_the_58_nm_reference_after_its_initial_saturation() {
    let settings = MetricsSettings::default();
    for vsi in VSI {
        let case = case("paper-157", ControllerKind::Nmpc, vsi);
        let step = step_to_58(&case.metrics);
        let records = &case.run.records[step.cycles.clone()];
        let saturated = |r: &rsm_hil::simulation::CycleRecord| {
            r.voltage_saturated(settings.saturation_fraction)
        };
        assert!(
            records[..4].iter().all(saturated),
            "{}: not saturated right after the step",
            vsi_name(vsi)
        );
        let settling_s = step.settling_time_s.expect("settles");
        let half_step_s = 0.5 * case.run.scenario.segment_duration_s;
        assert!(
            settling_s < half_step_s,
            "{}: settles after {settling_s} s",
            vsi_name(vsi)
        );
        let window = records.len() - (0.2 * records.len() as f64).ceil() as usize;
        assert!(
            !records[window..].iter().any(saturated),
            "{}: saturated in steady state",
            vsi_name(vsi)
        );
        eprintln!(
            "{}: NMPC 58 N*m step settles after {:.2} ms, {:.1} % of it saturated",
            vsi_name(vsi),
            settling_s * 1e3,
            step.voltage_saturated_fraction * 100.0
        );
    }
}

/// The PI baseline with the same plant stays voltage-saturated during the whole
/// 14.5 -> 58 N*m step of paper-157 and does not reach the reference (paper, Fig. 6-7).
#[test]
fn pi_stays_saturated_and_misses_the_58_nm_reference() {
    let settings = MetricsSettings::default();
    for vsi in VSI {
        let case = case("paper-157", ControllerKind::Pi, vsi);
        let step = step_to_58(&case.metrics);
        let records = &case.run.records[step.cycles.clone()];
        assert!(
            records
                .iter()
                .all(|r| r.voltage_saturated(settings.saturation_fraction)),
            "{}: PI left saturation during the step",
            vsi_name(vsi)
        );
        assert!(!step.reached, "{}: PI reached the reference", vsi_name(vsi));
        assert_eq!(step.settling_time_s, None, "{}", vsi_name(vsi));
        assert!(
            step.steady_error_a > step.band_a,
            "{}: PI steady error {} A within the band {} A",
            vsi_name(vsi),
            step.steady_error_a,
            step.band_a
        );
    }
}

/// Offset-free: the NMPC's steady-state current error (mean over the last 20 % of the step)
/// is below 0.5 % of the reference in every step of both scenarios, despite the model
/// mismatch (for 0 N*m, of the 1 A floor of the reference scale).
#[test]
fn nmpc_is_offset_free_in_every_step() {
    let settings = MetricsSettings::default();
    for scenario in SCENARIOS {
        for vsi in VSI {
            for step in &case(scenario, ControllerKind::Nmpc, vsi).metrics.steps {
                let bound_a = OFFSET_FREE_FRACTION * settings.reference_scale_a(step.i_ref_a);
                assert!(
                    step.steady_error_a < bound_a,
                    "{scenario} {}: step at {} s ({} N*m): steady error {} A >= {bound_a} A",
                    vsi_name(vsi),
                    step.t_s,
                    step.torque_ref_nm,
                    step.steady_error_a
                );
            }
        }
    }
}

/// NMPC's RMS current error over each scenario is at most half the PI's.
#[test]
fn nmpc_rms_error_is_at_most_half_the_pi_s() {
    for scenario in SCENARIOS {
        for vsi in VSI {
            let nmpc = case(scenario, ControllerKind::Nmpc, vsi)
                .metrics
                .rms_current_error_a;
            let pi = case(scenario, ControllerKind::Pi, vsi)
                .metrics
                .rms_current_error_a;
            assert!(
                nmpc <= 0.5 * pi,
                "{scenario} {}: NMPC rms {nmpc} A, PI rms {pi} A",
                vsi_name(vsi)
            );
        }
    }
}

/// No commanded voltage of either controller leaves the dq safety hexagon, and no solver
/// fails; disk excursions are only counted (and printed).
#[test]
fn voltage_references_never_leave_the_safety_hexagon() {
    for scenario in SCENARIOS {
        for kind in [ControllerKind::Nmpc, ControllerKind::Pi] {
            for vsi in VSI {
                let m = &case(scenario, kind, vsi).metrics;
                assert_eq!(
                    m.hexagon_violations,
                    0,
                    "{scenario} {kind:?} {}",
                    vsi_name(vsi)
                );
                assert_eq!(m.qp_failures, 0, "{scenario} {kind:?} {}", vsi_name(vsi));
                assert_eq!(m.cycles, 9000);
            }
        }
    }
}
