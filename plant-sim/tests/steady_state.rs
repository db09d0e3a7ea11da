//! Steady state at constant speed and constant dq voltage (ideal source, ideal speed
//! source) equals the solution of `R i + ω J Ψ(i) = u` on the FEM map (eq. 3 with
//! dψ/dt = 0), solved independently by damped Newton on the current.

mod common;

use nalgebra::{Matrix2, Vector2};
use rsm_config::FluxInterpolation;
use rsm_machine::FluxModel;
use rsm_machine::fem::{FemFluxMap, Interpolation};
use rsm_plant::{Plant, ShaftMode};

/// Solves `R i + ω_el J Ψ(i) = u` for `i` by Newton with a step limit, from `i = 0`.
fn solve_steady_state(map: &FemFluxMap, r: f64, omega_el: f64, u: &Vector2<f64>) -> Vector2<f64> {
    let j = Matrix2::new(0.0, -1.0, 1.0, 0.0);
    let mut i = Vector2::zeros();
    for _ in 0..200 {
        let (psi, l) = map.psi_and_jacobian(&i);
        let f = r * i + omega_el * j * psi - u;
        if f.amax() < 1e-11 {
            return i;
        }
        let df = Matrix2::identity() * r + omega_el * j * l;
        let step = df.lu().solve(&f).expect("regular Jacobian");
        let scale = (2.0 / step.amax()).min(1.0);
        i -= step * scale;
    }
    panic!("steady-state Newton did not converge");
}

#[test]
fn ideal_source_steady_state_solves_the_voltage_equation() {
    let (mut config, machine) = common::default_setup();
    let r = machine.rsm.stator_resistance_ohm;
    let n_p = f64::from(machine.rsm.pole_pairs);
    // (torque for the MTPA current that defines u, mechanical speed, interpolation)
    let cases = [
        (58.0, 157.0, FluxInterpolation::Bilinear),
        (14.5, 100.0, FluxInterpolation::Bilinear),
        (-29.0, -157.0, FluxInterpolation::Bilinear),
        (58.0, 157.0, FluxInterpolation::Smooth),
    ];
    for (torque, speed, interpolation) in cases {
        config.plant.flux_interpolation = interpolation;
        let map = FemFluxMap::from_machine_data(
            &machine,
            match interpolation {
                FluxInterpolation::Bilinear => Interpolation::Bilinear,
                FluxInterpolation::Smooth => Interpolation::Hermite,
            },
        );
        let i_mtpa = common::mtpa_current_a(&machine, torque);
        let j = Matrix2::new(0.0, -1.0, 1.0, 0.0);
        let u = r * i_mtpa + n_p * speed * j * map.psi_dq_wb(&i_mtpa);
        let expected = solve_steady_state(&map, r, n_p * speed, &u);

        let mut plant = Plant::with_shaft_mode(&config, &machine, speed, ShaftMode::SpeedSource)
            .expect("plant builds");
        // Ramp the voltage up over 0.2 s (a step from zero flux would overshoot the map),
        // then hold: the slowest flux mode decays with about R/L_dd = 5 1/s, so 4 s leave
        // less than 1e-8 of it.
        for k in 1..=100 {
            plant.advance_dq_voltage(&(u * (f64::from(k) / 100.0)), 0.002, speed);
        }
        plant.advance_dq_voltage(&u, 4.0, speed);
        let truth = plant.truth();
        let i = Vector2::from(truth.i_dq_a);
        assert!(
            (i - expected).amax() < 1e-6,
            "{torque} N*m at {speed} rad/s ({interpolation:?}): plant {i:?} vs solution {expected:?}"
        );
        assert!((truth.omega_m_rad_s - speed).abs() == 0.0);
        assert_eq!(plant.diagnostics().out_of_map_evaluations, 0);
    }
}
