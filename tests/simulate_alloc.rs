//! No heap allocation in a lockstep cycle (`Simulation::step`: controller feedback and
//! preparation, plant period), counted per thread by the counting global allocator of
//! `rsm-alloc-counter` (installed for this test binary).

mod simulate_support;

use rsm_alloc_counter::{CountingAllocator, counted};
use rsm_config::{ControllerKind, VsiModel};
use rsm_hil::simulation::Simulation;
use rsm_test_support::assert_no_allocations;
use simulate_support::{config, custom_scenario, machine};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// From standstill through torque steps, both controllers and both inverter models.
#[test]
fn a_cycle_does_not_allocate() {
    let machine = machine();
    let scenario = custom_scenario("steps", 157.0, 0.025, &[0.0, 58.0, -29.0, 14.5]);
    for kind in [ControllerKind::Nmpc, ControllerKind::Pi] {
        for vsi in [VsiModel::Average, VsiModel::Switching] {
            let mut simulation =
                Simulation::new(&config(kind, vsi), &machine, scenario.clone()).expect("builds");
            let ((), allocations) = counted(true, || {
                while !simulation.is_finished() {
                    std::hint::black_box(simulation.step().expect("cycle"));
                }
            });
            assert_eq!(simulation.next_cycle(), 400);
            assert_no_allocations(&allocations, format_args!("{kind:?} {vsi:?}, 400 cycles"));
        }
    }
}

/// The counter does see allocations (so the test above can fail).
#[test]
fn counter_sees_an_allocation() {
    rsm_test_support::assert_counter_sees_an_allocation();
}
