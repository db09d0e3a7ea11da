//! MTPA on the smooth FEM map: torque met exactly, optimality (KKT and along the contour,
//! against an independent golden-section search), mirror symmetry on mirror-symmetric
//! data, the zero-torque point, the paper's 58 N*m point, and the table lookup.

use std::path::Path;

use nalgebra::Vector2;
use rsm_machine::fem::{FemFluxMap, FemTables, Interpolation, MachineData};
use rsm_machine::flux_model::torque_gradient_nm_per_a;
use rsm_machine::mtpa::{MtpaError, MtpaPoint, MtpaTable, mtpa_point};
use rsm_machine::{FluxModel, torque_nm};

type TestResult = Result<(), Box<dyn std::error::Error>>;

const POLE_PAIRS: f64 = 2.0;

fn machine() -> Result<MachineData, Box<dyn std::error::Error>> {
    Ok(MachineData::load(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rsm_fem.json"),
    )?)
}

fn smooth_map() -> Result<FemFluxMap, Box<dyn std::error::Error>> {
    Ok(FemFluxMap::from_machine_data(
        &machine()?,
        Interpolation::Hermite,
    ))
}

fn torque_at(map: &impl FluxModel, i: &Vector2<f64>) -> f64 {
    torque_nm(POLE_PAIRS, i, &map.psi_dq_wb(i))
}

