//! Shared test support for the QP tests: a deterministic PRNG, random QPs of the condensed
//! NMPC shape (eq. 14 condensed: `n = 2N`, `m = 7N`), the clarabel reference and an
//! independent KKT check.

#![allow(dead_code)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};
use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

/// SplitMix64: a small deterministic generator for test data.
pub use rsm_test_support::SplitMix64 as Rng;

/// Outward unit normals of the six facets of a regular hexagon with apothem `rho`
/// circumscribing the disk of radius `rho` (the dq safety hexagon has its normals at
/// 30 + 60 k degrees).
pub fn hexagon_normals() -> [Vector2<f64>; 6] {
    core::array::from_fn(|k| {
        let angle = std::f64::consts::FRAC_PI_6 + k as f64 * std::f64::consts::FRAC_PI_3;
        Vector2::new(angle.cos(), angle.sin())
    })
}

/// What a random instance exercises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Random disk linearisation points.
    Generic,
    /// Some stages' disk linearisation coincides exactly with a hexagon facet (LICQ fails).
    FacetCoincident,
    /// Some stages' disk row is replaced by a (positively scaled) copy of a facet row, and
    /// rows are duplicated at the end.
    Duplicated,
    /// The unconstrained minimum lies exactly on a facet (weakly active constraint).
    WeaklyActive,
    /// One stage has a half-plane contradicting a facet.
    Infeasible,
}

/// A QP `min 1/2 x'Hx + g'x s.t. A x <= b`.
pub struct Qp {
    pub n: usize,
    pub h: DMatrix<f64>,
    pub g: DVector<f64>,
    pub a: DMatrix<f64>,
    pub b: DVector<f64>,
    pub kind: Kind,
}

/// The condensed Hessian `H = blkdiag(R) + sum_k Gamma_k' Q_k Gamma_k` of a random linear
/// 2-state, 2-input system over `stages` stages, by explicit dense products.
fn condensed_hessian(rng: &mut Rng, stages: usize) -> DMatrix<f64> {
    let n = 2 * stages;
    let dt = rng.range(1e-4, 2e-3);
    let omega = rng.range(0.0, 400.0);
    let q_w = rng.range(0.1, 1.0);
    let r_w = rng.range(1e-8, 1e-6);
    let q_n = rng.range(0.5, 100.0);
    let mut a_k = Vec::new();
    let mut b_k = Vec::new();
    for _ in 0..stages {
        let (s, c) = (omega * dt).sin_cos();
        let decay = 1.0 - rng.range(0.0, 0.05);
        let pert = Matrix2::from_fn(|_, _| rng.range(-0.05, 0.05));
        a_k.push(Matrix2::new(c, s, -s, c) * decay + pert);
        let pert = Matrix2::from_fn(|_, _| rng.range(-0.3, 0.3));
        b_k.push((Matrix2::identity() + pert) * dt);
    }
    // Gamma (2N x 2N): block row k (state k+1) = [A_k..A_1 B_0, ..., B_k, 0 ...]
    let mut gamma = DMatrix::<f64>::zeros(n, n);
    for k in 0..stages {
        for (j, b_j) in b_k.iter().enumerate().take(k + 1) {
            let mut blk = *b_j;
            for a in a_k.iter().take(k + 1).skip(j + 1) {
                blk = a * blk;
            }
            gamma.view_mut((2 * k, 2 * j), (2, 2)).copy_from(&blk);
        }
    }
    let mut qbar = DMatrix::<f64>::zeros(n, n);
    for k in 0..stages {
        let w = if k + 1 == stages { q_n } else { q_w };
        qbar[(2 * k, 2 * k)] = w;
        qbar[(2 * k + 1, 2 * k + 1)] = w;
    }
    let mut h = gamma.transpose() * qbar * &gamma;
    for i in 0..n {
        h[(i, i)] += r_w;
    }
    // Exact symmetry.
    (&h + h.transpose()) * 0.5
}

