//! The load machine's torque off (`Plant::set_load_machine_enabled(false)`, the HIL safe
//! state with the RSM on the zero voltage vector): from the paper's 58 N*m operating point
//! at 157 rad/s the load torque falls below 5 % of it after 10 periods (one period of
//! delay and about four time constants L / k_p = 0.5 ms of the current loop at 4 kHz) and
//! stays there, and is below 1 % after 40 periods (10 ms), with and without the torque
//! feed-forward; and switched off at any moment of the paper's scenario from standstill
//! (spin-up at the current limit, every torque step), the load torque is below 1 % of
//! 58 N*m 40 periods later (the HIL test kills the controller at an arbitrary moment).
//! With the load machine left on, the speed loop still holds most of the torque after
//! those 10 periods. Switching it off and stepping allocates nothing (counted on the
//! test's thread by `rsm-alloc-counter`).

mod common;

use nalgebra::Vector2;
use rsm_alloc_counter::{CountingAllocator, counted};
use rsm_config::StartMode;
use rsm_plant::Plant;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

const SPEED_RAD_S: f64 = 157.0;
const SAFE_PERIODS: usize = 40;
/// Periods after the switch from which the load torque stays below 5 %.
const SETTLED_PERIODS: usize = 10;

/// A plant at 157 rad/s carrying the paper's 58 N*m for 0.2 s (the flux tracker at the
/// MTPA current), with or without the load machine's torque feed-forward, and the load
/// torque at the end.
fn loaded_plant(torque_feedforward: bool) -> (Plant, f64) {
    let (mut config, machine) = common::default_setup();
    config.plant.start.mode = StartMode::AtSpeed;
    config.plant.load_machine.torque_feedforward = torque_feedforward;
    let mut plant = Plant::new(&config, &machine, SPEED_RAD_S).expect("plant builds");
    let period = plant.period_s();
    let mut tracker = common::FluxTracker::new(&machine, period);
    let current = common::mtpa_current_a(&machine, 58.0);
    let mut applied = common::zero_actuation();
    let mut pending = tracker.actuation(&plant.truth(), &current);
    let mut truth = plant.truth();
    for _ in 0..(0.2 / period).round() as usize {
        (_, truth) = plant.step(&applied, SPEED_RAD_S);
        applied = pending;
        pending = tracker.actuation(&truth, &current);
    }
    (plant, truth.torque_load_nm)
}

/// The load torque after each of `SAFE_PERIODS` periods on the zero vector, with the load
/// machine on or off; counts the allocations from the switch on.
fn zero_vector_periods(plant: &mut Plant, load_machine: bool) -> ([f64; SAFE_PERIODS], u64) {
    let zero = common::zero_actuation();
    let mut torques = [0.0; SAFE_PERIODS];
    let ((), allocations) = counted(false, || {
        plant.set_load_machine_enabled(load_machine);
        for torque in &mut torques {
            let (_, truth) = plant.step(&zero, SPEED_RAD_S);
            *torque = truth.torque_load_nm;
        }
    });
    (torques, allocations.count)
}

#[test]
fn torque_off_brings_the_load_torque_to_zero_within_a_few_periods() {
    // With and without the torque feed-forward (the state at the switch differs: the
    // authors' loop alone carries the torque with the speed above the reference).
    for torque_feedforward in [true, false] {
        let (mut plant, loaded_nm) = loaded_plant(torque_feedforward);
        assert!(
            loaded_nm < -50.0,
            "the load machine carries the 58 N*m: {loaded_nm} N*m"
        );
        assert!(plant.load_machine_enabled());
        let (torques, allocations) = zero_vector_periods(&mut plant, false);
        assert!(!plant.load_machine_enabled());
        println!(
            "feed-forward {torque_feedforward}: load torque after the switch, per period: {torques:.3?} N*m"
        );
        assert_eq!(allocations, 0, "torque off and stepping allocated");
        for (k, torque) in torques.iter().enumerate().skip(SETTLED_PERIODS - 1) {
            assert!(
                torque.abs() < 0.05 * loaded_nm.abs(),
                "load torque {torque} N*m after {} periods (from {loaded_nm} N*m)",
                k + 1
            );
        }
        let last = torques[SAFE_PERIODS - 1];
        assert!(
            last.abs() < 0.01 * loaded_nm.abs(),
            "load torque {last} N*m after {SAFE_PERIODS} periods (from {loaded_nm} N*m)"
        );
        // The current loop's one overshoot stays below a quarter of the torque it removed.
        let overshoot = torques.iter().fold(0.0_f64, |m, t| m.max(*t));
        assert!(overshoot < 0.25 * loaded_nm.abs(), "{torques:?}");
    }
}

/// The contrast: left on, the load machine keeps its torque. With the authors' speed loop
/// alone (feed-forward off; with it the load torque follows the RSM's short-circuit torque
/// on the zero vector, as it should).
#[test]
fn with_the_load_machine_on_the_speed_loop_keeps_the_torque() {
    let (mut plant, loaded_nm) = loaded_plant(false);
    let (torques, _) = zero_vector_periods(&mut plant, true);
    let last = torques[SETTLED_PERIODS - 1];
    assert!(
        last.abs() > 0.5 * loaded_nm.abs(),
        "load torque {last} N*m after {SETTLED_PERIODS} periods (from {loaded_nm} N*m)"
    );
}

/// The paper's torque steps (paper-157), 0.25 s each.
const PAPER_STEPS_NM: [f64; 9] = [0.0, 29.0, 14.5, 58.0, 0.0, -58.0, -14.5, -29.0, 0.0];

#[test]
fn torque_off_at_any_moment_of_the_scenario_leaves_no_torque_after_10_ms() {
    let (config, machine) = common::default_setup();
    let mut worst: (f64, f64, f64) = (0.0, 0.0, 0.0);
    // Switch-off instants every 50 ms from 50 ms (spin-up) to 2.2 s (the last segment).
    for tenth in 1..45_u32 {
        let switch_s = 0.05 * f64::from(tenth);
        let mut plant = Plant::new(&config, &machine, SPEED_RAD_S).expect("plant builds");
        let period = plant.period_s();
        let mut tracker = common::FluxTracker::new(&machine, period);
        let mut applied = common::zero_actuation();
        let mut truth = plant.truth();
        for k in 0..(switch_s / period).round() as usize {
            let segment = ((k as f64 * period / 0.25) as usize).min(PAPER_STEPS_NM.len() - 1);
            let torque = PAPER_STEPS_NM[segment];
            let i_ref = if torque == 0.0 {
                Vector2::zeros()
            } else {
                common::mtpa_current_a(&machine, torque)
            };
            let pending = tracker.actuation(&truth, &i_ref);
            (_, truth) = plant.step(&applied, SPEED_RAD_S);
            applied = pending;
        }
        let loaded_nm = truth.torque_load_nm;
        let (torques, _) = zero_vector_periods(&mut plant, false);
        let last = torques[SAFE_PERIODS - 1];
        if last.abs() > worst.2.abs() {
            worst = (switch_s, loaded_nm, last);
        }
    }
    let (switch_s, loaded_nm, last) = worst;
    println!(
        "largest load torque 40 periods after the switch: {last:.3} N*m \
         (switched at {switch_s:.2} s carrying {loaded_nm:.2} N*m)"
    );
    assert!(
        last.abs() < 0.01 * 58.0,
        "switched off at {switch_s} s carrying {loaded_nm} N*m: {last} N*m after {SAFE_PERIODS} periods"
    );
}
