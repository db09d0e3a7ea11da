//! The bilinear FEM map's closed-form inverse (`FluxModel::inverse_with_jacobian`) against
//! the guarded Newton inverse (`current_from_flux`, the independent reference), its
//! fallbacks, and the O(1) cell search against an independent bilinear interpolation on
//! uniform and non-uniform grids.

use std::path::Path;

use nalgebra::{Matrix2, Vector2};
use rsm_machine::FluxModel;
use rsm_machine::fem::{FemFluxMap, FemTables, Interpolation, MachineData};
use rsm_machine::flux_model::{CurrentBox, FluxInverse, InverseSettings, current_from_flux};

type TestResult = Result<(), Box<dyn std::error::Error>>;

fn machine() -> Result<MachineData, Box<dyn std::error::Error>> {
    Ok(MachineData::load(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rsm_fem.json"),
    )?)
}

/// A small deterministic generator (xorshift) for test points.
struct Points(u64);

impl Points {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn current(&mut self, range_a: f64) -> Vector2<f64> {
        Vector2::new(
            range_a * (2.0 * self.next() - 1.0),
            range_a * (2.0 * self.next() - 1.0),
        )
    }
}

/// The bilinear interpolant of `tables` at `i` by a linear search of the cell (independent
/// of the map's code), `None` outside the grid.
fn reference_bilinear(tables: &FemTables, i: &Vector2<f64>) -> Option<Vector2<f64>> {
    let cell = |grid: &[f64], x: f64| {
        (x >= grid[0] && x <= grid[grid.len() - 1]).then(|| {
            let j = (0..grid.len() - 1)
                .find(|&j| x < grid[j + 1])
                .unwrap_or(grid.len() - 2);
            (j, (x - grid[j]) / (grid[j + 1] - grid[j]))
        })
    };
    let (j, u) = cell(&tables.i_d_a, i.x)?;
    let (k, v) = cell(&tables.i_q_a, i.y)?;
    let at = |t: &[Vec<f64>]| {
        (1.0 - v) * ((1.0 - u) * t[k][j] + u * t[k][j + 1])
            + v * ((1.0 - u) * t[k + 1][j] + u * t[k + 1][j + 1])
    };
    Some(Vector2::new(at(&tables.psi_d_wb), at(&tables.psi_q_wb)))
}

/// The shipped tables with every other grid line dropped on the negative side (spacing 8 A
/// below 0, 4 A above): a non-uniform grid.
fn non_uniform(tables: &FemTables) -> FemTables {
    let keep: Vec<usize> = (0..tables.i_d_a.len())
        .filter(|&j| tables.i_d_a[j] >= 0.0 || j % 2 == 0)
        .collect();
    let pick = |t: &[Vec<f64>]| -> Vec<Vec<f64>> {
        keep.iter()
            .map(|&k| keep.iter().map(|&j| t[k][j]).collect())
            .collect()
    };
    FemTables {
        i_d_a: keep.iter().map(|&j| tables.i_d_a[j]).collect(),
        i_q_a: keep.iter().map(|&k| tables.i_q_a[k]).collect(),
        psi_d_wb: pick(&tables.psi_d_wb),
        psi_q_wb: pick(&tables.psi_q_wb),
        torque_nm: pick(&tables.torque_nm),
    }
}

/// Round trips psi(i) -> i for the points of `currents` from the given guesses: the
/// closed form agrees with Newton to 1e-9 A, meets the tolerance, stays in the box, and
/// returns the map's Jacobian at the solution. Returns how many solves took the closed
/// form (0 iterations).
fn check_round_trips(
    map: &FemFluxMap,
    currents: &[Vector2<f64>],
    guesses: impl Fn(&Vector2<f64>) -> Vec<Vector2<f64>>,
) -> usize {
    let settings = InverseSettings::default();
    let bounds = map.current_box();
    let mut closed_form = 0;
    for i in currents {
        let psi = map.psi_dq_wb(i);
        for guess in guesses(i) {
            let (result, jacobian) = map.inverse_with_jacobian(&psi, &guess, &bounds, &settings);
            let FluxInverse::Converged {
                i_dq_a,
                iterations,
                residual_wb,
            } = result
            else {
                panic!("i = {i:?} guess {guess:?}: {result:?}");
            };
            let newton = current_from_flux(map, &psi, &guess, &bounds, &settings)
                .converged()
                .expect("Newton converges");
            assert!((i_dq_a - newton).amax() < 1e-9, "{i_dq_a:?} vs {newton:?}");
            assert!((i_dq_a - i).amax() < 1e-9, "{i_dq_a:?} vs {i:?}");
            assert!(residual_wb <= settings.tolerance_wb);
            assert!((map.psi_dq_wb(&i_dq_a) - psi).amax() <= settings.tolerance_wb);
            assert!(bounds.contains(&i_dq_a));
            // Inside a cell the Jacobian is the map's; on a grid line that of one of the
            // adjacent cells.
            let matches_a_cell = [(1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]
                .iter()
                .any(|&(sd, sq)| {
                    let nearby = i_dq_a + Vector2::new(sd * 1e-7, sq * 1e-7);
                    (jacobian - map.psi_and_jacobian(&nearby).1).amax() < 1e-6
                });
            assert!(matches_a_cell, "{jacobian} at {i_dq_a:?}");
            closed_form += usize::from(iterations == 0);
        }
    }
    closed_form
}

/// Over the whole table (0.5 A grid: interiors, grid lines, edges, corners) and 2000
/// random points, from the zero guess, the opposite corner and a guess 0.3 A away.
#[test]
fn closed_form_agrees_with_newton_over_the_whole_table() -> TestResult {
    let data = machine()?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Bilinear);
    let mut currents: Vec<Vector2<f64>> = (0..=160)
        .flat_map(|a| {
            (0..=160).map(move |b| Vector2::new(-40.0 + 0.5 * a as f64, -40.0 + 0.5 * b as f64))
        })
        .collect();
    let mut points = Points(0x9e37_79b9_7f4a_7c15);
    currents.extend((0..2000).map(|_| points.current(40.0)));
    let guesses = |i: &Vector2<f64>| {
        vec![
            Vector2::zeros(),
            -i.map(f64::signum) * 40.0,
            i + Vector2::new(0.3, -0.3),
        ]
    };
    let solves = 3 * currents.len();
    let closed_form = check_round_trips(&map, &currents, guesses);
    println!("closed form used in {closed_form} of {solves} solves");
    // Nearly all solves take the closed form, even from the far corner (a miss would still
    // be correct, by the Newton fallback, but slow).
    assert!(
        closed_form * 100 >= solves * 99,
        "{closed_form} of {solves}"
    );
    Ok(())
}