/// A random QP of the condensed shape with `stages` stages.
pub fn random_qp(rng: &mut Rng, stages: usize, kind: Kind) -> Qp {
    let n = 2 * stages;
    let h = condensed_hessian(rng, stages);
    let rho = rng.range(200.0, 400.0);
    let normals = hexagon_normals();
    let extra = if kind == Kind::Duplicated {
        1 + rng.index(3)
    } else {
        0
    };
    let m = 7 * stages + extra;
    let mut a = DMatrix::<f64>::zeros(m, n);
    let mut b = DVector::<f64>::zeros(m);
    for k in 0..stages {
        let row0 = 7 * k;
        // Disk linearised at p: h(p) + 2 p'(u - p) <= rho^2, i.e. 2 p'u <= rho^2 + p'p.
        let p = match kind {
            Kind::FacetCoincident | Kind::WeaklyActive if rng.chance(0.6) => {
                normals[rng.index(6)] * rho
            }
            _ if rng.chance(0.03) => Vector2::zeros(),
            _ => {
                let angle = rng.range(0.0, std::f64::consts::TAU);
                Vector2::new(angle.cos(), angle.sin()) * rng.range(0.1, 1.6) * rho
            }
        };
        a[(row0, 2 * k)] = 2.0 * p.x;
        a[(row0, 2 * k + 1)] = 2.0 * p.y;
        b[row0] = rho * rho + p.norm_squared();
        for (f, nrm) in normals.iter().enumerate() {
            a[(row0 + 1 + f, 2 * k)] = nrm.x;
            a[(row0 + 1 + f, 2 * k + 1)] = nrm.y;
            b[row0 + 1 + f] = rho;
        }
        if kind == Kind::Duplicated && rng.chance(0.5) {
            let f = rng.index(6);
            let scale = rng.range(0.5, 3.0);
            a[(row0, 2 * k)] = normals[f].x * scale;
            a[(row0, 2 * k + 1)] = normals[f].y * scale;
            b[row0] = rho * scale;
        }
    }
    for e in 0..extra {
        let src = rng.index(7 * stages);
        let row = a.row(src).into_owned();
        a.set_row(7 * stages + e, &row);
        b[7 * stages + e] = b[src];
    }
    if kind == Kind::Infeasible {
        let k = rng.index(stages);
        let f = rng.index(6);
        let beyond = rho * rng.range(1.01, 1.5);
        a[(7 * k, 2 * k)] = -normals[f].x;
        a[(7 * k, 2 * k + 1)] = -normals[f].y;
        b[7 * k] = -beyond;
    }
    // Target (unconstrained minimiser) per stage, g = -H x_target.
    let mut target = DVector::<f64>::zeros(n);
    for k in 0..stages {
        let v = if kind == Kind::WeaklyActive && k == 0 {
            normals[rng.index(6)] * rho
        } else if kind == Kind::WeaklyActive {
            let angle = rng.range(0.0, std::f64::consts::TAU);
            Vector2::new(angle.cos(), angle.sin()) * rng.range(0.0, 0.5) * rho
        } else {
            let angle = rng.range(0.0, std::f64::consts::TAU);
            Vector2::new(angle.cos(), angle.sin()) * rng.range(0.0, 3.0) * rho
        };
        target[2 * k] = v.x;
        target[2 * k + 1] = v.y;
    }
    let g = -(&h * &target);
    Qp {
        n,
        h,
        g,
        a,
        b,
        kind,
    }
}

/// The status class of a solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StatusClass {
    Optimal,
    Infeasible,
    Other,
}

/// clarabel's solution of `qp` with tight tolerances (see [`clarabel_scaled`]), polished.
pub fn clarabel_solve(qp: &Qp) -> (StatusClass, DVector<f64>, f64) {
    let empty = DMatrix::<f64>::zeros(0, qp.n);
    let (class, x) = clarabel_scaled(&qp.h, &qp.g, (&empty, &DVector::zeros(0)), (&qp.a, &qp.b));
    let f = objective(qp, &x);
    if class != StatusClass::Optimal {
        return (class, x, f);
    }
    match polish(qp, &x, f) {
        Some((xp, fp)) => (class, xp, fp),
        None => (class, x, f),
    }
}

