//! Least-squares fit of the grey-box model (eq. 9) by a bound-constrained
//! Levenberg-Marquardt method with the exact parameter Jacobian
//! ([`axis_eval_param_gradient`]) and several deterministic starts.
//!
//! Each axis is fitted independently: `min_theta S(theta)`,
//! `S(theta) = sum_n (f(x_n, y_n; theta) - psi_n)^2` over all grid points, with
//! `f` the axis function of [`super::axis_eval`] (`x` the own current, `y` the other one).
//!
//! **Monotonicity constraint.** With [`FitOptions::monotone`] the bounds
//! `c0 >= 0, c1 >= 0, c2 >= 0` are imposed (and `sigma >= sigma_min > 0` always). Under
//! them the fitted map is monotone in its own current everywhere (module doc of
//! [`super`]). [`AxisFit::active_bounds`] reports which bounds are active at the optimum.
//!
//! **Algorithm.** Projected Levenberg-Marquardt with an active set: a parameter sitting on
//! its lower bound whose gradient points out of the feasible set is frozen for the step;
//! the free ones solve `(H + lambda D) delta = -g` with `H = J'J`, `g = J'r` and Moré's
//! scaling `D` (running maximum of `diag(H)`), the trial point is projected onto the
//! bounds, and `lambda` follows Nielsen's gain-ratio update. Convergence is declared on the
//! scale-free projected gradient `max_i |theta_i dS/dtheta_i| / S`.

use nalgebra::{Matrix4, Vector4};

use super::{AxisEval, GreyBoxFlux, axis_eval, axis_eval_param_gradient};
use crate::fem::FemTables;

/// One data point of eq. 9 for one axis: the own current `x`, the other axis' current `y`
/// and the FEM flux of this axis at that point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisSample {
    /// Current of the fitted component's own axis (i_d for Psi_d), A.
    pub i_own_a: f64,
    /// Current of the other axis (i_q for Psi_d), A.
    pub i_other_a: f64,
    /// FEM flux of the fitted component, Wb.
    pub psi_wb: f64,
}

/// Options of the fit.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    /// Impose `c0, c1, c2 >= 0` (monotone in the own current everywhere).
    pub monotone: bool,
    /// Levenberg-Marquardt iterations per start.
    pub max_iterations: usize,
    /// Convergence threshold on the scale-free gradient `max_i |theta_i dS/dtheta_i| / S`.
    pub relative_gradient_tol: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            monotone: true,
            max_iterations: 2000,
            relative_gradient_tol: 1e-10,
        }
    }
}

/// Why a fit could not be carried out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Fewer samples than parameters.
    #[error("{axis} axis: {count} samples, the fit needs at least 4")]
    TooFewSamples {
        /// `"d"` or `"q"`.
        axis: &'static str,
        /// Number of samples given.
        count: usize,
    },
    /// A sample holds NaN or an infinite value.
    #[error("{axis} axis: sample {index} is not finite")]
    NonFiniteSample {
        /// `"d"` or `"q"`.
        axis: &'static str,
        /// Index of the offending sample.
        index: usize,
    },
    /// All currents or all fluxes are zero, so no scale can be derived for the starts.
    #[error("{axis} axis: the data have no extent (all currents or all fluxes are zero)")]
    DegenerateData {
        /// `"d"` or `"q"`.
        axis: &'static str,
    },
    /// The grid shape does not match the axes.
    #[error(
        "flux grid is {rows} x {cols}, the current axes need {expected_rows} x {expected_cols}"
    )]
    GridShape {
        /// Rows found.
        rows: usize,
        /// Columns found (of the first mismatching row).
        cols: usize,
        /// Rows expected (number of i_q points).
        expected_rows: usize,
        /// Columns expected (number of i_d points).
        expected_cols: usize,
    },
}

