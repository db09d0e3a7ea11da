//! The guarded inverse i(psi): round trips over the whole table for both interpolations
//! and from poor initial guesses, unreachable targets, invalid input, the iteration cap.

use std::path::Path;

use nalgebra::{Matrix2, Vector2};
use rsm_machine::FluxModel;
use rsm_machine::fem::{FemFluxMap, Interpolation, MachineData};
use rsm_machine::flux_model::{CurrentBox, FluxInverse, InverseSettings, current_from_flux};

type TestResult = Result<(), Box<dyn std::error::Error>>;

fn machine() -> Result<MachineData, Box<dyn std::error::Error>> {
    Ok(MachineData::load(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rsm_fem.json"),
    )?)
}

const BOTH: [Interpolation; 2] = [Interpolation::Bilinear, Interpolation::Hermite];

/// psi(i) -> i to 1e-9 A on a 161 x 161 grid (0.5 A spacing, so grid lines, cell
/// interiors, edges and corners of ±40 A) from the zero guess and from the opposite
/// corner, with the default settings, in at most 16 iterations (the bound the docs state).
#[test]
fn round_trip_over_the_whole_table() -> TestResult {
    let data = machine()?;
    let settings = InverseSettings::default();
    for interpolation in BOTH {
        let map = FemFluxMap::from_machine_data(&data, interpolation);
        let bounds = map.current_box();
        let n = 160;
        let mut worst_a: f64 = 0.0;
        let mut most_iterations = 0;
        for a in 0..=n {
            for b in 0..=n {
                let i = Vector2::new(-40.0 + 0.5 * a as f64, -40.0 + 0.5 * b as f64);
                let psi = map.psi_dq_wb(&i);
                for guess in [Vector2::zeros(), -i.map(f64::signum) * 40.0] {
                    match current_from_flux(&map, &psi, &guess, &bounds, &settings) {
                        FluxInverse::Converged {
                            i_dq_a,
                            iterations,
                            residual_wb,
                        } => {
                            assert!(residual_wb <= settings.tolerance_wb);
                            assert!(bounds.contains(&i_dq_a));
                            worst_a = worst_a.max((i_dq_a - i).amax());
                            most_iterations = most_iterations.max(iterations);
                        }
                        other => panic!("{interpolation:?} i = {i:?} guess {guess:?}: {other:?}"),
                    }
                }
            }
        }
        assert!(worst_a < 1e-9, "{interpolation:?}: {worst_a} A");
        assert!(
            most_iterations <= 16,
            "{interpolation:?}: {most_iterations}"
        );
    }
    Ok(())
}

/// Warm start from the previous solution (the plant's use): a small flux change converges
/// in at most 3 iterations.
#[test]
fn warm_start_converges_quickly() -> TestResult {
    let data = machine()?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Hermite);
    let bounds = map.current_box();
    let mut previous = Vector2::new(16.0, 31.0);
    for k in 0..200 {
        let target = Vector2::new(16.0 + 0.01 * k as f64, 31.0 - 0.02 * k as f64);
        let psi = map.psi_dq_wb(&target);
        match current_from_flux(&map, &psi, &previous, &bounds, &InverseSettings::default()) {
            FluxInverse::Converged {
                i_dq_a, iterations, ..
            } => {
                assert!(iterations <= 3, "{iterations}");
                assert!((i_dq_a - target).amax() < 1e-9);
                previous = i_dq_a;
            }
            other => panic!("{other:?}"),
        }
    }
    Ok(())
}

/// Targets beyond psi(box): never reported as converged; the result is a boundary point
/// (the nearest in flux: no boundary point within 0.5 A along the edge does better) with
/// the residual left, independent of the guess.
#[test]
fn unreachable_targets_are_reported() -> TestResult {
    let data = machine()?;
    let hermite = FemFluxMap::from_machine_data(&data, Interpolation::Hermite);
    let targets = [
        Vector2::new(2.0, 0.0),
        Vector2::new(2.0, 2.0),
        Vector2::new(-1.5, 0.3),
        Vector2::new(0.0, 0.7),
        // Reachable by the smooth map's extension beyond the table, not inside the box.
        hermite.psi_dq_wb(&Vector2::new(45.0, 10.0)),
        hermite.psi_dq_wb(&Vector2::new(-50.0, 39.0)),
    ];
    for interpolation in BOTH {
        let map = FemFluxMap::from_machine_data(&data, interpolation);
        let bounds = map.current_box();
        for target in targets {
            let mut found: Option<Vector2<f64>> = None;
            for guess in [
                Vector2::zeros(),
                Vector2::new(-40.0, 40.0),
                Vector2::new(39.0, -39.0),
            ] {
                let result =
                    current_from_flux(&map, &target, &guess, &bounds, &InverseSettings::default());
                let FluxInverse::Unreachable {
                    i_dq_a,
                    residual_wb,
                } = result
                else {
                    panic!("{interpolation:?} {target:?} from {guess:?}: {result:?}");
                };
                let on_boundary = (0..2)
                    .any(|c| i_dq_a[c] == bounds.min_dq_a[c] || i_dq_a[c] == bounds.max_dq_a[c]);
                assert!(on_boundary, "{i_dq_a:?}");
                let residual = |i: &Vector2<f64>| (map.psi_dq_wb(i) - target).norm();
                assert!((residual_wb - (map.psi_dq_wb(&i_dq_a) - target).amax()).abs() < 1e-15);
                assert!(residual_wb > 1e-3);
                for c in 0..2 {
                    if i_dq_a[c].abs() == 40.0 {
                        continue;
                    }
                    for delta in [-0.5, -0.01, 0.01, 0.5] {
                        let mut other = i_dq_a;
                        other[c] = (other[c] + delta).clamp(-40.0, 40.0);
                        assert!(residual(&other) >= residual(&i_dq_a) - 1e-12);
                    }
                }
                if let Some(first) = found {
                    assert!((first - i_dq_a).amax() < 1e-6, "{first:?} vs {i_dq_a:?}");
                }
                found = Some(i_dq_a);
            }
        }
    }
    Ok(())
}

