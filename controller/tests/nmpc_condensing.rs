//! Dense condensing against the un-condensed multiple-shooting QP (15): the condensed
//! Hessian against explicit dense products, the unconstrained condensed solution against
//! the sparse KKT system, and the constrained condensed solution (active-set solver) against
//! clarabel on the multiple-shooting QP with the dynamics as equality constraints.

mod qp_support;

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};
use qp_support::{Rng, StatusClass, clarabel_scaled, hexagon_normals};
use rsm_controller::nmpc::condensing::{Condenser, LinearStage, StageCosts};
use rsm_controller::qp::{ActiveSetQp, QpSettings, QpStatus};

struct Problem {
    stages: Vec<LinearStage>,
    flux_weight: f64,
    terminal: Matrix2<f64>,
    control_weight: Vec<f64>,
    x0: Vector2<f64>,
    state_gradient: Vec<Vector2<f64>>,
    control_gradient: Vec<Vector2<f64>>,
    /// Per stage: rows (a, b) of `a' w_k <= b`.
    rows: Vec<Vec<(Vector2<f64>, f64)>>,
}

fn random_problem(rng: &mut Rng, n: usize) -> Problem {
    let dt = rng.range(1e-4, 2e-3);
    let mut stages = Vec::new();
    for _ in 0..n {
        let (s, c) = (rng.range(0.0, 0.6)).sin_cos();
        let a = Matrix2::new(c, s, -s, c) * rng.range(0.9, 1.0)
            + Matrix2::from_fn(|_, _| rng.range(-0.05, 0.05));
        let b = (Matrix2::identity() + Matrix2::from_fn(|_, _| rng.range(-0.3, 0.3))) * dt;
        let cvec = Vector2::new(rng.range(-1e-3, 1e-3), rng.range(-1e-3, 1e-3));
        stages.push(LinearStage { a, b, c: cvec });
    }
    let t = Matrix2::from_fn(|_, _| rng.range(-1.0, 1.0));
    let terminal = t * t.transpose() * rng.range(0.1, 50.0) + Matrix2::identity() * 0.1;
    let rho = rng.range(200.0, 400.0);
    let normals = hexagon_normals();
    let rows = (0..n)
        .map(|_| {
            let angle = rng.range(0.0, std::f64::consts::TAU);
            let p = Vector2::new(angle.cos(), angle.sin()) * rng.range(0.2, 1.4) * rho;
            let mut r = vec![(p * 2.0, rho * rho - p.norm_squared())];
            for nrm in &normals {
                r.push((*nrm, rho - nrm.dot(&p)));
            }
            r
        })
        .collect();
    Problem {
        stages,
        flux_weight: rng.range(0.1, 1.0),
        terminal,
        control_weight: (0..n).map(|_| rng.range(1e-8, 1e-5)).collect(),
        x0: Vector2::new(rng.range(-0.1, 0.1), rng.range(-0.1, 0.1)),
        state_gradient: (0..=n)
            .map(|_| Vector2::new(rng.range(-0.5, 0.5), rng.range(-0.5, 0.5)))
            .collect(),
        control_gradient: (0..n)
            .map(|_| Vector2::new(rng.range(-1e-4, 1e-4), rng.range(-1e-4, 1e-4)))
            .collect(),
        rows,
    }
}

fn condensed(p: &Problem) -> (DMatrix<f64>, DVector<f64>) {
    let n = p.stages.len();
    let mut c = Condenser::new(n);
    let costs = StageCosts {
        flux_weight: p.flux_weight,
        terminal: &p.terminal,
    };
    let mut h = DMatrix::zeros(2 * n, 2 * n);
    let mut g = DVector::zeros(2 * n);
    let defects: Vec<_> = p.stages.iter().map(|s| s.c).collect();
    assert!(c.hessian(&p.stages, &costs, &p.control_weight, &mut h));
    assert!(c.gradient(
        &p.stages,
        &defects,
        &costs,
        &p.x0,
        &p.state_gradient,
        &p.control_gradient,
        &mut g
    ));
    (h, g)
}

/// The sparse multiple-shooting QP in z = (w_0, x_1, w_1, x_2, ..., w_{N-1}, x_N):
/// objective 1/2 z'Pz + q'z, equalities E z = e (dynamics), inequalities G z <= h.
struct Sparse {
    p: DMatrix<f64>,
    q: DVector<f64>,
    e: DMatrix<f64>,
    e_rhs: DVector<f64>,
    g: DMatrix<f64>,
    g_rhs: DVector<f64>,
}

fn w_index(k: usize) -> usize {
    4 * k
}
fn x_index(k: usize) -> usize {
    4 * (k - 1) + 2
}