/// Result of the fit of one axis.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisFit {
    /// `(c0, c1, c2, sigma)` at the best optimum found, sigma > 0.
    pub theta: [f64; 4],
    /// `S(theta) = sum of squared residuals`, Wb^2.
    pub cost_wb2: f64,
    /// Root-mean-square residual over the samples, Wb.
    pub rms_error_wb: f64,
    /// Largest absolute residual, Wb.
    pub max_error_wb: f64,
    /// Levenberg-Marquardt iterations of the winning start.
    pub iterations: usize,
    /// Euclidean norm of the projected gradient `dS/dtheta` at the optimum (mixed units).
    pub gradient_norm: f64,
    /// Scale-free projected gradient `max_i |theta_i dS/dtheta_i| / S`.
    pub relative_gradient: f64,
    /// Whether `relative_gradient <= FitOptions::relative_gradient_tol`.
    pub converged: bool,
    /// Per parameter: sits on its lower bound at the optimum (c0, c1, c2 with
    /// [`FitOptions::monotone`]; sigma at `sigma_min`).
    pub active_bounds: [bool; 4],
    /// Index of the winning start in the start list.
    pub start_index: usize,
    /// Number of starts tried.
    pub starts: usize,
    /// Number of starts that ended within a relative 1e-9 of the best cost.
    pub starts_at_best: usize,
}

/// Result of the fit of both axes.
#[derive(Debug, Clone, PartialEq)]
pub struct GreyBoxFit {
    /// The fitted model.
    pub flux: GreyBoxFlux,
    /// Fit of `Psi_d` (eq. 9, first problem).
    pub d: AxisFit,
    /// Fit of `Psi_q` (eq. 9, second problem).
    pub q: AxisFit,
}

/// Sum of squared residuals `S(theta)` over the samples, Wb^2.
pub fn cost_wb2(theta: &[f64; 4], samples: &[AxisSample]) -> f64 {
    samples
        .iter()
        .map(|s| {
            let AxisEval { psi_wb, .. } = axis_eval(theta, s.i_own_a, s.i_other_a);
            (psi_wb - s.psi_wb).powi(2)
        })
        .sum()
}

/// `S`, `g = J'r` (half the gradient of `S`) and `H = J'J`.
fn normal_equations(theta: &[f64; 4], samples: &[AxisSample]) -> (f64, Vector4<f64>, Matrix4<f64>) {
    let mut cost = 0.0;
    let mut g = Vector4::zeros();
    let mut h = Matrix4::zeros();
    for s in samples {
        let (psi, grad) = axis_eval_param_gradient(theta, s.i_own_a, s.i_other_a);
        let r = psi - s.psi_wb;
        let j = Vector4::from(grad);
        cost += r * r;
        g += j * r;
        h += j * j.transpose();
    }
    (cost, g, h)
}

/// Lower bounds of `(c0, c1, c2, sigma)`; `sigma_min_a` keeps sigma away from the
/// singularity at 0 (the model is even in sigma, so `sigma > 0` loses nothing).
fn lower_bounds(monotone: bool, sigma_min_a: f64) -> [f64; 4] {
    let free = f64::NEG_INFINITY;
    if monotone {
        [0.0, 0.0, 0.0, sigma_min_a]
    } else {
        [free, free, free, sigma_min_a]
    }
}

/// A parameter is held at its bound when it sits on it and `-g` points outwards.
fn held_at_bound(theta: &[f64; 4], g: &Vector4<f64>, lower: &[f64; 4]) -> [bool; 4] {
    std::array::from_fn(|i| theta[i] <= lower[i] && g[i] > 0.0)
}

/// Scale-free projected gradient `max_i |theta_i dS/dtheta_i| / S` and the Euclidean norm of
/// the projected gradient `dS/dtheta` (`dS/dtheta = 2 g`).
fn projected_gradient(
    theta: &[f64; 4],
    g: &Vector4<f64>,
    cost: f64,
    lower: &[f64; 4],
) -> (f64, f64) {
    let held = held_at_bound(theta, g, lower);
    let mut relative: f64 = 0.0;
    let mut norm2 = 0.0;
    for i in 0..4 {
        if held[i] {
            continue;
        }
        let grad_i = 2.0 * g[i];
        norm2 += grad_i * grad_i;
        relative = relative.max((theta[i] * grad_i).abs());
    }
    (relative / cost.max(f64::MIN_POSITIVE), norm2.sqrt())
}

/// Outcome of one Levenberg-Marquardt run.
struct Run {
    theta: [f64; 4],
    cost: f64,
    iterations: usize,
}