/// clarabel's solution of `min 1/2 x'Hx + g'x s.t. E x = e, A x <= b` with tight
/// tolerances. clarabel is given the problem in the Jacobi-scaled variables `y = D^-1 x`
/// (`D_ii = H_ii^-1/2`) with unit-norm constraint rows, so that its interior-point
/// tolerances translate into accuracy of `x` (the condensed Hessians have entries ~1e-6
/// while `x` is ~300 V).
pub fn clarabel_scaled(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    equalities: (&DMatrix<f64>, &DVector<f64>),
    inequalities: (&DMatrix<f64>, &DVector<f64>),
) -> (StatusClass, DVector<f64>) {
    let n = h.nrows();
    let d = DVector::from_fn(n, |i, _| 1.0 / h[(i, i)].sqrt());
    let hy = DMatrix::from_fn(n, n, |i, j| d[i] * h[(i, j)] * d[j]);
    let gy = g.component_mul(&d);
    let (me, mi) = (equalities.0.nrows(), inequalities.0.nrows());
    let m = me + mi;
    let mut ay = DMatrix::<f64>::zeros(m, n);
    let mut by = DVector::<f64>::zeros(m);
    for i in 0..m {
        let (a, b, r) = if i < me {
            (equalities.0, equalities.1, i)
        } else {
            (inequalities.0, inequalities.1, i - me)
        };
        for j in 0..n {
            ay[(i, j)] = a[(r, j)] * d[j];
        }
        by[i] = b[r];
        let norm = ay.row(i).norm();
        if norm > 0.0 {
            ay.row_mut(i).scale_mut(1.0 / norm);
            by[i] /= norm;
        }
    }
    // Upper triangle of H.
    let p_dense: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| if j >= i { hy[(i, j)] } else { 0.0 })
                .collect()
        })
        .collect();
    let p = CscMatrix::from(&p_dense);
    let a_dense: Vec<Vec<f64>> = (0..m)
        .map(|i| (0..n).map(|j| ay[(i, j)]).collect())
        .collect();
    let a = CscMatrix::from(&a_dense);
    let cones = [ZeroConeT(me), NonnegativeConeT(mi)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(400)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .tol_ktratio(1e-10)
        .build()
        .expect("clarabel settings");
    let mut solver = DefaultSolver::new(&p, gy.as_slice(), &a, by.as_slice(), &cones, settings)
        .expect("clarabel set-up");
    solver.solve();
    let class = match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => StatusClass::Optimal,
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            StatusClass::Infeasible
        }
        _ => StatusClass::Other,
    };
    (
        class,
        DVector::from_column_slice(&solver.solution.x).component_mul(&d),
    )
}
/// `1/2 x'Hx + g'x`.
pub fn objective(qp: &Qp, x: &DVector<f64>) -> f64 {
    0.5 * x.dot(&(&qp.h * x)) + qp.g.dot(x)
}

/// Normalised violation `(a_i'x - b_i)/|a_i|` relative to `1 + |b_i|/|a_i|` (0 for zero rows).
fn relative_violation(qp: &Qp, x: &DVector<f64>, i: usize) -> f64 {
    let norm = qp.a.row(i).norm();
    if norm == 0.0 {
        return 0.0;
    }
    ((qp.a.row(i) * x)[0] - qp.b[i]) / norm / (1.0 + qp.b[i].abs() / norm)
}