/// Independent of the library's solver: the radius on the ray at `theta` where the torque
/// reaches `m` (first crossing), by a 0.25 A march and 200 bisections.
fn contour_radius(map: &impl FluxModel, m: f64, theta: f64) -> f64 {
    let e = Vector2::new(theta.cos(), theta.sin());
    let below = |r: f64| (torque_at(map, &(e * r)) - m) * m.signum() < 0.0;
    let mut hi = 0.25;
    while below(hi) {
        hi += 0.25;
        assert!(hi < 200.0, "no contour at {theta}");
    }
    let mut lo = hi - 0.25;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if below(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Golden-section search of the contour radius over the quadrant of the sign of `m`.
fn golden_section_mtpa(map: &impl FluxModel, m: f64) -> (f64, f64) {
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    let s = m.signum();
    let (mut a, mut b) = (s * 0.2, s * 1.45);
    let r = |theta: f64| contour_radius(map, m, theta);
    let (mut c, mut d) = (b - phi * (b - a), a + phi * (b - a));
    let (mut fc, mut fd) = (r(c), r(d));
    for _ in 0..60 {
        if fc < fd {
            b = d;
            (d, fd) = (c, fc);
            c = b - phi * (b - a);
            fc = r(c);
        } else {
            a = c;
            (c, fc) = (d, fd);
            d = a + phi * (b - a);
            fd = r(d);
        }
    }
    let theta = 0.5 * (a + b);
    (theta, r(theta))
}

fn angle(p: &MtpaPoint) -> f64 {
    p.i_q_a.atan2(p.i_d_a)
}

#[test]
fn table_meets_the_torque_at_every_point() -> TestResult {
    let map = smooth_map()?;
    let table = MtpaTable::compute(
        &map,
        POLE_PAIRS,
        MtpaTable::DEFAULT_POINTS,
        MtpaTable::DEFAULT_MAX_TORQUE_NM,
    )?;
    assert_eq!(table.points().len(), 41);
    assert_eq!(table.points()[0].torque_nm, -72.0);
    assert_eq!(table.points()[20].torque_nm, 0.0);
    assert_eq!(table.points()[40].torque_nm, 72.0);
    for p in table.points() {
        let i = p.i_dq_a();
        assert!((torque_at(&map, &i) - p.torque_nm).abs() < 1e-6, "{p:?}");
        assert_eq!(map.psi_dq_wb(&i), p.psi_dq_wb());
    }
    // Physical invariant: more torque takes more current on the MTPA path.
    for half in [&table.points()[20..], &table.points()[..21]] {
        let norms: Vec<f64> = half.iter().map(|p| p.i_dq_a().norm()).collect();
        let increasing = norms.windows(2).all(|w| w[1] > w[0]);
        let decreasing = norms.windows(2).all(|w| w[1] < w[0]);
        assert!(increasing || decreasing, "{norms:?}");
    }
    Ok(())
}

/// KKT: i parallel to grad m (sine of the angle < 1e-8), torque met to 1e-9 N*m, and
/// the same optimum as an independent golden-section search over the contour radius
/// (|i| to 1e-9 relative, angle to 1e-4 rad: |i| is flat in the angle at the optimum, so
/// golden section resolves the angle only to ~sqrt(eps)).
#[test]
fn optimum_is_stationary_and_matches_an_independent_search() -> TestResult {
    let map = smooth_map()?;
    for m in [-72.0, -58.0, -29.0, -3.6, 1.0, 14.5, 29.0, 58.0, 72.0] {
        let p = mtpa_point(&map, POLE_PAIRS, m)?;
        let i = p.i_dq_a();
        let (psi, jac) = map.psi_and_jacobian(&i);
        let grad = torque_gradient_nm_per_a(POLE_PAIRS, &i, &psi, &jac);
        let sine = (i.x * grad.y - i.y * grad.x) / (i.norm() * grad.norm());
        assert!(sine.abs() < 1e-8, "{m}: {sine}");
        assert!((torque_at(&map, &i) - m).abs() < 1e-9, "{m}");
        let (theta, radius) = golden_section_mtpa(&map, m);
        assert!(
            (i.norm() - radius).abs() < 1e-9 * radius,
            "{m}: {} vs {radius}",
            i.norm()
        );
        assert!(
            (angle(&p) - theta).abs() < 1e-4,
            "{m}: {} vs {theta}",
            angle(&p)
        );
    }
    Ok(())
}

/// The torque gradient used by the optimality condition against central differences.
#[test]
fn torque_gradient_matches_finite_differences() -> TestResult {
    let map = smooth_map()?;
    for i in [
        Vector2::new(16.5, 31.9),
        Vector2::new(-3.3, 7.1),
        Vector2::new(25.0, -38.0),
    ] {
        let (psi, jac) = map.psi_and_jacobian(&i);
        let grad = torque_gradient_nm_per_a(POLE_PAIRS, &i, &psi, &jac);
        let h = 1e-6;
        for c in 0..2 {
            let mut step = Vector2::zeros();
            step[c] = h;
            let fd = (torque_at(&map, &(i + step)) - torque_at(&map, &(i - step))) / (2.0 * h);
            assert!(
                (grad[c] - fd).abs() < 1e-6,
                "{i:?} {c}: {} vs {fd}",
                grad[c]
            );
        }
    }
    Ok(())
}

/// Moving along the torque contour in either direction from the optimum increases |i|
/// (contour points by the independent bisection).
#[test]
fn moving_along_the_contour_increases_the_current() -> TestResult {
    let map = smooth_map()?;
    for m in [-58.0, 14.5, 58.0, 72.0] {
        let p = mtpa_point(&map, POLE_PAIRS, m)?;
        let theta = angle(&p);
        let norm = p.i_dq_a().norm();
        assert!((contour_radius(&map, m, theta) - norm).abs() < 1e-9);
        for delta in [1e-3, 1e-2, 0.1, 0.3] {
            for side in [-1.0, 1.0] {
                let r = contour_radius(&map, m, theta + side * delta);
                assert!(r > norm, "{m} N*m, {}: {r} <= {norm}", side * delta);
            }
        }
    }
    Ok(())
}

/// Zero torque: i = 0 exactly, psi = psi(0) (the FEM table's 1.4 / 0.4 mWb offset).
#[test]
fn zero_torque_is_zero_current() -> TestResult {
    let map = smooth_map()?;
    let p = mtpa_point(&map, POLE_PAIRS, 0.0)?;
    assert_eq!((p.i_d_a, p.i_q_a), (0.0, 0.0));
    assert_eq!(p.psi_dq_wb(), map.psi_dq_wb(&Vector2::zeros()));
    Ok(())
}

/// On mirror-symmetric data (psi_d even and psi_q odd in i_q, built from the shipped
/// tables) MTPA(-m) is MTPA(m) with i_q -> -i_q and psi_q -> -psi_q. The shipped data
/// are only point-symmetric (fem_map.rs `data_symmetry`), so there the mirror is not
/// exact: see `shipped_data_branches`.
#[test]
fn mirror_symmetric_data_gives_mirror_images() -> TestResult {
    let fem = machine()?.fem;
    let n = fem.i_q_a.len();
    let build = |t: &Vec<Vec<f64>>, sign: f64| -> Vec<Vec<f64>> {
        (0..n)
            .map(|k| {
                (0..fem.i_d_a.len())
                    .map(|j| 0.5 * (t[k][j] + sign * t[n - 1 - k][j]))
                    .collect()
            })
            .collect()
    };
    let psi_d = build(&fem.psi_d_wb, 1.0);
    let psi_q = build(&fem.psi_q_wb, -1.0);
    let torque = (0..n)
        .map(|k| {
            (0..fem.i_d_a.len())
                .map(|j| {
                    1.5 * POLE_PAIRS * (fem.i_q_a[k] * psi_d[k][j] - fem.i_d_a[j] * psi_q[k][j])
                })
                .collect()
        })
        .collect();
    let tables = FemTables {
        psi_d_wb: psi_d,
        psi_q_wb: psi_q,
        torque_nm: torque,
        ..fem
    };
    tables.validate(2)?;
    let map = FemFluxMap::new(&tables, Interpolation::Hermite)?;
    let table = MtpaTable::compute(&map, POLE_PAIRS, 41, 72.0)?;
    let points = table.points();
    for k in 0..points.len() {
        let (p, q) = (&points[k], &points[points.len() - 1 - k]);
        assert_eq!(p.torque_nm, -q.torque_nm);
        assert!((p.i_d_a - q.i_d_a).abs() < 1e-9, "{p:?} {q:?}");
        assert!((p.i_q_a + q.i_q_a).abs() < 1e-9, "{p:?} {q:?}");
        assert!((p.psi_d_wb - q.psi_d_wb).abs() < 1e-10, "{p:?} {q:?}");
        assert!((p.psi_q_wb + q.psi_q_wb).abs() < 1e-10, "{p:?} {q:?}");
    }
    Ok(())
}

/// The branch on the shipped data: i_d > 0 for both signs, i_q with the torque's sign;
/// the negative-torque side needs less current (the data's asymmetry).
#[test]
fn shipped_data_branches() -> TestResult {
    let map = smooth_map()?;
    for m in [14.5, 29.0, 58.0] {
        let pos = mtpa_point(&map, POLE_PAIRS, m)?;
        let neg = mtpa_point(&map, POLE_PAIRS, -m)?;
        assert!(pos.i_d_a > 0.0 && pos.i_q_a > 0.0, "{pos:?}");
        assert!(neg.i_d_a > 0.0 && neg.i_q_a < 0.0, "{neg:?}");
        assert!(neg.i_dq_a().norm() < pos.i_dq_a().norm(), "{pos:?} {neg:?}");
    }
    Ok(())
}

/// The paper's operating point at 58 N*m is i_ref = (16.45, 31.99) A with psi_ref =
/// (0.819, 0.417) Wb (the authors' LUT, psi from the bilinear table). The MTPA of the
/// smooth map differs by the interpolation: within 0.2 A and 5 mWb.
#[test]
fn paper_point_at_58_nm() -> TestResult {
    let map = smooth_map()?;
    let p = mtpa_point(&map, POLE_PAIRS, 58.0)?;
    assert!(
        (p.i_d_a - 16.45).abs() < 0.2 && (p.i_q_a - 31.99).abs() < 0.2,
        "{p:?}"
    );
    assert!(
        (p.psi_d_wb - 0.819).abs() < 5e-3 && (p.psi_q_wb - 0.417).abs() < 5e-3,
        "{p:?}"
    );
    // It takes no more current than the paper's point, which also meets 58 N*m to 0.5%
    // on this map.
    let paper = Vector2::new(16.45, 31.99);
    assert!(p.i_dq_a().norm() <= paper.norm());
    assert!((torque_at(&map, &paper) - 58.0).abs() < 0.3);
    Ok(())
}

/// A bilinear map is not C1: its optimality condition jumps at the grid lines, and the
/// 58 N*m optimum lies on one (i_d = 16 A), so the solver refuses instead of returning a
/// non-stationary point.
#[test]
fn bilinear_map_is_refused_where_not_stationary() -> TestResult {
    let map = FemFluxMap::from_machine_data(&machine()?, Interpolation::Bilinear);
    assert_eq!(
        mtpa_point(&map, POLE_PAIRS, 58.0),
        Err(MtpaError::NotStationary { torque_nm: 58.0 })
    );
    Ok(())
}

#[test]
fn invalid_arguments() -> TestResult {
    let map = smooth_map()?;
    assert_eq!(
        MtpaTable::compute(&map, POLE_PAIRS, 1, 72.0),
        Err(MtpaError::TooFewPoints { points: 1 })
    );
    assert!(matches!(
        MtpaTable::compute(&map, POLE_PAIRS, 41, f64::NAN),
        Err(MtpaError::InvalidTorque { .. })
    ));
    assert!(matches!(
        MtpaTable::compute(&map, POLE_PAIRS, 41, -1.0),
        Err(MtpaError::InvalidTorque { .. })
    ));
    assert!(matches!(
        mtpa_point(&map, POLE_PAIRS, f64::INFINITY),
        Err(MtpaError::InvalidTorque { .. })
    ));
    Ok(())
}

/// `reference`: table points returned exactly, linear in between, clamped beyond the
/// range, NaN treated as 0 N*m.
#[test]
fn reference_interpolates_and_clamps() -> TestResult {
    let map = smooth_map()?;
    let table = MtpaTable::compute(&map, POLE_PAIRS, 41, 72.0)?;
    let points = table.points();
    for p in points {
        assert_eq!(table.reference(p.torque_nm), *p);
    }
    let (p, q) = (&points[36], &points[37]);
    let m = 0.25 * p.torque_nm + 0.75 * q.torque_nm;
    let r = table.reference(m);
    assert!((r.i_d_a - (0.25 * p.i_d_a + 0.75 * q.i_d_a)).abs() < 1e-12);
    assert!((r.i_q_a - (0.25 * p.i_q_a + 0.75 * q.i_q_a)).abs() < 1e-12);
    assert!((r.psi_q_wb - (0.25 * p.psi_q_wb + 0.75 * q.psi_q_wb)).abs() < 1e-12);
    assert!((r.torque_nm - m).abs() < 1e-12);
    // Linear interpolation of the convex-ish MTPA path stays within 0.1 A of the exact
    // MTPA point between table points (3.6 N*m spacing).
    let exact = mtpa_point(&map, POLE_PAIRS, m)?;
    assert!(
        (exact.i_dq_a() - r.i_dq_a()).amax() < 0.1,
        "{exact:?} {r:?}"
    );
    assert_eq!(table.reference(100.0), points[40]);
    assert_eq!(table.reference(f64::INFINITY), points[40]);
    assert_eq!(table.reference(-1e9), points[0]);
    assert_eq!(table.reference(f64::NAN), points[20]);
    Ok(())
}
