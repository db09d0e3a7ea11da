//! The FEM flux map: exact at the grid points, Jacobians against central finite
//! differences, C1 continuity of the smooth option, monotonicity and the P-matrix property
//! (unique inverse), behaviour outside the table, symmetries, reduced inductances.

use std::path::Path;

use nalgebra::{Matrix2, Vector2};
use rsm_machine::FluxModel;
use rsm_machine::fem::{FemFluxMap, FemTables, Interpolation, MachineData};
use rsm_machine::flux_model::reduced_inductances;

type TestResult = Result<(), Box<dyn std::error::Error>>;

const BOTH: [Interpolation; 2] = [Interpolation::Bilinear, Interpolation::Hermite];

fn machine() -> Result<MachineData, Box<dyn std::error::Error>> {
    Ok(MachineData::load(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rsm_fem.json"),
    )?)
}

/// Deterministic pseudo-random numbers in [0, 1) (64-bit LCG, top 53 bits).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn current(&mut self, range_a: f64) -> Vector2<f64> {
        Vector2::new(
            range_a * (2.0 * self.next() - 1.0),
            range_a * (2.0 * self.next() - 1.0),
        )
    }
}

/// Central finite-difference Jacobian with step `h` (A).
fn fd_jacobian(map: &impl FluxModel, i: &Vector2<f64>, h: f64) -> Matrix2<f64> {
    let mut jac = Matrix2::zeros();
    for c in 0..2 {
        let mut step = Vector2::zeros();
        step[c] = h;
        let column = (map.psi_dq_wb(&(i + step)) - map.psi_dq_wb(&(i - step))) / (2.0 * h);
        jac.set_column(c, &column);
    }
    jac
}

/// Distance from `x` to the nearest grid line of a 4 A grid.
fn distance_to_grid_line(x: f64) -> f64 {
    let r = x.rem_euclid(4.0);
    r.min(4.0 - r)
}

#[test]
fn grid_points_reproduced_bit_exactly() -> TestResult {
    let data = machine()?;
    let fem = &data.fem;
    for interpolation in BOTH {
        let map = FemFluxMap::from_machine_data(&data, interpolation);
        for (k, &i_q) in fem.i_q_a.iter().enumerate() {
            for (j, &i_d) in fem.i_d_a.iter().enumerate() {
                let i = Vector2::new(i_d, i_q);
                let psi = map.psi_dq_wb(&i);
                let (psi_j, _) = map.psi_and_jacobian(&i);
                for (got, want) in [(psi.x, fem.psi_d_wb[k][j]), (psi.y, fem.psi_q_wb[k][j])] {
                    assert_eq!(got.to_bits(), want.to_bits(), "{interpolation:?} at {i:?}");
                }
                assert_eq!(psi, psi_j);
            }
        }
    }
    Ok(())
}

/// The layout [i_q][i_d]: d is the high-inductance axis, L_dd(0) = 0.097 H and
/// L_qq(0) = 0.029 H (authors-simulation §3.4; the authors' `Ls` are numerical gradients
/// on the grid, so the comparison is with the first cell, to 1 mH).
#[test]
fn orientation_d_is_the_high_inductance_axis() -> TestResult {
    let data = machine()?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Bilinear);
    let (_, jac) = map.psi_and_jacobian(&Vector2::zeros());
    assert!((jac[(0, 0)] - 0.097).abs() < 1e-3, "{jac}");
    assert!((jac[(1, 1)] - 0.029).abs() < 1e-3, "{jac}");
    Ok(())
}

/// Away from grid lines (>= 0.01 A) both Jacobians equal central differences with
/// h = 1e-5 A: the truncation error h^2 |psi'''| / 6 (|psi'''| < 0.1 H/A^2 for the cubic
/// patches, 0 for bilinear) plus rounding 1e-16 / h gives < 1e-10 H.
#[test]
fn jacobian_matches_finite_differences_inside_cells() -> TestResult {
    let data = machine()?;
    for interpolation in BOTH {
        let map = FemFluxMap::from_machine_data(&data, interpolation);
        let mut rng = Lcg(7);
        let mut checked = 0;
        while checked < 2000 {
            let i = rng.current(39.99);
            if distance_to_grid_line(i.x) < 0.01 || distance_to_grid_line(i.y) < 0.01 {
                continue;
            }
            let (_, jac) = map.psi_and_jacobian(&i);
            let fd = fd_jacobian(&map, &i, 1e-5);
            assert!(
                (jac - fd).amax() < 1e-10,
                "{interpolation:?} at {i:?}: {jac} vs {fd}"
            );
            checked += 1;
        }
    }
    Ok(())
}

