//! No heap allocation in a lockstep cycle (`Simulation::step`: controller feedback and
//! preparation, plant period), counted by a global allocator (per test binary).

mod simulate_support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use rsm_config::{ControllerKind, VsiModel};
use rsm_hil::simulation::Simulation;
use simulate_support::{config, custom_scenario, machine};

/// Counts allocations made by threads that have switched counting on.
struct CountingAllocator;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn note_allocation() {
    if COUNTING.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: every method forwards to the system allocator unchanged; the counter is a
// relaxed atomic and the thread-local flag is a const-initialised `Cell` (no allocation).
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded with the caller's pointer and layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        // SAFETY: forwarded with the caller's pointer, layout and size.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Allocations made by `f` on this thread.
fn allocations_in(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

/// From standstill through torque steps, both controllers and both inverter models.
#[test]
fn a_cycle_does_not_allocate() {
    let machine = machine();
    let scenario = custom_scenario("steps", 157.0, 0.025, &[0.0, 58.0, -29.0, 14.5]);
    for kind in [ControllerKind::Nmpc, ControllerKind::Pi] {
        for vsi in [VsiModel::Average, VsiModel::Switching] {
            let mut simulation =
                Simulation::new(&config(kind, vsi), &machine, scenario.clone()).expect("builds");
            let count = allocations_in(|| {
                while !simulation.is_finished() {
                    std::hint::black_box(simulation.step());
                }
            });
            assert_eq!(simulation.next_cycle(), 400);
            assert_eq!(
                count, 0,
                "{kind:?} {vsi:?}: {count} allocations in 400 cycles"
            );
        }
    }
}

/// The counter does see allocations (so the test above can fail).
#[test]
fn counter_sees_an_allocation() {
    let count = allocations_in(|| {
        std::hint::black_box(Vec::<u8>::with_capacity(16));
    });
    assert!(count >= 1);
}
