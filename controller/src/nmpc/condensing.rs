//! Dense condensing of the multiple-shooting QP (15) onto the control increments.
//!
//! With `x_k = dpsi_k`, `w_k = du_k` and the linearised dynamics
//! `x_{k+1} = A_k x_k + B_k w_k + c_k` (`x_0` given), the states are
//! `x_k = Phi_k x_0 + e_k + sum_{j<k} Gamma_{k,j} w_j`, `Gamma_{k,j} = A_{k-1}..A_{j+1} B_j`.
//! For the stage cost `1/2 x_k' Q_k x_k + s_k' x_k + 1/2 w_k' R_k w_k + t_k' w_k` (`Q_k = q I`
//! for `0 < k < N`, `Q_N = W_N`, `R_k = r_k I`) the condensed QP in `w = (w_0..w_{N-1})` is
//! `1/2 w'Hw + g'w` with
//!
//! ```text
//! H_ij = B_i' S^{(j)}_{i+1} (+ R_i if i = j),   S^{(j)}_N = Q_N Gamma_{N,j},
//!        S^{(j)}_k = Q_k Gamma_{k,j} + A_k' S^{(j)}_{k+1}                    (i >= j)
//! g_k  = B_k' l_{k+1} + t_k,   l_N = Q_N x_N + s_N,   l_k = Q_k x_k + s_k + A_k' l_{k+1}
//! ```
//!
//! where `x` in the gradient is the free response (`w = 0`). The Hessian does not depend on
//! `x_0` or on the references and is built in the RTI preparation (`O(N^2)` 2x2 products);
//! the gradient is the affine backward recursion above (`O(N)`), done in the feedback.
//! Nothing allocates after [`Condenser::new`].

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

/// The linearised dynamics of one shooting interval, `x+ = A x + B w + c`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearStage {
    /// `d psi_next / d psi`.
    pub a: Matrix2<f64>,
    /// `d psi_next / d u` (Wb/V).
    pub b: Matrix2<f64>,
    /// Defect `g(psi_bar_k, u_bar_k) - psi_bar_{k+1}` (Wb).
    pub c: Vector2<f64>,
}

impl LinearStage {
    /// The zero stage (`A = B = 0`, `c = 0`).
    pub fn zero() -> Self {
        Self {
            a: Matrix2::zeros(),
            b: Matrix2::zeros(),
            c: Vector2::zeros(),
        }
    }
}

/// The stage costs of the condensed QP.
#[derive(Debug, Clone, Copy)]
pub struct StageCosts<'a> {
    /// `q` of `Q_k = q I` for `0 < k < N`.
    pub flux_weight: f64,
    /// `Q_N = W_N`.
    pub terminal: &'a Matrix2<f64>,
}

/// Workspace of the condensing for `N` stages.
#[derive(Debug, Clone)]
pub struct Condenser {
    stages: usize,
    gamma: Vec<Matrix2<f64>>,
    x: Vec<Vector2<f64>>,
}

impl Condenser {
    /// A workspace for `stages >= 1` shooting intervals.
    pub fn new(stages: usize) -> Self {
        Self {
            stages,
            gamma: vec![Matrix2::zeros(); stages + 1],
            x: vec![Vector2::zeros(); stages + 1],
        }
    }

    /// Number of shooting intervals.
    pub fn stages(&self) -> usize {
        self.stages
    }

    fn q_k(costs: &StageCosts<'_>, k: usize, n: usize) -> Matrix2<f64> {
        if k == n {
            *costs.terminal
        } else {
            Matrix2::identity() * costs.flux_weight
        }
    }