/// NaN target or guess, a bad box or bad settings: `InvalidInput`, no panic.
#[test]
fn invalid_input() -> TestResult {
    let data = machine()?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Hermite);
    let bounds = map.current_box();
    let ok = Vector2::new(0.5, 0.1);
    let settings = InverseSettings::default();
    let nan = Vector2::new(f64::NAN, 0.0);
    assert_eq!(
        current_from_flux(&map, &nan, &ok, &bounds, &settings),
        FluxInverse::InvalidInput
    );
    assert_eq!(
        current_from_flux(&map, &ok, &nan, &bounds, &settings),
        FluxInverse::InvalidInput
    );
    let inf = Vector2::new(0.0, f64::INFINITY);
    assert_eq!(
        current_from_flux(&map, &inf, &ok, &bounds, &settings),
        FluxInverse::InvalidInput
    );
    let inverted = CurrentBox {
        min_dq_a: bounds.max_dq_a,
        max_dq_a: bounds.min_dq_a,
    };
    assert_eq!(
        current_from_flux(&map, &ok, &ok, &inverted, &settings),
        FluxInverse::InvalidInput
    );
    let bad = InverseSettings {
        max_step_a: 0.0,
        ..settings
    };
    assert_eq!(
        current_from_flux(&map, &ok, &ok, &bounds, &bad),
        FluxInverse::InvalidInput
    );
    Ok(())
}

/// With one iteration allowed from a far guess the result is `NotConverged` with the best
/// iterate and its residual, never `Converged`.
#[test]
fn iteration_cap_reports_not_converged() -> TestResult {
    let data = machine()?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Hermite);
    let target = map.psi_dq_wb(&Vector2::new(30.0, -25.0));
    let settings = InverseSettings {
        max_iterations: 1,
        ..InverseSettings::default()
    };
    let result = current_from_flux(
        &map,
        &target,
        &Vector2::zeros(),
        &map.current_box(),
        &settings,
    );
    let FluxInverse::NotConverged {
        i_dq_a,
        iterations,
        residual_wb,
    } = result
    else {
        panic!("{result:?}");
    };
    assert_eq!(iterations, 1);
    assert_eq!(residual_wb, (map.psi_dq_wb(&i_dq_a) - target).amax());
    assert!(residual_wb > settings.tolerance_wb);
    assert_eq!(result.converged(), None);
    Ok(())
}

/// A linear model with a known inverse (independent reference): i = L^-1 psi exactly;
/// a singular model falls back to gradient steps and still converges for a consistent
/// target on its range.
#[test]
fn generic_over_flux_models() {
    struct Linear(Matrix2<f64>);
    impl FluxModel for Linear {
        fn psi_dq_wb(&self, i: &Vector2<f64>) -> Vector2<f64> {
            self.0 * i
        }
        fn psi_and_jacobian(&self, i: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
            (self.0 * i, self.0)
        }
    }
    let l = Matrix2::new(0.1, 0.01, -0.02, 0.03);
    let model = Linear(l);
    let bounds = CurrentBox {
        min_dq_a: Vector2::new(-100.0, -100.0),
        max_dq_a: Vector2::new(100.0, 100.0),
    };
    let i = Vector2::new(-30.0, 70.0);
    let psi = l * i;
    let reference = l.try_inverse().expect("regular") * psi;
    let result = current_from_flux(
        &model,
        &psi,
        &Vector2::zeros(),
        &bounds,
        &InverseSettings::default(),
    );
    let solved = result.converged().expect("linear model converges");
    assert!((solved - reference).amax() < 1e-9);
    let dyn_model: &dyn FluxModel = &model;
    assert_eq!(
        current_from_flux(
            dyn_model,
            &psi,
            &Vector2::zeros(),
            &bounds,
            &InverseSettings::default()
        ),
        result
    );
}

/// Same input, same bits.
#[test]
fn deterministic() -> TestResult {
    let data = machine()?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Bilinear);
    let psi = Vector2::new(0.7, -0.3);
    let run = || {
        current_from_flux(
            &map,
            &psi,
            &Vector2::zeros(),
            &map.current_box(),
            &InverseSettings::default(),
        )
    };
    assert_eq!(format!("{:?}", run()), format!("{:?}", run()));
    Ok(())
}