/// The smooth option everywhere, on and across grid lines and outside the table: C1, so
/// the central difference with h = 1e-6 A straddling a grid line errs by at most
/// h * (jump of psi'') <= 1e-6 * 0.05 H/A.
#[test]
fn hermite_jacobian_matches_finite_differences_everywhere() -> TestResult {
    let data = machine()?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Hermite);
    let mut rng = Lcg(11);
    let mut points: Vec<Vector2<f64>> = (0..2000).map(|_| rng.current(48.0)).collect();
    for &a in &data.fem.i_d_a {
        for &b in &data.fem.i_q_a {
            points.push(Vector2::new(a, b));
            points.push(Vector2::new(a, b + 1.3));
            points.push(Vector2::new(a + 2.1, b));
        }
    }
    for i in points {
        let (_, jac) = map.psi_and_jacobian(&i);
        let fd = fd_jacobian(&map, &i, 1e-6);
        assert!((jac - fd).amax() < 5e-8, "at {i:?}: {jac} vs {fd}");
    }
    Ok(())
}

/// The Jacobian of the smooth option is continuous across every grid line (one-sided
/// values 1e-9 A apart agree to 1e-9 H); the bilinear one jumps (which is why only the
/// smooth option serves MTPA).
#[test]
fn hermite_derivative_continuous_across_cell_boundaries() -> TestResult {
    let data = machine()?;
    let smooth = FemFluxMap::from_machine_data(&data, Interpolation::Hermite);
    let bilinear = FemFluxMap::from_machine_data(&data, Interpolation::Bilinear);
    let eps = 1e-9;
    let mut largest_bilinear_jump: f64 = 0.0;
    let mut rng = Lcg(3);
    for &line in &data.fem.i_d_a {
        for _ in 0..20 {
            let other = 40.0 * (2.0 * rng.next() - 1.0);
            for (below, above) in [
                (
                    Vector2::new(line - eps, other),
                    Vector2::new(line + eps, other),
                ),
                (
                    Vector2::new(other, line - eps),
                    Vector2::new(other, line + eps),
                ),
            ] {
                let jump =
                    (smooth.psi_and_jacobian(&above).1 - smooth.psi_and_jacobian(&below).1).amax();
                assert!(jump < 1e-9, "jump {jump} H at {below:?}");
                if line.abs() < 40.0 {
                    let jump_b = (bilinear.psi_and_jacobian(&above).1
                        - bilinear.psi_and_jacobian(&below).1)
                        .amax();
                    largest_bilinear_jump = largest_bilinear_jump.max(jump_b);
                }
            }
        }
    }
    assert!(largest_bilinear_jump > 1e-3, "{largest_bilinear_jump}");
    Ok(())
}

/// Own-axis monotonicity and the P-matrix property on a dense 401 x 401 grid over the
/// table (plus offsets off the grid lines): L_dd > 0, L_qq > 0, det J > 0, so by the
/// Gale-Nikaido theorem psi(i) is injective on the box and the inverse is unique. For
/// bilinear the cell-wise Jacobian is checked on cell interiors.
#[test]
fn monotone_and_p_matrix_over_the_table() -> TestResult {
    let data = machine()?;
    for interpolation in BOTH {
        let map = FemFluxMap::from_machine_data(&data, interpolation);
        let n = 400;
        for a in 0..=n {
            for b in 0..=n {
                let i = Vector2::new(
                    (-40.0 + 80.0 * a as f64 / n as f64 + 0.013).min(40.0),
                    (-40.0 + 80.0 * b as f64 / n as f64 + 0.007).min(40.0),
                );
                let (_, jac) = map.psi_and_jacobian(&i);
                assert!(
                    jac[(0, 0)] > 0.0 && jac[(1, 1)] > 0.0,
                    "{interpolation:?} {i:?} {jac}"
                );
                assert!(jac.determinant() > 0.0, "{interpolation:?} {i:?} {jac}");
            }
        }
    }
    Ok(())
}

/// Bilinear outside ±40 A: the current is clamped per axis, psi equals the edge value
/// bit for bit and the Jacobian column of the clamped axis is zero.
#[test]
fn bilinear_clamps_outside_the_table() -> TestResult {
    let data = machine()?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Bilinear);
    for (outside, edge, clamped) in [
        (
            Vector2::new(45.0, 10.3),
            Vector2::new(40.0, 10.3),
            [true, false],
        ),
        (
            Vector2::new(-70.0, -3.1),
            Vector2::new(-40.0, -3.1),
            [true, false],
        ),
        (
            Vector2::new(12.7, 41.0),
            Vector2::new(12.7, 40.0),
            [false, true],
        ),
        (
            Vector2::new(-50.0, -50.0),
            Vector2::new(-40.0, -40.0),
            [true, true],
        ),
    ] {
        let (psi, jac) = map.psi_and_jacobian(&outside);
        assert_eq!(psi, map.psi_dq_wb(&edge));
        for (c, &is_clamped) in clamped.iter().enumerate() {
            let column_zero = jac.column(c).iter().all(|&v| v == 0.0);
            assert_eq!(column_zero, is_clamped, "{outside:?}: {jac}");
        }
    }
    Ok(())
}

