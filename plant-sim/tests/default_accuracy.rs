//! Issue 12 point 3 ("plant cost follows accuracy"): the default average model
//! (`plant.internal_step_s` and `plant.integrator` of `config/default.toml`) over the
//! paper-157 scenario from standstill (`config/scenarios/paper-157.toml`, 2.25 s, 9 000
//! periods: spin-up, torque steps 0/29/14.5/58/0/-58/-14.5/-29/0 N*m with the authors'
//! speed loop, the 58 N*m step into the voltage limit) stays within 1 mA in every phase
//! current and within 0.01 N*m in the torque of classical RK4 at a 1 us step, at every
//! sampling instant of the scenario.
//!
//! Both runs get the same actuation sequence: the default plant runs in closed loop with
//! the flux tracker of `common` (a deterministic model-based controller on the plant's true
//! state, tracking the MTPA current of the scenario's torque reference), its per-period
//! actuations are recorded and replayed to the reference plant; the load machine's
//! controller runs inside each plant on its own state, as in the HIL. The runs then differ
//! only by the integration of the plant.

mod common;

use nalgebra::{Vector2, Vector3};
use rsm_config::{Config, Integrator, Scenario, StartMode, VsiModel};
use rsm_inverter::{abc_from_alpha_beta, alpha_beta_from_dq};
use rsm_ipc::{Actuation, PlantTruth};
use rsm_machine::fem::MachineData;
use rsm_plant::Plant;

/// The phase-current bound of issue 12 in A.
const CURRENT_BOUND_A: f64 = 1e-3;
/// The torque bound of issue 12 in N*m.
const TORQUE_BOUND_NM: f64 = 0.01;

fn paper_157() -> Scenario {
    Scenario::load(&common::config_dir().join("scenarios/paper-157.toml")).expect("paper-157 loads")
}

/// The RSM phase currents of a truth in A.
fn phase_currents_a(truth: &PlantTruth, pole_pairs: f64) -> Vector3<f64> {
    let i_ab = alpha_beta_from_dq(&Vector2::from(truth.i_dq_a), pole_pairs * truth.theta_m_rad);
    abc_from_alpha_beta(&i_ab)
}

/// The truth at every sampling instant `t_1 ... t_K` of the scenario: phase currents (A)
/// and torque (N*m).
type Trajectory = Vec<(Vector3<f64>, f64)>;

/// Runs the scenario on the plant of `config`. With `actuations` = `None` the flux
/// tracker closes the loop and the actuations applied over each period are returned;
/// otherwise they are replayed.
fn run(
    config: &Config,
    machine: &MachineData,
    scenario: &Scenario,
    actuations: Option<&[Actuation]>,
) -> (Trajectory, Vec<Actuation>) {
    let mut plant = Plant::new(config, machine, scenario.speed_ref_rad_s).expect("plant builds");
    let period_s = plant.period_s();
    let periods = (scenario.duration_s() / period_s).round() as usize;
    let pole_pairs = f64::from(machine.rsm.pole_pairs);
    let mut tracker = common::FluxTracker::new(machine, period_s);
    // The MTPA current of each torque step (9 distinct values).
    let mut mtpa: Vec<(u64, Vector2<f64>)> = Vec::new();
    let mut i_ref_at = |torque_nm: f64| {
        if let Some(&(_, i)) = mtpa.iter().find(|(bits, _)| *bits == torque_nm.to_bits()) {
            return i;
        }
        let i = common::mtpa_current_a(machine, torque_nm);
        mtpa.push((torque_nm.to_bits(), i));
        i
    };
    // eq. 11: the actuation computed at t_k is applied over period k+1.
    let mut applied = Vec::with_capacity(periods);
    let mut pending = common::zero_actuation();
    let mut truth = plant.truth();
    let mut trajectory = Vec::with_capacity(periods);
    for k in 0..periods {
        let actuation = match actuations {
            Some(recorded) => recorded[k],
            None => {
                let now = pending;
                let i_ref = i_ref_at(scenario.torque_ref_at(truth.t_s));
                pending = tracker.actuation(&truth, &i_ref);
                now
            }
        };
        applied.push(actuation);
        let (_, next) = plant.step(&actuation, scenario.speed_ref_rad_s);
        truth = next;
        trajectory.push((phase_currents_a(&truth, pole_pairs), truth.torque_rsm_nm));
    }
    let diagnostics = plant.diagnostics();
    assert_eq!(diagnostics.inverse_failures, 0, "{diagnostics:?}");
    (trajectory, applied)
}

/// Largest deviation over the scenario: phase current (A), torque (N*m).
fn deviation(run: &Trajectory, reference: &Trajectory) -> (f64, f64) {
    run.iter()
        .zip(reference)
        .fold((0.0, 0.0), |(di, dm), ((i, m), (i_r, m_r))| {
            (di.max((i - i_r).amax()), dm.max((m - m_r).abs()))
        })
}