/// The same on a non-uniform grid (binary cell search), against Newton.
#[test]
fn closed_form_on_a_non_uniform_grid() -> TestResult {
    let data = machine()?;
    let tables = non_uniform(&data.fem);
    let map = FemFluxMap::new(&tables, Interpolation::Bilinear)?;
    let mut points = Points(12345);
    let currents: Vec<Vector2<f64>> = (0..3000).map(|_| points.current(40.0)).collect();
    let closed_form = check_round_trips(&map, &currents, |i| {
        vec![Vector2::zeros(), i + Vector2::new(-1.0, 2.0)]
    });
    assert!(
        closed_form * 100 >= 2 * currents.len() * 99,
        "{closed_form}"
    );
    Ok(())
}

/// psi(i) equals the independent bilinear interpolation on the uniform and the non-uniform
/// grid, at random points and exactly on grid lines (the cell search's corner cases).
#[test]
fn evaluation_matches_an_independent_bilinear_interpolation() -> TestResult {
    let data = machine()?;
    for tables in [data.fem.clone(), non_uniform(&data.fem)] {
        let map = FemFluxMap::new(&tables, Interpolation::Bilinear)?;
        let mut points = Points(777);
        let mut currents: Vec<Vector2<f64>> = (0..5000).map(|_| points.current(40.0)).collect();
        for &x in &tables.i_d_a {
            for &y in &tables.i_q_a {
                currents.push(Vector2::new(x, y));
                currents.push(Vector2::new(x, y * 0.37));
            }
        }
        for i in &currents {
            let want = reference_bilinear(&tables, i).expect("inside");
            let got = map.psi_dq_wb(i);
            assert!((got - want).amax() < 1e-15, "{i:?}: {got:?} vs {want:?}");
        }
    }
    Ok(())
}

/// Outside the map, with other bounds and with non-finite input the result is exactly the
/// Newton inverse's.
#[test]
fn fallbacks_are_the_newton_inverse() -> TestResult {
    let data = machine()?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Bilinear);
    let settings = InverseSettings::default();
    let table = map.current_box();
    let inner = CurrentBox {
        min_dq_a: Vector2::new(-20.0, -20.0),
        max_dq_a: Vector2::new(20.0, 20.0),
    };
    let corner = map.psi_dq_wb(&table.max_dq_a);
    let cases = [
        // Beyond the map's flux range.
        (corner * 1.2, Vector2::new(10.0, 10.0), table),
        (Vector2::new(-2.0, 0.1), Vector2::zeros(), table),
        // A point of the map, but other bounds.
        (
            map.psi_dq_wb(&Vector2::new(5.0, 7.0)),
            Vector2::zeros(),
            inner,
        ),
        // Non-finite target or guess.
        (Vector2::new(f64::NAN, 0.1), Vector2::zeros(), table),
        (Vector2::new(0.1, f64::INFINITY), Vector2::zeros(), table),
        (Vector2::new(0.1, 0.1), Vector2::new(f64::NAN, 0.0), table),
    ];
    for (psi, guess, bounds) in cases {
        let (result, _) = map.inverse_with_jacobian(&psi, &guess, &bounds, &settings);
        assert_eq!(
            result,
            current_from_flux(&map, &psi, &guess, &bounds, &settings),
            "{psi:?} from {guess:?}"
        );
    }
    // And the reported kinds: unreachable, and invalid input.
    let (far, _) = map.inverse_with_jacobian(&(corner * 1.2), &Vector2::zeros(), &table, &settings);
    assert!(matches!(far, FluxInverse::Unreachable { .. }), "{far:?}");
    let (nan, jacobian) = map.inverse_with_jacobian(
        &Vector2::new(f64::NAN, 0.0),
        &Vector2::zeros(),
        &table,
        &settings,
    );
    assert_eq!(nan, FluxInverse::InvalidInput);
    assert_eq!(jacobian, Matrix2::zeros());
    Ok(())
}

/// The Hermite map uses the Newton inverse (the trait's default path), with the Jacobian
/// of its last evaluation.
#[test]
fn hermite_map_uses_newton() -> TestResult {
    let data = machine()?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Hermite);
    let settings = InverseSettings::default();
    let i = Vector2::new(16.45, 31.99);
    let psi = map.psi_dq_wb(&i);
    let (result, jacobian) =
        map.inverse_with_jacobian(&psi, &Vector2::zeros(), &map.current_box(), &settings);
    assert_eq!(
        result,
        current_from_flux(&map, &psi, &Vector2::zeros(), &map.current_box(), &settings)
    );
    let solved = result.converged().expect("converges");
    assert_eq!(jacobian, map.psi_and_jacobian(&solved).1);
    Ok(())
}