/// Hermite outside ±40 A: along the outward normal of an edge psi is affine with the
/// edge's normal derivative (first-order Taylor extension), in a corner region bilinear in
/// the two distances (the twist term); value and Jacobian continuous at the edge.
#[test]
fn hermite_extends_linearly_outside_the_table() -> TestResult {
    let data = machine()?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Hermite);
    for (edge, normal) in [
        (Vector2::new(40.0, 10.3), Vector2::new(1.0, 0.0)),
        (Vector2::new(-40.0, -3.1), Vector2::new(-1.0, 0.0)),
        (Vector2::new(12.7, 40.0), Vector2::new(0.0, 1.0)),
        (Vector2::new(-31.0, -40.0), Vector2::new(0.0, -1.0)),
    ] {
        let (psi_edge, jac_edge) = map.psi_and_jacobian(&edge);
        for s in [1e-9, 0.5, 5.0, 30.0] {
            let (psi, jac) = map.psi_and_jacobian(&(edge + normal * s));
            assert!(
                (psi - (psi_edge + jac_edge * normal * s)).amax() < 1e-12,
                "{edge:?} {s}"
            );
            assert!(((jac - jac_edge) * normal).amax() < 1e-12, "{edge:?} {s}");
        }
        let inside = map.psi_and_jacobian(&(edge - normal * 1e-9)).1;
        let outside = map.psi_and_jacobian(&(edge + normal * 1e-9)).1;
        assert!((inside - outside).amax() < 1e-9, "{edge:?}");
    }
    for corner in [
        Vector2::new(40.0f64, 40.0),
        Vector2::new(-40.0, 40.0),
        Vector2::new(40.0, -40.0),
    ] {
        let out = Vector2::new(corner.x.signum(), corner.y.signum());
        let psi = |a: f64, b: f64| map.psi_dq_wb(&(corner + Vector2::new(a * out.x, b * out.y)));
        let mixed = |a: f64, b: f64| psi(a, b) - psi(a, 0.0) - psi(0.0, b) + psi(0.0, 0.0);
        for (a, b) in [(1.0, 2.0), (3.0, 0.5)] {
            assert!(
                (mixed(2.0 * a, b) - mixed(a, b) * 2.0).amax() < 1e-12,
                "{corner:?}"
            );
            assert!(
                (mixed(a, 3.0 * b) - mixed(a, b) * 3.0).amax() < 1e-12,
                "{corner:?}"
            );
        }
    }
    Ok(())
}

/// NaN in, NaN out (no panic), for both interpolations.
#[test]
fn nan_current_gives_nan_flux() -> TestResult {
    let data = machine()?;
    for interpolation in BOTH {
        let map = FemFluxMap::from_machine_data(&data, interpolation);
        let (psi, _) = map.psi_and_jacobian(&Vector2::new(f64::NAN, 1.0));
        assert!(psi.x.is_nan() && psi.y.is_nan(), "{interpolation:?}");
    }
    Ok(())
}

/// The shipped data: point symmetry psi(-i) = -psi(i) holds to 8.5 mWb (FEM noise), the
/// axis mirror psi_q(i_d, -i_q) = -psi_q(i_d, i_q) does not (95 mWb: psi_q(i_d, 0) is
/// +-43 mWb at i_d = +-40 A). The MTPA branch choice and its mirror test rest on this.
#[test]
fn data_symmetry() -> TestResult {
    let data = machine()?;
    let fem = &data.fem;
    let n = fem.i_d_a.len();
    assert!((0..n).all(|k| fem.i_d_a[k] == -fem.i_d_a[n - 1 - k] && fem.i_q_a[k] == -fem.i_q_a[n - 1 - k]));
    let mut point: f64 = 0.0;
    let mut mirror: f64 = 0.0;
    for k in 0..n {
        for j in 0..n {
            point = point
                .max((fem.psi_d_wb[k][j] + fem.psi_d_wb[n - 1 - k][n - 1 - j]).abs())
                .max((fem.psi_q_wb[k][j] + fem.psi_q_wb[n - 1 - k][n - 1 - j]).abs());
            mirror = mirror
                .max((fem.psi_d_wb[k][j] - fem.psi_d_wb[n - 1 - k][j]).abs())
                .max((fem.psi_q_wb[k][j] + fem.psi_q_wb[n - 1 - k][j]).abs());
        }
    }
    assert!(point < 0.0086, "point symmetry error {point}");
    assert!(mirror > 0.09, "mirror symmetry error {mirror}");
    Ok(())
}

