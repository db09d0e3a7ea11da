//! The Goldfarb-Idnani iteration (see the module documentation of [`crate::qp`]).
//!
//! Internally each constraint `a_i' x <= b_i` is used in the normalised `>=` form
//! `n_i' x >= beta_i` with `n_i = -a_i / |a_i|`, `beta_i = -b_i / |a_i|`, so that multipliers
//! and tolerances are scale free; the reported multipliers are those of the caller's rows.

use nalgebra::{DMatrix, DVector};

use super::factor::{
    add_column, at, cholesky_inverse_transpose, drop_column, mat_t_vec, solve_upper,
    solve_upper_transpose,
};
use super::{QpError, QpSettings, QpStatus};

/// A multiplier step component `r_j` counts as positive above this (scale-free) threshold.
const POSITIVE_STEP: f64 = 1e-12;

/// Row norms below this are treated as zero rows.
const ZERO_ROW: f64 = 1e-300;

/// A dense dual active-set QP solver with a preallocated workspace for `n` variables and `m`
/// inequality constraints.
#[derive(Debug, Clone)]
pub struct ActiveSetQp {
    n: usize,
    m: usize,
    settings: QpSettings,
    /// Cholesky factor `L` of the Hessian (lower, column-major).
    l: Vec<f64>,
    /// `L^-T`, the working-set basis of the empty working set.
    j0: Vec<f64>,
    hessian_ready: bool,
    /// Working-set basis `J = L^-T Q`.
    j: Vec<f64>,
    /// Upper-triangular working-set factor `R` (first `q` columns used).
    r: Vec<f64>,
    /// Number of constraints in the working set.
    q: usize,
    /// Working-set constraint indices, in factor order.
    active: Vec<usize>,
    /// Multipliers of the working set (normalised rows).
    u: Vec<f64>,
    is_active: Vec<bool>,
    /// The constraint matrix, row-major (`m x n`), from [`ActiveSetQp::set_constraints`].
    a_rows: Vec<f64>,
    constraints_ready: bool,
    row_norm: Vec<f64>,
    /// Nonzero column range `[row_first, row_end)` of each row (all of `0..n` if dense).
    row_first: Vec<usize>,
    row_end: Vec<usize>,
    /// Scratch vectors of length `n`.
    normal: Vec<f64>,
    d: Vec<f64>,
    z: Vec<f64>,
    step_r: Vec<f64>,
    work: Vec<f64>,
    /// Working set to start the next warm-started solve from.
    warm: Vec<usize>,
    n_warm: usize,
    x: DVector<f64>,
    multipliers: DVector<f64>,
    iterations: usize,
    objective: f64,
    status: QpStatus,
}

impl ActiveSetQp {
    /// A solver for `n >= 1` variables and `m` constraints. Allocates all storage.
    pub fn new(n: usize, m: usize, settings: QpSettings) -> Result<Self, QpError> {
        if n == 0 {
            return Err(QpError::Dimensions { n, m });
        }
        if settings.max_iterations == 0 {
            return Err(QpError::Settings {
                field: "max_iterations",
                value: 0.0,
                reason: "must be >= 1",
            });
        }
        for (field, value) in [
            ("feasibility_tol", settings.feasibility_tol),
            ("dependence_tol", settings.dependence_tol),
        ] {
            if !(value.is_finite() && value > 0.0 && value < 1.0) {
                return Err(QpError::Settings {
                    field,
                    value,
                    reason: "must be in (0, 1)",
                });
            }
        }
        Ok(Self {
            n,
            m,
            settings,
            l: vec![0.0; n * n],
            j0: vec![0.0; n * n],
            hessian_ready: false,
            j: vec![0.0; n * n],
            r: vec![0.0; n * n],
            q: 0,
            active: vec![0; n],
            u: vec![0.0; n],
            is_active: vec![false; m],
            a_rows: vec![0.0; m * n],
            constraints_ready: false,
            row_norm: vec![0.0; m],
            row_first: vec![0; m],
            row_end: vec![0; m],
            normal: vec![0.0; n],
            d: vec![0.0; n],
            z: vec![0.0; n],
            step_r: vec![0.0; n],
            work: vec![0.0; n],
            warm: vec![0; n],
            n_warm: 0,
            x: DVector::zeros(n),
            multipliers: DVector::zeros(m),
            iterations: 0,
            objective: 0.0,
            status: QpStatus::InvalidInput,
        })
    }

    /// Number of variables.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Number of constraints.
    pub fn m(&self) -> usize {
        self.m
    }

    /// The settings.
    pub fn settings(&self) -> QpSettings {
        self.settings
    }

