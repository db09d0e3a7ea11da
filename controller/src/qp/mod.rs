//! A dense, warm-started dual active-set solver (Goldfarb-Idnani) for the strictly convex QPs
//! of the condensed NMPC problem (the QP (15) of the paper after condensing):
//!
//! ```text
//! min_x  1/2 x' H x + g' x      s.t.  A x <= b,      H = H' > 0
//! ```
//!
//! sized for `n = 2N` variables and `m = 7N` inequalities (per stage: one linearised disk and
//! the six facets of the dq safety hexagon).
//!
//! # Method
//!
//! The dual method of Goldfarb and Idnani (Math. Programming 27, 1983) starts from the
//! unconstrained minimum and adds violated constraints one at a time, keeping every iterate the
//! minimiser over its working set with non-negative multipliers (dual feasibility). The working
//! set is represented by `J = L^-T Q` and the upper-triangular `R` of the QR factorisation of
//! `L^-1 N` (`H = L L'`, `N` the normals of the working set), updated by Givens rotations when
//! a constraint is added or dropped: `O(n^2)` per iteration, no refactorisation.
//!
//! # Degeneracy (LICQ failure)
//!
//! When the linearised disk coincides with a hexagon facet, or a row is duplicated, the
//! normal of the constraint to add is a combination of the working set's normals: the primal
//! step direction vanishes. The method then takes a pure dual step that drives one working
//! constraint's multiplier to zero and drops it (the Goldfarb-Idnani treatment of linearly
//! dependent constraints), so the working set always has linearly independent normals. If no
//! multiplier can decrease, the problem is infeasible (the dual is unbounded).
//!
//! # Warm start
//!
//! [`ActiveSetQp::solve`] with `warm_start = true` starts from the previous solve's active
//! set: its normals are factorised directly (skipping any that are linearly dependent), the
//! equality-constrained minimiser and its multipliers are computed in closed form, and
//! constraints with negative multipliers are dropped until the point is dual feasible. If the
//! previous active set is still optimal the solve ends without an iteration.
//!
//! # Real time
//!
//! All storage is allocated in [`ActiveSetQp::new`]; [`ActiveSetQp::set_hessian`] (the
//! Cholesky factorisation) and [`ActiveSetQp::set_constraints`] (a row-major copy with row
//! norms and nonzero ranges), both done in the RTI preparation, and
//! [`ActiveSetQp::solve_prepared`] (the feedback) do not allocate, do not panic and report
//! the outcome as a [`QpStatus`]. [`ActiveSetQp::solve`] does both of the latter.

mod factor;
mod solver;

pub use solver::ActiveSetQp;

/// Settings of the active-set solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpSettings {
    /// Maximum number of working-set changes (constraint additions plus drops) per solve.
    pub max_iterations: usize,
    /// A constraint counts as violated when its distance to the feasible half-plane,
    /// `(a_i' x - b_i) / |a_i|`, exceeds `feasibility_tol * (1 + |b_i| / |a_i|)`.
    pub feasibility_tol: f64,
    /// A constraint normal counts as linearly dependent on the working set when the part of
    /// `L^-1 a` orthogonal to the working set is below `dependence_tol` times `|L^-1 a|`.
    pub dependence_tol: f64,
}

impl Default for QpSettings {
    /// 200 iterations, feasibility 1e-10 (relative), dependence 1e-10.
    fn default() -> Self {
        Self {
            max_iterations: 200,
            feasibility_tol: 1e-10,
            dependence_tol: 1e-10,
        }
    }
}

/// Outcome of one solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpStatus {
    /// An optimal solution was found (primal and dual feasible, complementary).
    Optimal,
    /// The constraints are inconsistent.
    Infeasible,
    /// The iteration cap was reached; the iterate is dual feasible but violates constraints.
    IterationLimit,
    /// Wrong dimensions, non-finite data, or no valid Hessian factorisation.
    InvalidInput,
}

impl QpStatus {
    /// `true` for [`QpStatus::Optimal`].
    pub fn is_optimal(self) -> bool {
        self == Self::Optimal
    }
}

/// Errors of the set-up operations (construction, Hessian factorisation).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum QpError {
    /// The problem needs at least one variable.
    #[error("QP workspace: n = {n} variables, m = {m} constraints: need n >= 1")]
    Dimensions {
        /// Variables.
        n: usize,
        /// Constraints.
        m: usize,
    },
    /// A setting is out of range.
    #[error("QP settings: {field} = {value} is out of range ({reason})")]
    Settings {
        /// The offending field of [`QpSettings`].
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is required.
        reason: &'static str,
    },
    /// The Hessian has the wrong shape.
    #[error("QP Hessian is {rows}x{cols}, expected {n}x{n}")]
    HessianShape {
        /// Rows given.
        rows: usize,
        /// Columns given.
        cols: usize,
        /// Expected size.
        n: usize,
    },
    /// The constraint matrix has the wrong shape.
    #[error("QP constraint matrix is {rows}x{cols}, expected {m}x{n}")]
    ConstraintShape {
        /// Rows given.
        rows: usize,
        /// Columns given.
        cols: usize,
        /// Expected rows.
        m: usize,
        /// Expected columns.
        n: usize,
    },
    /// The constraint matrix has a non-finite entry.
    #[error("QP constraint matrix entry ({row}, {col}) is not finite")]
    NonFiniteConstraint {
        /// Row.
        row: usize,
        /// Column.
        col: usize,
    },
    /// The Hessian is not symmetric positive definite (or not finite).
    #[error("QP Hessian is not positive definite (Cholesky pivot {pivot} = {value:e})")]
    NotPositiveDefinite {
        /// Index of the failing pivot.
        pivot: usize,
        /// The pivot's value before the square root.
        value: f64,
    },
}