/// Polishing of an interior-point solution (as OSQP does): the constraints with a relative
/// slack below a threshold are taken as equalities and the equality-constrained QP is solved
/// through its multipliers, `S l = -A_t H^-1 g - b_t` with `S = A_t H^-1 A_t'` inverted by a
/// symmetric eigendecomposition with a pseudo-inverse (so duplicated or coincident rows are
/// harmless), `x = -H^-1 (g + A_t' l)`. Where strict complementarity fails (weakly active
/// constraints) an interior-point x is only accurate to ~sqrt(mu); the polished point is
/// exact. Thresholds 1e-8 ... 1e-3 are tried; a polished point is accepted only if it is
/// feasible (1e-10) and not worse in objective, and the best one is returned.
fn polish(qp: &Qp, x: &DVector<f64>, f: f64) -> Option<(DVector<f64>, f64)> {
    let mut best: Option<(DVector<f64>, f64)> = None;
    for threshold in [1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3] {
        let Some((xp, fp)) = polish_with(qp, x, threshold) else {
            continue;
        };
        let feasible = (0..qp.a.nrows()).all(|i| relative_violation(qp, &xp, i) <= 1e-10);
        let limit = best.as_ref().map_or(f + 1e-12 * f.abs().max(1.0), |b| b.1);
        if feasible && fp <= limit {
            best = Some((xp, fp));
        }
    }
    best
}

fn polish_with(qp: &Qp, x: &DVector<f64>, threshold: f64) -> Option<(DVector<f64>, f64)> {
    let n = qp.n;
    let tight: Vec<usize> = (0..qp.a.nrows())
        .filter(|&i| qp.a.row(i).norm() > 0.0 && relative_violation(qp, x, i) > -threshold)
        .collect();
    let k = tight.len();
    if k == 0 {
        return None;
    }
    // Jacobi scaling of the variables and unit rows keep the rank decision scale free.
    let d = DVector::from_fn(n, |i, _| 1.0 / qp.h[(i, i)].sqrt());
    let hy = DMatrix::from_fn(n, n, |i, j| d[i] * qp.h[(i, j)] * d[j]);
    let gy = qp.g.component_mul(&d);
    let mut at = DMatrix::<f64>::zeros(k, n);
    let mut bt = DVector::<f64>::zeros(k);
    for (r, &i) in tight.iter().enumerate() {
        let norm = qp.a.row(i).component_mul(&d.transpose()).norm();
        for j in 0..n {
            at[(r, j)] = qp.a[(i, j)] * d[j] / norm;
        }
        bt[r] = qp.b[i] / norm;
    }
    let chol = hy.cholesky()?;
    let m = chol.solve(&at.transpose());
    let h_inv_g = chol.solve(&gy);
    let s = &at * &m;
    let rhs = -(&at * &h_inv_g) - bt;
    let eig = s.symmetric_eigen();
    let cutoff = 1e-12 * eig.eigenvalues.amax().max(f64::MIN_POSITIVE);
    let vt_rhs = eig.eigenvectors.transpose() * rhs;
    let scaled = DVector::from_fn(k, |i, _| {
        let ev = eig.eigenvalues[i];
        if ev > cutoff { vt_rhs[i] / ev } else { 0.0 }
    });
    let lambda = &eig.eigenvectors * scaled;
    let y = -h_inv_g - m * lambda;
    let xp = y.component_mul(&d);
    let fp = objective(qp, &xp);
    Some((xp, fp))
}

/// Largest violation of the KKT conditions of `qp` at `(x, lambda)`, each term relative to
/// its natural scale: stationarity `H x + g + A' lambda = 0`, primal feasibility, dual
/// feasibility and complementarity.
pub fn kkt_residual(qp: &Qp, x: &DVector<f64>, lambda: &DVector<f64>) -> f64 {
    let hx = &qp.h * x;
    let at_l = qp.a.transpose() * lambda;
    let stat = &hx + &qp.g + &at_l;
    let scale = 1.0 + hx.amax().max(qp.g.amax()).max(at_l.amax());
    let mut worst = stat.amax() / scale;
    let ax = &qp.a * x;
    for i in 0..qp.a.nrows() {
        let norm = qp.a.row(i).norm();
        if norm == 0.0 {
            continue;
        }
        let slack = (qp.b[i] - ax[i]) / norm;
        let rel = 1.0 + qp.b[i].abs() / norm;
        worst = worst.max(-slack / rel);
        worst = worst.max(-lambda[i] * norm / scale);
        worst = worst.max((lambda[i] * norm * slack).abs() / (scale * rel));
    }
    worst
}