    /// Factorises the symmetric positive definite Hessian `h` (`n x n`; only its lower
    /// triangle is read). On error the solver refuses to solve until a valid Hessian is set.
    /// Does not allocate.
    pub fn set_hessian(&mut self, h: &DMatrix<f64>) -> Result<(), QpError> {
        self.hessian_ready = false;
        if h.nrows() != self.n || h.ncols() != self.n {
            return Err(QpError::HessianShape {
                rows: h.nrows(),
                cols: h.ncols(),
                n: self.n,
            });
        }
        cholesky_inverse_transpose(self.n, h.as_slice(), &mut self.l, &mut self.j0)?;
        self.hessian_ready = true;
        Ok(())
    }

    /// Forgets the warm-start working set.
    pub fn clear_warm_start(&mut self) {
        self.n_warm = 0;
    }

    /// Stores the constraint matrix `a` (`m x n`, finite): a row-major copy, the row norms
    /// and each row's nonzero column range (condensed MPC rows touch one stage's two
    /// controls, so later products cost O(support) instead of O(n)). On error the solver
    /// refuses [`ActiveSetQp::solve_prepared`] until valid constraints are set. Does not
    /// allocate.
    pub fn set_constraints(&mut self, a: &DMatrix<f64>) -> Result<(), QpError> {
        self.constraints_ready = false;
        let (n, m) = (self.n, self.m);
        if a.nrows() != m || a.ncols() != n {
            return Err(QpError::ConstraintShape {
                rows: a.nrows(),
                cols: a.ncols(),
                m,
                n,
            });
        }
        for i in 0..m {
            let mut first = n;
            let mut end = 0;
            let mut sum = 0.0;
            for col in 0..n {
                let v = a[(i, col)];
                if !v.is_finite() {
                    return Err(QpError::NonFiniteConstraint { row: i, col });
                }
                self.a_rows[i * n + col] = v;
                if v != 0.0 {
                    first = first.min(col);
                    end = col + 1;
                    sum += v * v;
                }
            }
            let norm = sum.sqrt();
            if norm <= ZERO_ROW {
                self.row_norm[i] = 0.0;
                self.row_first[i] = 0;
                self.row_end[i] = 0;
            } else {
                self.row_norm[i] = norm;
                self.row_first[i] = first;
                self.row_end[i] = end;
            }
        }
        self.constraints_ready = true;
        Ok(())
    }

    /// Solves `min 1/2 x'Hx + g'x s.t. A x <= b` with the Hessian of the last
    /// [`ActiveSetQp::set_hessian`]; `a` is `m x n`, `g` has length `n`, `b` length `m`.
    /// With `warm_start` the previous solve's active set is the starting working set.
    /// [`ActiveSetQp::set_constraints`] followed by [`ActiveSetQp::solve_prepared`]; does
    /// not allocate or panic.
    pub fn solve(
        &mut self,
        g: &DVector<f64>,
        a: &DMatrix<f64>,
        b: &DVector<f64>,
        warm_start: bool,
    ) -> QpStatus {
        if self.set_constraints(a).is_err() {
            self.iterations = 0;
            self.q = 0;
            self.x.fill(0.0);
            return self.finish(QpStatus::InvalidInput, g);
        }
        self.solve_prepared(g, b, warm_start)
    }

    /// Solves the QP with the Hessian of [`ActiveSetQp::set_hessian`] and the constraint
    /// matrix of [`ActiveSetQp::set_constraints`] for the gradient `g` and the offsets `b`:
    /// the RTI feedback's part. Does not allocate or panic.
    pub fn solve_prepared(
        &mut self,
        g: &DVector<f64>,
        b: &DVector<f64>,
        warm_start: bool,
    ) -> QpStatus {
        self.iterations = 0;
        self.q = 0;
        self.is_active.fill(false);
        let valid = self.hessian_ready
            && self.constraints_ready
            && g.len() == self.n
            && b.len() == self.m
            && g.iter().chain(b.iter()).all(|v| v.is_finite());
        if !valid {
            self.x.fill(0.0);
            return self.finish(QpStatus::InvalidInput, g);
        }
        self.unconstrained(g);
        for i in 0..self.m {
            if self.row_norm[i] == 0.0 && b[i] < -self.settings.feasibility_tol {
                return self.finish(QpStatus::Infeasible, g);
            }
        }
        if warm_start
            && self.n_warm > 0
            && let Some(status) = self.apply_warm_start(g, b)
        {
            return self.finish(status, g);
        }
        let status = self.iterate(b);
        self.finish(status, g)
    }

    /// The solution (or last iterate) `x`.
    pub fn x(&self) -> &DVector<f64> {
        &self.x
    }

    /// The multipliers of the rows of `A x <= b` (zero for inactive rows).
    pub fn multipliers(&self) -> &DVector<f64> {
        &self.multipliers
    }