/// Projected Levenberg-Marquardt from `start` (module doc).
fn levenberg_marquardt(
    start: &[f64; 4],
    samples: &[AxisSample],
    lower: &[f64; 4],
    options: &FitOptions,
) -> Run {
    let mut theta: [f64; 4] = std::array::from_fn(|i| start[i].max(lower[i]));
    let (mut cost, mut g, mut h) = normal_equations(&theta, samples);
    let mut scale = Vector4::from_fn(|i, _| h[(i, i)].max(f64::MIN_POSITIVE));
    let mut lambda = 1e-3;
    let mut nu = 2.0;
    let mut iterations = 0;
    while iterations < options.max_iterations {
        let (relative, _) = projected_gradient(&theta, &g, cost, lower);
        if relative <= options.relative_gradient_tol || lambda > 1e20 {
            break;
        }
        iterations += 1;
        let held = held_at_bound(&theta, &g, lower);
        let mut system = h;
        let mut rhs = -g;
        for i in 0..4 {
            scale[i] = scale[i].max(h[(i, i)]);
            system[(i, i)] += lambda * scale[i];
            if held[i] {
                system.row_mut(i).fill(0.0);
                system.column_mut(i).fill(0.0);
                system[(i, i)] = 1.0;
                rhs[i] = 0.0;
            }
        }
        let Some(step) = system.cholesky().map(|c| c.solve(&rhs)) else {
            lambda *= nu;
            nu *= 2.0;
            continue;
        };
        let trial: [f64; 4] = std::array::from_fn(|i| (theta[i] + step[i]).max(lower[i]));
        let delta = Vector4::from_fn(|i, _| trial[i] - theta[i]);
        // Predicted reduction of the Gauss-Newton model for the projected step.
        let predicted = -(2.0 * g.dot(&delta) + (h * delta).dot(&delta));
        let (trial_cost, trial_g, trial_h) = normal_equations(&trial, samples);
        let rho = if predicted > 0.0 {
            (cost - trial_cost) / predicted
        } else {
            -1.0
        };
        // Close to the optimum the decrease of S drops below its rounding (S is known to
        // about 1e-16 relative, the predicted decrease is ~ relative_gradient^2 S). There a
        // step is accepted when S does not grow beyond rounding and the projected gradient
        // shrinks, so the gradient criterion can be met.
        let below_rounding = predicted <= 1e-14 * cost
            && trial_cost <= cost * (1.0 + 1e-14)
            && projected_gradient(&trial, &trial_g, trial_cost, lower).0 < relative;
        if (trial_cost < cost && rho > 0.0) || below_rounding {
            theta = trial;
            (cost, g, h) = (trial_cost, trial_g, trial_h);
            lambda *= (1.0 - (2.0 * rho.clamp(0.0, 1.0) - 1.0).powi(3)).max(1.0 / 3.0);
            nu = 2.0;
        } else {
            lambda *= nu;
            nu *= 2.0;
        }
    }
    Run {
        theta,
        cost,
        iterations,
    }
}

/// Deterministic start list from the data's extent: sigma in {0.5, 1, 2, 4} times the
/// largest other-axis current, `c1 x_max` in {1, 4, 16}, `c2` in {0, 0.1 psi_max/x_max},
/// and `c0` chosen so that the model reaches `psi_max` at `(x_max, 0)`.
fn starts(samples: &[AxisSample], axis: &'static str) -> Result<Vec<[f64; 4]>, FitError> {
    let max_abs =
        |f: fn(&AxisSample) -> f64| samples.iter().map(|s| f(s).abs()).fold(0.0, f64::max);
    let x_max = max_abs(|s| s.i_own_a);
    let y_max = max_abs(|s| s.i_other_a);
    let psi_max = max_abs(|s| s.psi_wb);
    if x_max <= 0.0 || y_max <= 0.0 || psi_max <= 0.0 {
        return Err(FitError::DegenerateData { axis });
    }
    let mut list = Vec::with_capacity(24);
    for sigma in [0.5, 1.0, 2.0, 4.0].map(|k| k * y_max) {
        for c1 in [1.0, 4.0, 16.0].map(|k| k / x_max) {
            for c2 in [0.0, 0.1 * psi_max / x_max] {
                let c0 = (psi_max - c2 * x_max) * (2.0 * std::f64::consts::PI).sqrt() * sigma
                    / (c1 * x_max).atan();
                list.push([c0, c1, c2, sigma]);
            }
        }
    }
    Ok(list)
}