    /// The condensed Hessian `H` (`2N x 2N`, written completely) for the dynamics `stages`
    /// and the control weights `control_weight[k]` (`R_k = control_weight[k] I`). The slices
    /// must have `N` entries; with other lengths `H` is left unchanged and `false` returned.
    pub fn hessian(
        &mut self,
        stages: &[LinearStage],
        costs: &StageCosts<'_>,
        control_weight: &[f64],
        h: &mut DMatrix<f64>,
    ) -> bool {
        let n = self.stages;
        if stages.len() != n
            || control_weight.len() != n
            || h.nrows() != 2 * n
            || h.ncols() != 2 * n
        {
            return false;
        }
        for j in 0..n {
            // Gamma_{k,j} for k = j+1..N.
            self.gamma[j + 1] = stages[j].b;
            for (k, stage) in stages.iter().enumerate().skip(j + 1) {
                self.gamma[k + 1] = stage.a * self.gamma[k];
            }
            // Backward: S_k = Q_k Gamma_k + A_k' S_{k+1}, block (k-1, j) = B_{k-1}' S_k.
            let mut s = Matrix2::zeros();
            for k in (j + 1..=n).rev() {
                s = if k == n {
                    Self::q_k(costs, k, n) * self.gamma[k]
                } else {
                    Self::q_k(costs, k, n) * self.gamma[k] + stages[k].a.transpose() * s
                };
                let i = k - 1;
                let mut block = stages[i].b.transpose() * s;
                if i == j {
                    block += Matrix2::identity() * control_weight[j];
                    // Exact symmetry of the diagonal block.
                    block = (block + block.transpose()) * 0.5;
                }
                for r in 0..2 {
                    for c in 0..2 {
                        h[(2 * i + r, 2 * j + c)] = block[(r, c)];
                        h[(2 * j + c, 2 * i + r)] = block[(r, c)];
                    }
                }
            }
        }
        true
    }

    /// The condensed gradient `g` (length `2N`) for the initial increment `x0`, the defects
    /// `defects[k]` (used instead of `stages[k].c`, so that parameter corrections need not
    /// touch the stages), the state-cost gradients `state_gradient[k]` (`s_k`, `N+1`
    /// entries, entry 0 unused) and the control-cost gradients `control_gradient[k]` (`t_k`,
    /// `N` entries). Returns `false` (and leaves `g`) on wrong lengths.
    #[allow(clippy::too_many_arguments)]
    pub fn gradient(
        &mut self,
        stages: &[LinearStage],
        defects: &[Vector2<f64>],
        costs: &StageCosts<'_>,
        x0: &Vector2<f64>,
        state_gradient: &[Vector2<f64>],
        control_gradient: &[Vector2<f64>],
        g: &mut DVector<f64>,
    ) -> bool {
        let n = self.stages;
        if stages.len() != n
            || defects.len() != n
            || state_gradient.len() != n + 1
            || control_gradient.len() != n
            || g.len() != 2 * n
        {
            return false;
        }
        self.x[0] = *x0;
        for k in 0..n {
            self.x[k + 1] = stages[k].a * self.x[k] + defects[k];
        }
        let mut lambda = costs.terminal * self.x[n] + state_gradient[n];
        for k in (0..n).rev() {
            let gk = stages[k].b.transpose() * lambda + control_gradient[k];
            g[2 * k] = gk.x;
            g[2 * k + 1] = gk.y;
            if k > 0 {
                lambda = self.x[k] * costs.flux_weight
                    + state_gradient[k]
                    + stages[k].a.transpose() * lambda;
            }
        }
        true
    }

    /// The state increments `x[0..=N]` of the control increments `w` (length `2N`) from
    /// `x0` through the linearised dynamics with `defects`. Returns `false` on wrong lengths.
    pub fn expand(
        &self,
        stages: &[LinearStage],
        defects: &[Vector2<f64>],
        x0: &Vector2<f64>,
        w: &DVector<f64>,
        x: &mut [Vector2<f64>],
    ) -> bool {
        let n = self.stages;
        if stages.len() != n || defects.len() != n || w.len() != 2 * n || x.len() != n + 1 {
            return false;
        }
        x[0] = *x0;
        for k in 0..n {
            let wk = Vector2::new(w[2 * k], w[2 * k + 1]);
            x[k + 1] = stages[k].a * x[k] + stages[k].b * wk + defects[k];
        }
        true
    }
}
