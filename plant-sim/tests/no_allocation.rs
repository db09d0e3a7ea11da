//! The real-time path allocates nothing: `Plant::step` (average and switching, with dead
//! time, noise, the non-ideal DC link and the filtered torque feed-forward) and
//! `Plant::advance_dq_voltage`, counted by a global allocator of this test binary.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::Vector2;
use rsm_config::{StartMode, VsiModel};
use rsm_plant::{Plant, ShaftMode};

struct CountingAllocator;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator, only counting calls.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn stepping_does_not_allocate() {
    let (mut config, machine) = common::default_setup();
    config.plant.start.mode = StartMode::AtSpeed;
    config.plant.dc_link.ideal = false;
    config.plant.dead_time_s = 2e-6;
    config.plant.sensors.current_noise_std_a = 0.1;
    config.plant.sensors.speed_noise_std_rad_s = 0.1;
    config.plant.sensors.dc_link_noise_std_v = 0.5;
    config.plant.shaft.friction = true;
    config.plant.load_machine.torque_feedforward = true;
    config
        .plant
        .load_machine
        .torque_feedforward_filter_time_constant_s = 1e-3;
    let i_ref = common::mtpa_current_a(&machine, 58.0);
    for vsi in [VsiModel::Average, VsiModel::Switching] {
        config.plant.vsi = vsi;
        let mut plant = Plant::new(&config, &machine, 157.0).expect("plant builds");
        let mut tracker = common::FluxTracker::new(&machine, plant.period_s());
        let mut applied = common::zero_actuation();
        let mut pending = tracker.actuation(&plant.truth(), &i_ref);
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        for _ in 0..400 {
            let (_m, truth) = plant.step(&applied, 157.0);
            applied = pending;
            pending = tracker.actuation(&truth, &i_ref);
        }
        let _ = plant.sample();
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(after - before, 0, "{vsi:?}: allocations in step");
    }
    let mut plant = Plant::with_shaft_mode(&config, &machine, 157.0, ShaftMode::SpeedSource)
        .expect("plant builds");
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    plant.advance_dq_voltage(&Vector2::new(20.0, 250.0), 0.0123, 157.0);
    let _ = plant.truth();
    assert_eq!(
        ALLOCATIONS.load(Ordering::SeqCst) - before,
        0,
        "advance_dq_voltage"
    );
}