/// The default configuration from standstill (the condition), average model.
fn default_config() -> (Config, MachineData) {
    let (config, machine) = common::default_setup();
    assert_eq!(config.plant.start.mode, StartMode::Standstill);
    assert_eq!(config.plant.vsi, VsiModel::Average);
    (config, machine)
}

/// The fine reference: classical RK4 at 1 us, the same configuration otherwise.
fn reference_config(config: &Config) -> Config {
    let mut reference = config.clone();
    reference.plant.integrator = Integrator::Rk4;
    reference.plant.internal_step_s = 1e-6;
    reference
}

/// The default (`config/default.toml`) against RK4 at 1 us over paper-157: every phase
/// current within 1 mA and the torque within 0.01 N*m at every sampling instant. Also
/// checks that the scenario reaches what makes it demanding (the 58 N*m operating point,
/// the speed excursion of the authors' loop), so a broken scenario cannot pass.
#[test]
fn the_default_average_model_is_within_1_ma_and_10_mnm_of_fine_rk4() {
    let (config, machine) = default_config();
    let scenario = paper_157();
    let (candidate, actuations) = run(&config, &machine, &scenario, None);
    let (reference, _) = run(
        &reference_config(&config),
        &machine,
        &scenario,
        Some(&actuations),
    );
    assert_eq!(candidate.len(), 9_000);
    let peak_current = reference.iter().fold(0.0_f64, |p, (i, _)| p.max(i.amax()));
    let peak_torque = reference.iter().fold(0.0_f64, |p, (_, m)| p.max(m.abs()));
    let (di, dm) = deviation(&candidate, &reference);
    println!(
        "default ({:?}, h = {} us) vs RK4 at 1 us over paper-157: max |i_abc| error {:.4} mA, \
         max torque error {:.5} N*m (peaks {peak_current:.2} A, {peak_torque:.2} N*m)",
        config.plant.integrator,
        config.plant.internal_step_s * 1e6,
        di * 1e3,
        dm
    );
    // The 58 N*m steps happened (the MTPA current of 58 N*m is about 36 A).
    assert!(
        peak_current > 30.0 && peak_torque > 55.0,
        "{peak_current} {peak_torque}"
    );
    assert!(di <= CURRENT_BOUND_A, "phase current error {di} A");
    assert!(dm <= TORQUE_BOUND_NM, "torque error {dm} N*m");
}

/// Prints the accuracy table of the candidates (not a test of the default; run with
/// `cargo test --release -p rsm-plant --test default_accuracy -- --ignored --nocapture`).
#[test]
#[ignore]
fn candidate_table() {
    let (config, machine) = default_config();
    let scenario = paper_157();
    let candidates: [(Integrator, f64); 14] = [
        (Integrator::BogackiShampine, 10e-6),
        (Integrator::BogackiShampine, 25e-6),
        (Integrator::BogackiShampine, 50e-6),
        (Integrator::BogackiShampine, 125e-6),
        (Integrator::BogackiShampine, 250e-6),
        (Integrator::Rk4, 10e-6),
        (Integrator::Rk4, 25e-6),
        (Integrator::Rk4, 50e-6),
        (Integrator::Rk4, 62.5e-6),
        (Integrator::Rk4, 125e-6),
        (Integrator::Rk4, 250e-6),
        (Integrator::DormandPrince5, 62.5e-6),
        (Integrator::DormandPrince5, 125e-6),
        (Integrator::DormandPrince5, 250e-6),
    ];

    for vsi in [VsiModel::Average, VsiModel::Switching] {
        let mut base = config.clone();
        base.plant.vsi = vsi;
        let mut actuations = None;
        let mut reference = None;
        for (integrator, step) in candidates {
            let mut candidate = base.clone();
            candidate.plant.integrator = integrator;
            candidate.plant.internal_step_s = step;
            let (trajectory, applied) = run(&candidate, &machine, &scenario, actuations.as_deref());
            if reference.is_none() {
                // The reference is driven by the first candidate's actuations, every
                // other candidate replays them.
                reference = Some(
                    run(
                        &reference_config(&base),
                        &machine,
                        &scenario,
                        Some(&applied),
                    )
                    .0,
                );
                actuations = Some(applied);
            }
            let (di, dm) = deviation(&trajectory, reference.as_ref().expect("reference"));
            println!(
                "{vsi:?} {integrator:?} h = {:>5.1} us: max |i_abc| error {:>9.4} mA, max torque error {:>8.5} N*m",
                step * 1e6,
                di * 1e3,
                dm
            );
        }
    }
}
