//! One range per key: for a value outside the range of a key the plant checks, the
//! configuration's problem ([`Config::problems`]) and [`PlantParams::from_config`]'s error
//! name the same key and give the same reason, because both test the value against the
//! same constant of `rsm_config`.

mod common;

use rsm_config::Config;
use rsm_plant::{PlantError, PlantParams, ShaftMode};

/// The key a case makes bad and how.
type Case = (&'static str, fn(&mut Config));

/// A bad value for each configuration key [`PlantParams::validate`] checks.
#[test]
fn configuration_and_plant_give_the_same_reason() {
    let cases: [Case; 20] = [
        ("run.rate_hz", |c| c.run.rate_hz = -1.0),
        ("plant.internal_step_s", |c| c.plant.internal_step_s = 0.0),
        ("plant.internal_step_s", |c| {
            c.plant.internal_step_s = f64::NAN;
        }),
        ("plant.dead_time_s", |c| c.plant.dead_time_s = -1e-6),
        ("plant.shaft.total_inertia_kg_m2", |c| {
            c.plant.shaft.total_inertia_kg_m2 = Some(0.0);
        }),
        ("plant.shaft.total_inertia_kg_m2", |c| {
            c.plant.shaft.total_inertia_kg_m2 = Some(101.0);
        }),
        ("plant.dc_link.supply_voltage_v", |c| {
            c.plant.dc_link.supply_voltage_v = 3000.0;
        }),
        ("plant.dc_link.capacitance_f", |c| {
            c.plant.dc_link.ideal = false;
            c.plant.dc_link.capacitance_f = 0.0;
        }),
        ("plant.dc_link.source_resistance_ohm", |c| {
            c.plant.dc_link.ideal = false;
            c.plant.dc_link.source_resistance_ohm = f64::NAN;
        }),
        ("plant.dc_link.initial_voltage_v", |c| {
            c.plant.dc_link.ideal = false;
            c.plant.dc_link.initial_voltage_v = -1.0;
        }),
        ("plant.load_machine.current_kp_v_per_a", |c| {
            c.plant.load_machine.current_kp_v_per_a = 0.0;
        }),
        ("plant.load_machine.current_ki_v_per_a_s", |c| {
            c.plant.load_machine.current_ki_v_per_a_s = 2e7;
        }),
        ("plant.load_machine.speed_kp_a_s_per_rad", |c| {
            c.plant.load_machine.speed_kp_a_s_per_rad = 2e4;
        }),
        ("plant.load_machine.speed_ki_a_per_rad", |c| {
            c.plant.load_machine.speed_ki_a_per_rad = -1.0;
        }),
        ("plant.load_machine.q_current_limit_a", |c| {
            c.plant.load_machine.q_current_limit_a = 0.0;
        }),
        ("plant.load_machine.speed_ref_filter_time_constant_s", |c| {
            c.plant.load_machine.speed_ref_filter_time_constant_s = 11.0;
        }),
        (
            "plant.load_machine.speed_measurement_filter_time_constant_s",
            |c| {
                c.plant
                    .load_machine
                    .speed_measurement_filter_time_constant_s = -1.0
            },
        ),
        (
            "plant.load_machine.feedforward_speed_filter_time_constant_s",
            |c| {
                c.plant
                    .load_machine
                    .feedforward_speed_filter_time_constant_s = f64::INFINITY
            },
        ),
        (
            "plant.load_machine.torque_feedforward_filter_time_constant_s",
            |c| {
                c.plant
                    .load_machine
                    .torque_feedforward_filter_time_constant_s = 11.0
            },
        ),
        ("plant.load_machine.feedforward_voltage_limit_v", |c| {
            c.plant.load_machine.feedforward_voltage_limit_v = 0.0;
        }),
    ];
    let (base, machine) = common::default_setup();
    assert!(base.problems().is_empty());
    assert!(PlantParams::from_config(&base, &machine, 157.0, ShaftMode::LoadMachine).is_ok());
    for (key, set) in cases {
        let mut config = base.clone();
        set(&mut config);
        let problems = config.problems();
        let problem = problems
            .iter()
            .find(|p| p.key == key)
            .unwrap_or_else(|| panic!("{key}: no problem in {problems:?}"));
        match PlantParams::from_config(&config, &machine, 157.0, ShaftMode::LoadMachine) {
            Err(PlantError::OutOfRange { name, reason, .. }) => {
                assert_eq!(name, key);
                assert_eq!(reason, problem.reason, "{key} = {}", problem.value);
            }
            other => panic!("{key}: {other:?}"),
        }
    }
}
