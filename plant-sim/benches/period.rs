//! Benchmark: wall time of one 250 us control period of the plant, average and switching
//! inverter models, each with several integrators and steps (`plant.integrator`,
//! `plant.internal_step_s`: the default of `config/default.toml`, the authors' ode3 at
//! 10 us, RK4 at 10 us and 125 us), at the paper's 58 N*m operating point at 157 rad/s (load machine,
//! speed loop and torque feed-forward active, ideal DC link, defaults otherwise). Prints
//! p50/p99/p99.9/max of the plant on the FEM map as it runs in the HIL, then, from a
//! second run of the same periods with the map wrapped in a counter, the number of
//! flux-map inverses and other flux-map evaluations per period and how many inverses fell
//! back to the Newton iteration.
//!
//! `cargo bench -p rsm-plant --bench period [-- FILTER...]` (e.g. `-- average bogacki`;
//! the case names are "vsi integrator step", e.g. "average dormandprince5 250us")

#[path = "../tests/common/mod.rs"]
mod common;

use std::cell::Cell;
use std::time::Instant;

use nalgebra::{Matrix2, Vector2};
use rsm_config::{Config, Integrator, StartMode, VsiModel};
use rsm_machine::FluxModel;
use rsm_machine::fem::{FemFluxMap, MachineData};
use rsm_machine::flux_model::{CurrentBox, FluxInverse, InverseSettings};
use rsm_plant::{Plant, PlantParams, ShaftMode};

/// The FEM map, counting its evaluations, its inverses and the inverses that needed Newton
/// iterations.
struct Counting {
    map: FemFluxMap,
    evaluations: Cell<u64>,
    inverses: Cell<u64>,
    newton_inverses: Cell<u64>,
}

impl FluxModel for Counting {
    fn psi_dq_wb(&self, i_dq_a: &Vector2<f64>) -> Vector2<f64> {
        self.evaluations.set(self.evaluations.get() + 1);
        self.map.psi_dq_wb(i_dq_a)
    }

    fn psi_and_jacobian(&self, i_dq_a: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        self.evaluations.set(self.evaluations.get() + 1);
        self.map.psi_and_jacobian(i_dq_a)
    }

    #[inline]
    fn inverse_with_jacobian(
        &self,
        psi_target_wb: &Vector2<f64>,
        i_guess_a: &Vector2<f64>,
        bounds: &CurrentBox,
        settings: &InverseSettings,
    ) -> (FluxInverse, Matrix2<f64>) {
        self.inverses.set(self.inverses.get() + 1);
        let (result, jacobian) =
            self.map
                .inverse_with_jacobian(psi_target_wb, i_guess_a, bounds, settings);
        if !matches!(result, FluxInverse::Converged { iterations: 0, .. }) {
            self.newton_inverses.set(self.newton_inverses.get() + 1);
        }
        (result, jacobian)
    }

    #[inline]
    fn inverse(
        &self,
        psi_target_wb: &Vector2<f64>,
        i_guess_a: &Vector2<f64>,
        bounds: &CurrentBox,
        settings: &InverseSettings,
    ) -> FluxInverse {
        self.inverses.set(self.inverses.get() + 1);
        let result = self.map.inverse(psi_target_wb, i_guess_a, bounds, settings);
        if !matches!(result, FluxInverse::Converged { iterations: 0, .. }) {
            self.newton_inverses.set(self.newton_inverses.get() + 1);
        }
        result
    }
}

const WARMUP_PERIODS: usize = 2_000;
const TIMED_PERIODS: usize = 40_000;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let index = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[index]
}