    /// The indices of the final working set (linearly independent active constraints).
    pub fn active_set(&self) -> &[usize] {
        &self.active[..self.q]
    }

    /// Working-set changes of the last solve (warm-start drops included).
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// `1/2 x'Hx + g'x` at [`ActiveSetQp::x`].
    pub fn objective(&self) -> f64 {
        self.objective
    }

    /// Status of the last solve.
    pub fn status(&self) -> QpStatus {
        self.status
    }

    /// `J = L^-T`, `x = -H^-1 g`.
    fn unconstrained(&mut self, g: &DVector<f64>) {
        self.j.copy_from_slice(&self.j0);
        self.q = 0;
        mat_t_vec(self.n, &self.j, g.as_slice(), &mut self.work);
        for row in 0..self.n {
            let mut v = 0.0;
            for col in 0..self.n {
                v -= self.j[at(self.n, row, col)] * self.work[col];
            }
            self.x[row] = v;
        }
    }

    /// Loads the normalised `>=`-form normal `n_p = -a_p / |a_p|` into `self.normal`.
    fn load_normal(&mut self, p: usize) {
        let scale = -1.0 / self.row_norm[p];
        let row = &self.a_rows[p * self.n..(p + 1) * self.n];
        for (v, a) in self.normal.iter_mut().zip(row) {
            *v = a * scale;
        }
    }

    /// `d = J' n_p` over the support of row `p`; returns `(|d|, |d[q..]|)`.
    fn project_normal(&mut self, p: usize) -> (f64, f64) {
        let n = self.n;
        let (first, end) = (self.row_first[p], self.row_end[p]);
        for col in 0..n {
            let column = &self.j[col * n..col * n + n];
            self.d[col] = column[first..end]
                .iter()
                .zip(&self.normal[first..end])
                .map(|(a, b)| a * b)
                .sum();
        }
        let total = self.d.iter().map(|v| v * v).sum::<f64>().sqrt();
        let free = self.d[self.q..].iter().map(|v| v * v).sum::<f64>().sqrt();
        (total, free)
    }

    /// Normalised violation `(a_i' x - b_i) / |a_i|` and its tolerance.
    fn violation(&self, b: &DVector<f64>, i: usize) -> (f64, f64) {
        let (first, end) = (self.row_first[i], self.row_end[i]);
        let row = &self.a_rows[i * self.n + first..i * self.n + end];
        let ax: f64 = row
            .iter()
            .zip(&self.x.as_slice()[first..end])
            .map(|(a, x)| a * x)
            .sum();
        let norm = self.row_norm[i];
        (
            (ax - b[i]) / norm,
            self.settings.feasibility_tol * (1.0 + b[i].abs() / norm),
        )
    }

    /// Factorises the previous working set, computes its equality-constrained minimiser and
    /// drops constraints with negative multipliers until dual feasible.
    fn apply_warm_start(&mut self, g: &DVector<f64>, b: &DVector<f64>) -> Option<QpStatus> {
        for w in 0..self.n_warm {
            let p = self.warm[w];
            if p >= self.m || self.row_norm[p] == 0.0 || self.is_active[p] || self.q >= self.n {
                continue;
            }
            self.load_normal(p);
            let (total, free) = self.project_normal(p);
            if free <= self.settings.dependence_tol * total {
                continue;
            }
            add_column(self.n, self.q, &mut self.d, &mut self.j, &mut self.r);
            self.active[self.q] = p;
            self.is_active[p] = true;
            self.q += 1;
        }
        loop {
            self.equality_minimiser(g, b);
            let mut worst = 0.0;
            let mut worst_k = None;
            for k in 0..self.q {
                if self.u[k] < worst {
                    worst = self.u[k];
                    worst_k = Some(k);
                }
            }
            match worst_k {
                Some(k) if worst < -self.settings.feasibility_tol => {
                    if self.iterations >= self.settings.max_iterations {
                        return Some(QpStatus::IterationLimit);
                    }
                    self.drop_active(k);
                    self.iterations += 1;
                }
                _ => {
                    for k in 0..self.q {
                        self.u[k] = self.u[k].max(0.0);
                    }
                    return None;
                }
            }
        }
    }

    /// The minimiser with the working set as equalities, `x = J1 R^-T beta - J2 J2' g`, and
    /// its multipliers `u = R^-1 (R^-T beta + J1' g)`.
    fn equality_minimiser(&mut self, g: &DVector<f64>, b: &DVector<f64>) {
        let (n, q) = (self.n, self.q);
        // work = J' g
        mat_t_vec(n, &self.j, g.as_slice(), &mut self.work);
        // z[0..q] = beta_W (normalised >= form), then d[0..q] = R^-T beta_W
        for k in 0..q {
            let p = self.active[k];
            self.z[k] = -b[p] / self.row_norm[p];
        }
        solve_upper_transpose(n, q, &self.r, &self.z, &mut self.d);
        for row in 0..n {
            let mut v = 0.0;
            for col in 0..q {
                v += self.j[at(n, row, col)] * self.d[col];
            }
            for col in q..n {
                v -= self.j[at(n, row, col)] * self.work[col];
            }
            self.x[row] = v;
        }
        for k in 0..q {
            self.z[k] = self.d[k] + self.work[k];
        }
        solve_upper(n, q, &self.r, &self.z, &mut self.u);
    }