/// Point-symmetrised tables (psi(-i) = -psi(i) exactly on the grid) give interpolants
/// with the same symmetry off the grid, to rounding, for both options.
#[test]
fn interpolation_preserves_point_symmetry() -> TestResult {
    let data = machine()?;
    let fem = &data.fem;
    let n = fem.i_d_a.len();
    let odd = |t: &Vec<Vec<f64>>| -> Vec<Vec<f64>> {
        (0..n)
            .map(|k| {
                (0..n)
                    .map(|j| 0.5 * (t[k][j] - t[n - 1 - k][n - 1 - j]))
                    .collect()
            })
            .collect()
    };
    let tables = symmetric_tables(fem, odd(&fem.psi_d_wb), odd(&fem.psi_q_wb));
    tables.validate(2)?;
    for interpolation in BOTH {
        let map = FemFluxMap::new(&tables, interpolation)?;
        let mut rng = Lcg(5);
        for _ in 0..2000 {
            let i = rng.current(45.0);
            let (p, jp) = map.psi_and_jacobian(&i);
            let (m, jm) = map.psi_and_jacobian(&-i);
            assert!((p + m).amax() < 1e-14, "{interpolation:?} {i:?}");
            if interpolation == Interpolation::Hermite {
                assert!((jp - jm).amax() < 1e-12, "{i:?}");
            }
        }
    }
    Ok(())
}

/// Tables with the given fluxes on the shipped grid, torque by eq. 2.
fn symmetric_tables(fem: &FemTables, psi_d: Vec<Vec<f64>>, psi_q: Vec<Vec<f64>>) -> FemTables {
    let torque = (0..fem.i_q_a.len())
        .map(|k| {
            (0..fem.i_d_a.len())
                .map(|j| 3.0 * (fem.i_q_a[k] * psi_d[k][j] - fem.i_d_a[j] * psi_q[k][j]))
                .collect()
        })
        .collect();
    FemTables {
        i_d_a: fem.i_d_a.clone(),
        i_q_a: fem.i_q_a.clone(),
        psi_d_wb: psi_d,
        psi_q_wb: psi_q,
        torque_nm: torque,
    }
}

#[test]
fn new_validates_the_tables() -> TestResult {
    let data = machine()?;
    let mut tables = data.fem.clone();
    tables.psi_q_wb[2][2] = f64::NAN;
    let err = FemFluxMap::new(&tables, Interpolation::Hermite).expect_err("NaN table");
    assert_eq!(err.field, "fem.psi_q_wb[2][2]");
    Ok(())
}

#[test]
fn current_box_is_the_table_range() -> TestResult {
    let data = machine()?;
    let bounds = FemFluxMap::from_machine_data(&data, Interpolation::Hermite).current_box();
    assert_eq!(bounds.min_dq_a, Vector2::new(-40.0, -40.0));
    assert_eq!(bounds.max_dq_a, Vector2::new(40.0, 40.0));
    Ok(())
}

/// L_dy, L_qy by their definition (authors-simulation §2.1), on the FEM map's Jacobian and
/// on a hand-made one; `None` where an own-axis inductance is zero.
#[test]
fn reduced_inductances_by_definition() -> TestResult {
    let jac = Matrix2::new(0.08, -0.004, -0.003, 0.03);
    let reduced = reduced_inductances(&jac).expect("regular");
    assert_eq!(reduced.l_dy_h, 0.08 - (-0.004 * -0.003) / 0.03);
    assert_eq!(reduced.l_qy_h, 0.03 - (-0.004 * -0.003) / 0.08);
    let data = machine()?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Bilinear);
    let (_, jac) = map.psi_and_jacobian(&Vector2::new(16.45, 31.99));
    let reduced = reduced_inductances(&jac).expect("inside the table");
    // L_dy = det J / L_qq and L_qy = det J / L_dd.
    let det = jac.determinant();
    assert!((reduced.l_dy_h - det / jac[(1, 1)]).abs() < 1e-15);
    assert!((reduced.l_qy_h - det / jac[(0, 0)]).abs() < 1e-15);
    // Clamped region: L_dd = 0 there.
    let (_, jac) = map.psi_and_jacobian(&Vector2::new(45.0, 0.0));
    assert_eq!(reduced_inductances(&jac), None);
    Ok(())
}