/// Steps `plant` through the warm-up and the timed periods with the flux tracker at the
/// 58 N*m MTPA current; returns the wall time of each timed period in us.
fn drive<M: FluxModel>(plant: &mut Plant<M>, machine: &MachineData) -> Vec<f64> {
    let mut tracker = common::FluxTracker::new(machine, plant.period_s());
    let i_ref = common::mtpa_current_a(machine, 58.0);
    // eq. 11: the actuation computed from m_k is applied over period k+1.
    let mut applied = common::zero_actuation();
    let mut pending = tracker.actuation(&plant.truth(), &i_ref);
    let mut times_us = Vec::with_capacity(TIMED_PERIODS);
    for n in 0..WARMUP_PERIODS + TIMED_PERIODS {
        let start = Instant::now();
        let (_measurement, truth) = plant.step(&applied, 157.0);
        let elapsed = start.elapsed();
        if n >= WARMUP_PERIODS {
            times_us.push(elapsed.as_secs_f64() * 1e6);
        }
        applied = pending;
        pending = tracker.actuation(&truth, &i_ref);
    }
    times_us
}

fn run(config: &Config, machine: &MachineData) {
    let (params, map) = PlantParams::from_config(config, machine, 157.0, ShaftMode::LoadMachine)
        .expect("parameters");
    let mut plant = Plant::from_params(params.clone(), map.clone()).expect("plant builds");
    let mut times_us = drive(&mut plant, machine);
    let truth = plant.truth();

    let counting = Counting {
        map,
        evaluations: Cell::new(0),
        inverses: Cell::new(0),
        newton_inverses: Cell::new(0),
    };
    let mut counted = Plant::from_params(params, counting).expect("plant builds");
    drive(&mut counted, machine);
    let evaluations = counted.flux_map().evaluations.get() as f64;
    let inverses = counted.flux_map().inverses.get() as f64;
    let newton_inverses = counted.flux_map().newton_inverses.get();
    let periods = (WARMUP_PERIODS + TIMED_PERIODS) as f64;
    times_us.sort_by(f64::total_cmp);
    println!(
        "{:?}, {:?}, h = {} us: one 250 us period: p50 {:.2} us, p99 {:.2} us, p99.9 {:.2} us, max {:.2} us \
         ({TIMED_PERIODS} periods; per period {:.1} flux-map inverses and {:.1} other \
         evaluations, {newton_inverses} inverses in all by Newton; end state torque \
         {:.2} N*m, speed {:.2} rad/s, i = ({:.2}, {:.2}) A)",
        config.plant.vsi,
        config.plant.integrator,
        config.plant.internal_step_s * 1e6,
        percentile(&times_us, 0.5),
        percentile(&times_us, 0.99),
        percentile(&times_us, 0.999),
        times_us[times_us.len() - 1],
        inverses / periods,
        evaluations / periods,
        truth.torque_rsm_nm,
        truth.omega_m_rad_s,
        truth.i_dq_a[0],
        truth.i_dq_a[1],
    );
}

fn main() {
    // Optional filters (`cargo bench -p rsm-plant --bench period -- average rk4`): run the
    // cases whose "vsi integrator" name contains every word (cargo's own `--bench` flag is
    // not a filter).
    let filters: Vec<String> = std::env::args()
        .skip(1)
        .filter(|arg| !arg.starts_with("--"))
        .map(|arg| arg.to_lowercase())
        .collect();
    let (mut config, machine) = common::default_setup();
    config.plant.start.mode = StartMode::AtSpeed;
    let default = (config.plant.integrator, config.plant.internal_step_s);
    let mut cases = vec![
        default,
        (Integrator::BogackiShampine, 10e-6),
        (Integrator::Rk4, 10e-6),
        (Integrator::Rk4, 125e-6),
        (Integrator::DormandPrince5, 250e-6),
    ];
    cases.dedup();
    if let Some(again) = cases.iter().skip(1).position(|&case| case == default) {
        cases.remove(again + 1);
    }
    for vsi in [VsiModel::Average, VsiModel::Switching] {
        for &(integrator, step_s) in &cases {
            let name = format!("{vsi:?} {integrator:?} {}us", step_s * 1e6).to_lowercase();
            if filters.iter().all(|f| name.contains(f.as_str())) {
                config.plant.vsi = vsi;
                config.plant.integrator = integrator;
                config.plant.internal_step_s = step_s;
                run(&config, &machine);
            }
        }
    }
}