    /// Removes working-set entry `k`.
    fn drop_active(&mut self, k: usize) {
        drop_column(self.n, self.q, k, &mut self.j, &mut self.r);
        self.is_active[self.active[k]] = false;
        for i in k..self.q - 1 {
            self.active[i] = self.active[i + 1];
            self.u[i] = self.u[i + 1];
        }
        self.q -= 1;
    }

    /// The Goldfarb-Idnani main loop from a dual-feasible working set.
    fn iterate(&mut self, b: &DVector<f64>) -> QpStatus {
        loop {
            // Step 1: the most violated constraint (normalised distance).
            let mut best = 0.0;
            let mut chosen = None;
            for i in 0..self.m {
                if self.is_active[i] || self.row_norm[i] == 0.0 {
                    continue;
                }
                let (viol, tol) = self.violation(b, i);
                if viol > tol && viol > best {
                    best = viol;
                    chosen = Some(i);
                }
            }
            let Some(p) = chosen else {
                return QpStatus::Optimal;
            };
            self.load_normal(p);
            let mut u_new = 0.0;
            // Step 2: until p is added (full step) or the problem is found infeasible.
            loop {
                if self.iterations >= self.settings.max_iterations {
                    return QpStatus::IterationLimit;
                }
                let (total, free) = self.project_normal(p);
                let dependent = free <= self.settings.dependence_tol * total;
                let (n, q) = (self.n, self.q);
                // Primal direction z = J2 d2, dual direction r = R^-1 d1.
                for row in 0..n {
                    let mut v = 0.0;
                    if !dependent {
                        for col in q..n {
                            v += self.j[at(n, row, col)] * self.d[col];
                        }
                    }
                    self.z[row] = v;
                }
                solve_upper(n, q, &self.r, &self.d, &mut self.step_r);
                // Partial step t1: the first working multiplier to reach zero.
                let mut t1 = f64::INFINITY;
                let mut drop_k = 0;
                for k in 0..q {
                    if self.step_r[k] > POSITIVE_STEP {
                        let t = self.u[k] / self.step_r[k];
                        if t < t1 {
                            t1 = t;
                            drop_k = k;
                        }
                    }
                }
                // Full step t2: constraint p satisfied with equality.
                let t2 = if dependent {
                    f64::INFINITY
                } else {
                    let (viol, _) = self.violation(b, p);
                    (viol / (free * free)).max(0.0)
                };
                if !t1.is_finite() && !t2.is_finite() {
                    return QpStatus::Infeasible;
                }
                let t = t1.min(t2);
                if t2.is_finite() {
                    for row in 0..n {
                        self.x[row] += t * self.z[row];
                    }
                }
                for k in 0..q {
                    self.u[k] = (self.u[k] - t * self.step_r[k]).max(0.0);
                }
                u_new += t;
                self.iterations += 1;
                if t2 <= t1 {
                    add_column(n, q, &mut self.d, &mut self.j, &mut self.r);
                    self.active[q] = p;
                    self.u[q] = u_new;
                    self.is_active[p] = true;
                    self.q += 1;
                    break;
                }
                self.u[drop_k] = 0.0;
                self.drop_active(drop_k);
            }
        }
    }

    /// Multipliers in the caller's scaling, objective, next warm start.
    fn finish(&mut self, status: QpStatus, g: &DVector<f64>) -> QpStatus {
        self.multipliers.fill(0.0);
        for k in 0..self.q {
            let p = self.active[k];
            self.multipliers[p] = self.u[k] / self.row_norm[p];
        }
        self.objective = if self.hessian_ready && g.len() == self.n {
            // 1/2 |L' x|^2 + g' x
            let mut quad = 0.0;
            for col in 0..self.n {
                let mut v = 0.0;
                for row in col..self.n {
                    v += self.l[at(self.n, row, col)] * self.x[row];
                }
                quad += v * v;
            }
            0.5 * quad + g.dot(&self.x)
        } else {
            f64::NAN
        };
        if status != QpStatus::InvalidInput {
            self.warm[..self.q].copy_from_slice(&self.active[..self.q]);
            self.n_warm = self.q;
        }
        self.status = status;
        status
    }
}
