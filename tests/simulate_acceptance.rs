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

/// The README's "switching within 0.02 A": with the switching inverter model the RMS
/// current error of every scenario and controller is within 0.02 A of the average model's.
#[test]
fn the_switching_inverter_is_within_0_02_a_of_the_average_one() {
    for scenario in SCENARIOS {
        for kind in [ControllerKind::Nmpc, ControllerKind::Pi] {
            let average = case(scenario, kind, VsiModel::Average)
                .metrics
                .rms_current_error_a;
            let switching = case(scenario, kind, VsiModel::Switching)
                .metrics
                .rms_current_error_a;
            eprintln!(
                "{scenario} {kind:?}: RMS {average:.4} A average, {switching:.4} A switching"
            );
            assert!(
                (switching - average).abs() <= SWITCHING_WITHIN_A,
                "{scenario} {kind:?}: RMS {switching} A switching, {average} A average"
            );
        }
    }
}

/// The README's bound between the inverter models' RMS current errors, in A.
const SWITCHING_WITHIN_A: f64 = 0.02;
/// Relative rounding allowance of the checks on what was sent (a rotation and back, the
/// SVM's phase arithmetic: a few ulps of the DC-link voltage).
const ROUNDING: f64 = 1e-9;

/// What the controllers sent, not what they report: every `Actuation` of every run, against
/// the DC-link voltage the controller measured for it.
///
/// - its duty cycles lie in [0, 1] and realise exactly (to rounding) the alpha-beta
///   reference it carries, limited radially to the inverter hexagon of the measured u_dc
///   ([`rsm_inverter::limit_to_hexagon`]; the period-average voltage of the duties is
///   [`rsm_inverter::alpha_beta_mean_from_duty`]);
/// - its `HEXAGON_LIMITED` flag is set exactly when that reference is outside the inverter
///   hexagon;
/// - the reference, turned back into the rotor frame with the controller's one-period angle
///   advance (`n_p theta_m + T_s n_p omega_m` of the measurement: no speed filter in the
///   default configuration), lies in the dq safety hexagon of the measured u_dc.
#[test]
fn the_sent_actuations_stay_in_the_hexagon_of_the_measured_dc_link_voltage() {
    use nalgebra::{Vector2, Vector3};
    use rsm_ipc::actuation_status::HEXAGON_LIMITED;

    let config = simulate_support::config(ControllerKind::Nmpc, VsiModel::Average);
    assert_eq!(
        config.controller.references.speed_filter_time_constant_s,
        0.0
    );
    let pole_pairs = f64::from(simulate_support::machine().rsm.pole_pairs);
    for scenario in SCENARIOS {
        for kind in [ControllerKind::Nmpc, ControllerKind::Pi] {
            for vsi in VSI {
                let run = &case(scenario, kind, vsi).run;
                let mut limited = 0;
                for r in &run.records {
                    let (a, m) = (&r.actuation, &r.measurement);
                    let what = || format!("{scenario} {kind:?} {} cycle {}", vsi_name(vsi), m.seq);
                    assert_eq!(a.seq, m.seq, "{}", what());
                    let u_dc = m.u_dc_v;
                    assert!(
                        a.duty_abc.iter().all(|d| (0.0..=1.0).contains(d)),
                        "{}: duties {:?}",
                        what(),
                        a.duty_abc
                    );
                    let reference = Vector2::from(a.u_alpha_beta_v);
                    let (realisable, outside) = rsm_inverter::limit_to_hexagon(&reference, u_dc);
                    let realised =
                        rsm_inverter::alpha_beta_mean_from_duty(&Vector3::from(a.duty_abc), u_dc);
                    assert!(
                        (realised - realisable).norm() <= ROUNDING * u_dc,
                        "{}: the duties realise {realised:?} V, the reference {reference:?} V \
                         limited to the hexagon of {u_dc} V is {realisable:?} V",
                        what()
                    );
                    assert_eq!(
                        a.status & HEXAGON_LIMITED != 0,
                        outside,
                        "{}: HEXAGON_LIMITED flag against the reference {reference:?} V at {u_dc} V",
                        what()
                    );
                    limited += u64::from(outside);
                    let angle =
                        pole_pairs * m.theta_m_rad + run.period_s * pole_pairs * m.omega_m_rad_s;
                    let u_dq = rsm_inverter::dq_from_alpha_beta(&reference, angle);
                    assert!(
                        rsm_inverter::is_in_safety_hexagon_dq(&u_dq, u_dc * (1.0 + ROUNDING)),
                        "{}: sent {u_dq:?} V (dq) outside the safety hexagon of {u_dc} V",
                        what()
                    );
                }
                eprintln!(
                    "{scenario} {kind:?} {}: {limited} of {} actuations limited to the inverter \
                     hexagon",
                    vsi_name(vsi),
                    run.records.len()
                );
            }
        }
    }
}