/// Fits one axis (one problem of eq. 9) from all starts and keeps the lowest cost.
/// `axis` (`"d"` or `"q"`) only names the axis in errors.
pub fn fit_axis(
    samples: &[AxisSample],
    options: &FitOptions,
    axis: &'static str,
) -> Result<AxisFit, FitError> {
    if samples.len() < 4 {
        return Err(FitError::TooFewSamples {
            axis,
            count: samples.len(),
        });
    }
    if let Some(index) = samples
        .iter()
        .position(|s| !(s.i_own_a.is_finite() && s.i_other_a.is_finite() && s.psi_wb.is_finite()))
    {
        return Err(FitError::NonFiniteSample { axis, index });
    }
    let start_list = starts(samples, axis)?;
    let y_max = samples
        .iter()
        .map(|s| s.i_other_a.abs())
        .fold(0.0, f64::max);
    let lower = lower_bounds(options.monotone, 1e-6 * y_max);
    let runs: Vec<Run> = start_list
        .iter()
        .map(|start| levenberg_marquardt(start, samples, &lower, options))
        .collect();
    let (start_index, best) = runs
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.cost.total_cmp(&b.1.cost))
        .ok_or(FitError::TooFewSamples { axis, count: 0 })?;
    let starts_at_best = runs
        .iter()
        .filter(|r| r.cost <= best.cost * (1.0 + 1e-9))
        .count();
    let (cost, g, _) = normal_equations(&best.theta, samples);
    let (relative_gradient, gradient_norm) = projected_gradient(&best.theta, &g, cost, &lower);
    let max_error_wb = samples
        .iter()
        .map(|s| (axis_eval(&best.theta, s.i_own_a, s.i_other_a).psi_wb - s.psi_wb).abs())
        .fold(0.0, f64::max);
    Ok(AxisFit {
        theta: best.theta,
        cost_wb2: cost,
        rms_error_wb: (cost / samples.len() as f64).sqrt(),
        max_error_wb,
        iterations: best.iterations,
        gradient_norm,
        relative_gradient,
        converged: relative_gradient <= options.relative_gradient_tol,
        active_bounds: std::array::from_fn(|i| best.theta[i] <= lower[i]),
        start_index,
        starts: start_list.len(),
        starts_at_best,
    })
}

/// The samples of both axes from the FEM tables (layout `[i_q index][i_d index]`:
/// `psi_d_wb[k][j]` is `Psi_d(i_d_a[j], i_q_a[k])`).
pub fn grid_samples(tables: &FemTables) -> Result<(Vec<AxisSample>, Vec<AxisSample>), FitError> {
    let (i_d_a, i_q_a) = (&tables.i_d_a, &tables.i_q_a);
    for grid in [&tables.psi_d_wb, &tables.psi_q_wb] {
        let bad_row = grid.iter().find(|row| row.len() != i_d_a.len());
        if grid.len() != i_q_a.len() || bad_row.is_some() {
            return Err(FitError::GridShape {
                rows: grid.len(),
                cols: bad_row.map_or(i_d_a.len(), Vec::len),
                expected_rows: i_q_a.len(),
                expected_cols: i_d_a.len(),
            });
        }
    }
    let mut d = Vec::with_capacity(i_d_a.len() * i_q_a.len());
    let mut q = Vec::with_capacity(i_d_a.len() * i_q_a.len());
    for (k, &i_q) in i_q_a.iter().enumerate() {
        for (j, &i_d) in i_d_a.iter().enumerate() {
            d.push(AxisSample {
                i_own_a: i_d,
                i_other_a: i_q,
                psi_wb: tables.psi_d_wb[k][j],
            });
            q.push(AxisSample {
                i_own_a: i_q,
                i_other_a: i_d,
                psi_wb: tables.psi_q_wb[k][j],
            });
        }
    }
    Ok((d, q))
}

/// Fits both axes of eq. 9 on the FEM grid, each axis independently.
pub fn fit_fem(tables: &FemTables, options: &FitOptions) -> Result<GreyBoxFit, FitError> {
    let (d_samples, q_samples) = grid_samples(tables)?;
    let d = fit_axis(&d_samples, options, "d")?;
    let q = fit_axis(&q_samples, options, "q")?;
    Ok(GreyBoxFit {
        flux: GreyBoxFlux {
            theta_d: d.theta,
            theta_q: q.theta,
        },
        d,
        q,
    })
}

/// Names of the parameters of `theta`, in order, for reports.
pub const PARAMETER_NAMES: [&str; 4] = ["c0", "c1", "c2", "sigma"];
