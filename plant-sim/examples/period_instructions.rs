//! Runs N control periods of the plant at the benchmark's operating point (58 N*m MTPA at
//! 157 rad/s from the at-speed start, load machine and its loops active, flux tracker of
//! `tests/common` as the controller), each through the never-inlined [`plant_period`], so
//! that callgrind can count the instructions of the plant's periods alone:
//!
//! ```text
//! cargo build --release -p rsm-plant --example period_instructions
//! valgrind --tool=callgrind --toggle-collect='period_instructions::plant_period' \
//!     target/release/examples/period_instructions average dormand_prince5 250e-6 20000
//! ```
//!
//! The collected total ("Collected" / summary `Ir`) over N is the instructions per period.
//! Arguments: `average|switching`, the integrator (`bogacki_shampine`, `rk4`,
//! `dormand_prince5`), the internal step in s, the number of periods (defaults: the
//! configuration's, 20 000).

#[path = "../tests/common/mod.rs"]
mod common;

use rsm_config::{Integrator, StartMode, VsiModel};
use rsm_ipc::{Actuation, Measurement, PlantTruth};
use rsm_plant::Plant;

/// One plant period (the function callgrind collects).
#[inline(never)]
fn plant_period(plant: &mut Plant, actuation: &Actuation) -> (Measurement, PlantTruth) {
    plant.step(actuation, 157.0)
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (mut config, machine) = common::default_setup();
    config.plant.start.mode = StartMode::AtSpeed;
    if let Some(vsi) = args.first() {
        config.plant.vsi = match vsi.as_str() {
            "average" => VsiModel::Average,
            "switching" => VsiModel::Switching,
            other => return Err(format!("unknown inverter model {other}")),
        };
    }
    if let Some(integrator) = args.get(1) {
        config.plant.integrator = match integrator.as_str() {
            "bogacki_shampine" => Integrator::BogackiShampine,
            "rk4" => Integrator::Rk4,
            "dormand_prince5" => Integrator::DormandPrince5,
            other => return Err(format!("unknown integrator {other}")),
        };
    }
    if let Some(step) = args.get(2) {
        config.plant.internal_step_s = step.parse().map_err(|e| format!("step {step}: {e}"))?;
    }
    let periods: usize = match args.get(3) {
        Some(n) => n.parse().map_err(|e| format!("periods {n}: {e}"))?,
        None => 20_000,
    };
    let mut plant = Plant::new(&config, &machine, 157.0).map_err(|e| e.to_string())?;
    let mut tracker = common::FluxTracker::new(&machine, plant.period_s());
    let i_ref = common::mtpa_current_a(&machine, 58.0);
    // eq. 11: the actuation computed from m_k is applied over period k+1.
    let mut applied = common::zero_actuation();
    let mut pending = tracker.actuation(&plant.truth(), &i_ref);
    let mut truth = plant.truth();
    // A digest of every period's truth bits (FNV-1a): equal digests, equal runs.
    let mut digest: u64 = 0xcbf2_9ce4_8422_2325;
    for _ in 0..periods {
        truth = plant_period(&mut plant, &applied).1;
        for word in truth.value_bits() {
            digest = (digest ^ word).wrapping_mul(0x0100_0000_01b3);
        }
        applied = pending;
        pending = tracker.actuation(&truth, &i_ref);
    }
    println!(
        "{:?} {:?} h = {} us, {periods} periods: torque {:.3} N*m, speed {:.3} rad/s, truth digest {digest:016x}",
        config.plant.vsi,
        config.plant.integrator,
        config.plant.internal_step_s * 1e6,
        truth.torque_rsm_nm,
        truth.omega_m_rad_s
    );
    Ok(())
}
