//! The real-time path allocates nothing: `Plant::step` (average and switching, both
//! integrators, with dead time, noise, the non-ideal DC link and the filtered torque
//! feed-forward) and `Plant::advance_dq_voltage`, counted on this thread by the global
//! allocator of `rsm-alloc-counter`.

mod common;

use nalgebra::Vector2;
use rsm_alloc_counter::{CountingAllocator, counted};
use rsm_config::{Integrator, StartMode, VsiModel};
use rsm_plant::{Plant, ShaftMode};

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
    let cases = [VsiModel::Average, VsiModel::Switching]
        .into_iter()
        .flat_map(|vsi| [(vsi, Integrator::BogackiShampine), (vsi, Integrator::Rk4)]);
    for (vsi, integrator) in cases {
        config.plant.vsi = vsi;
        config.plant.integrator = integrator;
        let mut plant = Plant::new(&config, &machine, 157.0).expect("plant builds");
        let mut tracker = common::FluxTracker::new(&machine, plant.period_s());
        let mut applied = common::zero_actuation();
        let mut pending = tracker.actuation(&plant.truth(), &i_ref);
        let ((), allocations) = counted(true, || {
            for _ in 0..400 {
                let (_m, truth) = plant.step(&applied, 157.0);
                applied = pending;
                pending = tracker.actuation(&truth, &i_ref);
            }
            let _ = plant.sample();
        });
        assert_eq!(
            allocations.count,
            0,
            "{vsi:?}, {integrator:?}: allocations in step, the first at {}",
            allocations.where_first()
        );
    }
    let mut plant = Plant::with_shaft_mode(&config, &machine, 157.0, ShaftMode::SpeedSource)
        .expect("plant builds");
    let ((), allocations) = counted(true, || {
        plant.advance_dq_voltage(&Vector2::new(20.0, 250.0), 0.0123, 157.0);
        let _ = plant.truth();
    });
    assert_eq!(
        allocations.count,
        0,
        "advance_dq_voltage allocated, the first at {}",
        allocations.where_first()
    );
}