fn sparse(p: &Problem) -> Sparse {
    let n = p.stages.len();
    let nz = 4 * n;
    let mut pm = DMatrix::zeros(nz, nz);
    let mut q = DVector::zeros(nz);
    for k in 0..n {
        let wi = w_index(k);
        for d in 0..2 {
            pm[(wi + d, wi + d)] = p.control_weight[k];
            q[wi + d] = p.control_gradient[k][d];
        }
        let xi = x_index(k + 1);
        let qk = if k + 1 == n {
            p.terminal
        } else {
            Matrix2::identity() * p.flux_weight
        };
        for r in 0..2 {
            for c in 0..2 {
                pm[(xi + r, xi + c)] = qk[(r, c)];
            }
            q[xi + r] = p.state_gradient[k + 1][r];
        }
    }
    // x_{k+1} - A_k x_k - B_k w_k = c_k (x_0 given).
    let mut e = DMatrix::zeros(2 * n, nz);
    let mut e_rhs = DVector::zeros(2 * n);
    for k in 0..n {
        let s = &p.stages[k];
        for r in 0..2 {
            e[(2 * k + r, x_index(k + 1) + r)] = 1.0;
            for c in 0..2 {
                e[(2 * k + r, w_index(k) + c)] = -s.b[(r, c)];
                if k > 0 {
                    e[(2 * k + r, x_index(k) + c)] = -s.a[(r, c)];
                }
            }
        }
        let rhs = if k == 0 { s.c + s.a * p.x0 } else { s.c };
        e_rhs[2 * k] = rhs.x;
        e_rhs[2 * k + 1] = rhs.y;
    }
    let m: usize = p.rows.iter().map(Vec::len).sum();
    let mut g = DMatrix::zeros(m, nz);
    let mut g_rhs = DVector::zeros(m);
    let mut row = 0;
    for (k, rows) in p.rows.iter().enumerate() {
        for (a, b) in rows {
            g[(row, w_index(k))] = a.x;
            g[(row, w_index(k) + 1)] = a.y;
            g_rhs[row] = *b;
            row += 1;
        }
    }
    Sparse {
        p: pm,
        q,
        e,
        e_rhs,
        g,
        g_rhs,
    }
}

fn w_of(z: &DVector<f64>, n: usize) -> DVector<f64> {
    DVector::from_fn(2 * n, |i, _| z[w_index(i / 2) + i % 2])
}

/// H against Gamma' Q Gamma + R by explicit dense products.
#[test]
fn condensed_hessian_equals_dense_products() {
    let mut rng = Rng::new(0xc0de_0001);
    for n in [1, 2, 3, 10, 20] {
        for _ in 0..10 {
            let p = random_problem(&mut rng, n);
            let (h, _) = condensed(&p);
            let mut gamma = DMatrix::<f64>::zeros(2 * n, 2 * n);
            for k in 0..n {
                for j in 0..=k {
                    let mut blk = p.stages[j].b;
                    for s in &p.stages[j + 1..=k] {
                        blk = s.a * blk;
                    }
                    gamma.view_mut((2 * k, 2 * j), (2, 2)).copy_from(&blk);
                }
            }
            let mut qbar = DMatrix::<f64>::zeros(2 * n, 2 * n);
            let mut rbar = DMatrix::<f64>::zeros(2 * n, 2 * n);
            for k in 0..n {
                let qk = if k + 1 == n {
                    p.terminal
                } else {
                    Matrix2::identity() * p.flux_weight
                };
                qbar.view_mut((2 * k, 2 * k), (2, 2)).copy_from(&qk);
                rbar[(2 * k, 2 * k)] = p.control_weight[k];
                rbar[(2 * k + 1, 2 * k + 1)] = p.control_weight[k];
            }
            let reference = gamma.transpose() * qbar * &gamma + rbar;
            let err = (&h - &reference).amax();
            assert!(err <= 1e-13 * reference.amax(), "N = {n}: {err:e}");
            assert_eq!(h, h.transpose(), "N = {n}: not exactly symmetric");
        }
    }
}

