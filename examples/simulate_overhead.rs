//! What running `simulate` on the one plant-side cycle costs (issue 11 §1): per-cycle wall
//! time of `Simulation::step` (the emulator side, the in-process link and the cycle loop:
//! the deadline monitor's close, the clock reads) against the loop of eq. 11 written out
//! with the same emulator and controller (measurement and setpoint to `feedback`,
//! `prepare`, each timed as `Simulation::step` times them, period k with a_{k-1}, a_k over
//! period k+1: what `Simulation::step` was before it ran on the cycle), in the same
//! process, interleaved in rounds so that both see the same machine.
//!
//! ```text
//! cargo run --release --example simulate_overhead [ROUNDS]
//! ```
//!
//! Runs the default configuration's scenario (`config/default.toml`) with each controller
//! (NMPC, PI) for the scenario's cycles per round and prints, per controller and loop, the
//! per-cycle time p50/p99/p99.9/max in us and the whole-run time; then the difference of the
//! p50s. Both loops compute the same bits (`tests/hil_determinism.rs`,
//! `simulate_is_the_closed_loop_of_eq_11`).

use std::time::Instant;

use rsm_config::{Config, ControllerKind};
use rsm_controller::{CurrentController, build_controller};
use rsm_hil::loader::machine_and_scenario;
use rsm_hil::simulation::{Emulator, Simulation, setpoint_at};
use rsm_ipc::LatencyHistogram;
use rsm_plant::Plant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let rounds: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(5);
    let mut config = Config::load(std::path::Path::new("config/default.toml"))?;
    for kind in [ControllerKind::Nmpc, ControllerKind::Pi] {
        config.controller.kind = kind;
        let (machine, scenario) = machine_and_scenario(&config)?;
        let mut cycle = LatencyHistogram::new();
        let mut direct = LatencyHistogram::new();
        let (mut cycle_s, mut direct_s) = (0.0, 0.0);
        let mut cycles = 0;
        for _ in 0..rounds {
            // The plant-side cycle.
            let mut simulation = Simulation::new(&config, &machine, scenario.clone())?;
            cycles = simulation.cycles();
            let start = Instant::now();
            for _ in 0..cycles {
                let t = Instant::now();
                std::hint::black_box(simulation.step()?);
                cycle.record(t.elapsed().as_nanos() as u64);
            }
            cycle_s += start.elapsed().as_secs_f64();
            // The loop of eq. 11 written out.
            let plant = Plant::new(&config, &machine, scenario.speed_ref_rad_s)?;
            let period_s = plant.period_s();
            let mut emulator = Emulator::new(plant);
            let mut controller = build_controller(&config, &machine)?;
            let start = Instant::now();
            for k in 0..cycles {
                let t = Instant::now();
                let measurement = *emulator.measurement();
                let setpoint = setpoint_at(&scenario, k, period_s);
                // Timed as `Simulation::step` times them (its records carry both).
                let call = Instant::now();
                let (actuation, state) = controller.feedback(&measurement, &setpoint);
                let feedback_ns = call.elapsed().as_nanos() as u64;
                let call = Instant::now();
                controller.prepare();
                let prepare_ns = call.elapsed().as_nanos() as u64;
                std::hint::black_box((feedback_ns, prepare_ns));
                emulator.advance(setpoint.speed_ref_rad_s);
                emulator.apply(actuation);
                std::hint::black_box((actuation, state, *emulator.truth()));
                direct.record(t.elapsed().as_nanos() as u64);
            }
            direct_s += start.elapsed().as_secs_f64();
        }
        let us = |ns: u64| ns as f64 / 1e3;
        println!(
            "{kind:?}: {rounds} rounds x {cycles} cycles ({})",
            scenario.name
        );
        for (name, h, total_s) in [
            ("plant-side cycle", &cycle, cycle_s),
            ("eq. 11 written out", &direct, direct_s),
        ] {
            let s = h.summary();
            println!(
                "  {name:<19} per cycle p50 {:7.3} us  p99 {:7.3}  p99.9 {:7.3}  max {:8.3}   run {:.4} s",
                us(s.p50_ns),
                us(s.p99_ns),
                us(s.p999_ns),
                us(s.max_ns),
                total_s / rounds as f64
            );
        }
        println!(
            "  difference of the p50s: {:+.3} us ({:+.1} %)",
            (us(cycle.summary().p50_ns) - us(direct.summary().p50_ns)),
            (cycle.summary().p50_ns as f64 / direct.summary().p50_ns.max(1) as f64 - 1.0) * 100.0
        );
    }
    Ok(())
}