/// Largest relative torque error of the MTPA table's interpolation between its points.
const TABLE_INTERPOLATION_FRACTION: f64 = 1e-3;

/// The plant's true torque (`PlantTruth`, eq. 2 on the plant's FEM map) follows the torque
/// setpoint in every step of both scenarios with the NMPC: its mean over the last 20 % of
/// the step is within what the current tracking allows of the setpoint. The bound is
/// derived, not fitted: the plant's torque at the controller's current reference differs
/// from the setpoint by the difference of the two FEM interpolations (the MTPA table is
/// computed on the C1-smooth map, the plant runs on the bilinear one: up to 1.7 % here)
/// and by the table's interpolation between its 41 points (checked separately, on the
/// table's own map), and the offset-free current error (below 0.5 % of the reference)
/// moves the torque by at most |grad T| times that error.
#[test]
fn the_plant_s_true_torque_follows_the_setpoint() {
    use nalgebra::Vector2;
    use rsm_machine::fem::{FemFluxMap, Interpolation};
    use rsm_machine::flux_model::{FluxModel, torque_gradient_nm_per_a, torque_nm};

    let settings = MetricsSettings::default();
    let machine = simulate_support::machine();
    let config = simulate_support::config(ControllerKind::Nmpc, VsiModel::Average);
    let interpolation = match config.plant.flux_interpolation {
        rsm_config::FluxInterpolation::Bilinear => Interpolation::Bilinear,
        rsm_config::FluxInterpolation::Smooth => Interpolation::Hermite,
    };
    let plant_map = FemFluxMap::from_machine_data(&machine, interpolation);
    // The map the controller's MTPA table is computed on (`rsm_controller::build_controller`).
    let table_map = FemFluxMap::from_machine_data(&machine, Interpolation::Hermite);
    let pole_pairs = f64::from(machine.rsm.pole_pairs);
    for scenario in SCENARIOS {
        for vsi in VSI {
            let case = case(scenario, ControllerKind::Nmpc, vsi);
            for step in &case.metrics.steps {
                let records = &case.run.records[step.cycles.clone()];
                let window =
                    &records[records.len() - (0.2 * records.len() as f64).ceil() as usize..];
                assert!(
                    window
                        .iter()
                        .all(|r| r.setpoint.torque_ref_nm == step.torque_ref_nm)
                );
                let mean_nm =
                    window.iter().map(|r| r.truth.torque_rsm_nm).sum::<f64>() / window.len() as f64;
                let i_ref = Vector2::from(step.i_ref_a);
                let psi = plant_map.psi_dq_wb(&i_ref);
                let at_reference_nm = torque_nm(pole_pairs, &i_ref, &psi);
                // Mean value theorem: |T(i) - T(i_ref)| <= max |grad T| over the disk of the
                // allowed error around i_ref (sampled on its rim and centre) times the error.
                let error_a = OFFSET_FREE_FRACTION * settings.reference_scale_a(step.i_ref_a);
                let gradient_nm_per_a = (0..=8)
                    .map(|k| {
                        let angle = f64::from(k) * std::f64::consts::FRAC_PI_4;
                        let radius = if k == 8 { 0.0 } else { error_a };
                        let at = i_ref + radius * Vector2::new(angle.cos(), angle.sin());
                        let (psi, jacobian) = plant_map.psi_and_jacobian(&at);
                        torque_gradient_nm_per_a(pole_pairs, &at, &psi, &jacobian).norm()
                    })
                    .fold(0.0, f64::max);
                let tracking_nm = gradient_nm_per_a * error_a;
                let bound_nm = (at_reference_nm - step.torque_ref_nm).abs() + tracking_nm;
                let on_table_map_nm = torque_nm(pole_pairs, &i_ref, &table_map.psi_dq_wb(&i_ref));
                eprintln!(
                    "{scenario} {} step {} N*m: true torque {mean_nm:.4} N*m, at i_ref \
                     {at_reference_nm:.4} N*m (table's map {on_table_map_nm:.4}), bound \
                     {bound_nm:.4} N*m (deviation {:.2e})",
                    vsi_name(vsi),
                    step.torque_ref_nm,
                    mean_nm - step.torque_ref_nm
                );
                assert!(
                    (mean_nm - step.torque_ref_nm).abs() <= bound_nm,
                    "{scenario} {}: step at {} s ({} N*m): true torque {mean_nm} N*m, bound \
                     {bound_nm} N*m",
                    vsi_name(vsi),
                    step.t_s,
                    step.torque_ref_nm
                );
                // The reference is the setpoint's MTPA current on the table's map, up to the
                // table's interpolation between its 41 points.
                assert!(
                    (on_table_map_nm - step.torque_ref_nm).abs()
                        <= TABLE_INTERPOLATION_FRACTION * step.torque_ref_nm.abs(),
                    "{scenario}: torque at the reference {on_table_map_nm} N*m on the table's \
                     map for {} N*m",
                    step.torque_ref_nm
                );
            }
        }
    }
}