/// Without inequalities, the condensed minimiser equals the solution of the sparse KKT
/// system `[P E'; E 0] [z; y] = [-q; e]` (LU), and `expand` reproduces its states.
#[test]
fn unconstrained_condensed_solution_equals_sparse_kkt() {
    let mut rng = Rng::new(0xc0de_0002);
    for n in [1, 2, 5, 10, 20] {
        for _ in 0..10 {
            let p = random_problem(&mut rng, n);
            let (h, g) = condensed(&p);
            let w = h.clone().cholesky().expect("SPD").solve(&(-&g));
            let s = sparse(&p);
            let nz = 4 * n;
            let ne = 2 * n;
            let mut kkt = DMatrix::zeros(nz + ne, nz + ne);
            kkt.view_mut((0, 0), (nz, nz)).copy_from(&s.p);
            kkt.view_mut((nz, 0), (ne, nz)).copy_from(&s.e);
            kkt.view_mut((0, nz), (nz, ne)).copy_from(&s.e.transpose());
            let mut rhs = DVector::zeros(nz + ne);
            rhs.rows_mut(0, nz).copy_from(&(-&s.q));
            rhs.rows_mut(nz, ne).copy_from(&s.e_rhs);
            let z = kkt.lu().solve(&rhs).expect("KKT solve");
            let w_ref = w_of(&z, n);
            let err = (&w - &w_ref).amax();
            assert!(
                err <= 1e-8 * w_ref.amax().max(1.0),
                "N = {n}: w error {err:e}"
            );
            let mut x = vec![Vector2::zeros(); n + 1];
            let defects: Vec<_> = p.stages.iter().map(|s| s.c).collect();
            assert!(Condenser::new(n).expand(&p.stages, &defects, &p.x0, &w, &mut x));
            for k in 1..=n {
                let xr = Vector2::new(z[x_index(k)], z[x_index(k) + 1]);
                assert!(
                    (x[k] - xr).amax() <= 1e-9 * xr.amax().max(1e-3),
                    "N = {n}, x_{k}"
                );
            }
        }
    }
}

/// With the linearised disk and the hexagon on every stage, the active-set solution of the
/// condensed QP equals clarabel's solution of the multiple-shooting QP (controls and
/// states), and the objectives agree.
#[test]
fn constrained_condensed_solution_equals_clarabel_on_multiple_shooting_qp() {
    let mut rng = Rng::new(0xc0de_0003);
    let mut active_cases = 0;
    for n in [1, 2, 3, 5, 10, 20] {
        for _ in 0..15 {
            let p = random_problem(&mut rng, n);
            let (h, g) = condensed(&p);
            let m = 7 * n;
            let mut a = DMatrix::zeros(m, 2 * n);
            let mut b = DVector::zeros(m);
            for (k, rows) in p.rows.iter().enumerate() {
                for (f, (row, rhs)) in rows.iter().enumerate() {
                    a[(7 * k + f, 2 * k)] = row.x;
                    a[(7 * k + f, 2 * k + 1)] = row.y;
                    b[7 * k + f] = *rhs;
                }
            }
            let mut qp = ActiveSetQp::new(
                2 * n,
                m,
                QpSettings {
                    max_iterations: 1000,
                    ..QpSettings::default()
                },
            )
            .expect("qp");
            qp.set_hessian(&h).expect("SPD");
            assert_eq!(qp.solve(&g, &a, &b, false), QpStatus::Optimal);
            if !qp.active_set().is_empty() {
                active_cases += 1;
            }
            let s = sparse(&p);
            let (status, z) = clarabel_scaled(&s.p, &s.q, (&s.e, &s.e_rhs), (&s.g, &s.g_rhs));
            assert_eq!(status, StatusClass::Optimal, "N = {n}: clarabel {status:?}");
            let w_ref = w_of(&z, n);
            let scale = w_ref.amax().max(1.0);
            let err = (qp.x() - &w_ref).amax();
            assert!(err <= 1e-6 * scale, "N = {n}: |w - w_clarabel| = {err:e}");
            // Objectives: condensed value + constant = sparse value at the expanded point.
            let mut x = vec![Vector2::zeros(); n + 1];
            let defects: Vec<_> = p.stages.iter().map(|s| s.c).collect();
            assert!(Condenser::new(n).expand(&p.stages, &defects, &p.x0, qp.x(), &mut x));
            let mut z_ours = DVector::zeros(4 * n);
            for k in 0..n {
                z_ours[w_index(k)] = qp.x()[2 * k];
                z_ours[w_index(k) + 1] = qp.x()[2 * k + 1];
                z_ours[x_index(k + 1)] = x[k + 1].x;
                z_ours[x_index(k + 1) + 1] = x[k + 1].y;
            }
            let f = |z: &DVector<f64>| 0.5 * z.dot(&(&s.p * z)) + s.q.dot(z);
            let (f_ours, f_ref) = (f(&z_ours), f(&z));
            assert!(
                f_ours <= f_ref + 1e-9 * f_ref.abs().max(1e-6),
                "N = {n}: objective {f_ours} vs clarabel {f_ref}"
            );
            assert!((f_ours - f_ref).abs() <= 1e-6 * f_ref.abs().max(1e-6));
        }
    }
    assert!(
        active_cases >= 30,
        "only {active_cases} cases with active constraints"
    );
}
