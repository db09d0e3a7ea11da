//! The FEM flux-linkage map psi(i) as an interpolated table ([`FemFluxMap`]).

use nalgebra::{Matrix2, Vector2};

use super::axis::{Axis, Weights};
use super::data::{FemTables, MachineData};
use super::error::InvalidField;
use crate::flux_model::{
    CurrentBox, FluxInverse, FluxModel, InverseSettings, current_and_jacobian_from_flux,
    current_from_flux,
};

/// How [`FemFluxMap`] interpolates between the FEM grid points. Both reproduce the table
/// values exactly (bit for bit) at the grid points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Interpolation {
    /// Bilinear in each cell, as the authors' Simulink lookups and `interp2(..., 'linear')`.
    ///
    /// Outside the table (beyond ±40 A on an axis) the current is clamped to the table
    /// edge on that axis, component by component (Simulink `ExtrapMethod = Clip`): psi is
    /// the edge value and the Jacobian column of the clamped current is exactly zero (the
    /// derivative of the clamped map). Inside, the Jacobian is the derivative of the
    /// bilinear patch of the cell; on an interior grid line the cell above (larger
    /// current) is used, on the last grid line the last cell. The Jacobian is
    /// discontinuous across grid lines.
    Bilinear,
    /// C1-smooth bicubic Hermite: node slopes along each axis by the shape-preserving
    /// PCHIP rule (so psi_d stays monotone in i_d along every grid line of i_q and psi_q in
    /// i_q along every grid line of i_d, as the FEM data are), twist (cross derivative)
    /// by the same rule applied along i_q to the i_d slopes.
    ///
    /// Outside the table it continues as the first-order Taylor extension at the edge
    /// (edge value plus edge slope times the distance, per axis, with the twist term in
    /// the corners): psi and the Jacobian stay continuous everywhere, the inductances are
    /// constant beyond the edge along that axis.
    Hermite,
}

/// Node data of one flux component: value, d/di_d, d/di_q and d2/(di_d di_q).
type Node = [f64; 4];

/// The corner values of one cell for the bilinear map, per component `[psi_d, psi_q]`:
/// `[f00, f10, f01, f11]` with the first index along i_d, the second along i_q (one cache
/// line per cell).
type CellCorners = [[f64; 4]; 2];

/// One cell's bilinear patch in the form the closed-form inverse uses:
/// `psi(u, v) = origin + e u + f v + g u v` with the local coordinates
/// `u = (i_d - i_d0) / width_d`, `v = (i_q - i_q0) / width_q` in `[0, 1]`, and the
/// constant cross products of the quadratics ([`solve_patch`]).
#[derive(Debug, Clone, PartialEq)]
struct Patch {
    origin: Vector2<f64>,
    e: Vector2<f64>,
    f: Vector2<f64>,
    g: Vector2<f64>,
    g_x_e: f64,
    g_x_f: f64,
    e_x_f: f64,
    /// Lower-left corner `(i_d0, i_q0)` in A, widths and inverse widths.
    corner_a: Vector2<f64>,
    width_a: Vector2<f64>,
    inverse_width_per_a: Vector2<f64>,
    /// Whether the cell has a neighbour on every side: a solution in it (local coordinates
    /// within [`CELL_EDGE_TOLERANCE`] of `[0, 1]`) then lies in the table.
    interior: bool,
}

/// `a x b = a_1 b_2 - a_2 b_1`.
#[inline]
fn cross(a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

impl Patch {
    fn new(
        corners: &CellCorners,
        corner_a: Vector2<f64>,
        width_a: Vector2<f64>,
        interior: bool,
    ) -> Self {
        let [d, q] = corners;
        let e = Vector2::new(d[1] - d[0], q[1] - q[0]);
        let f = Vector2::new(d[2] - d[0], q[2] - q[0]);
        let g = Vector2::new(d[3] - d[1] - d[2] + d[0], q[3] - q[1] - q[2] + q[0]);
        Self {
            origin: Vector2::new(d[0], q[0]),
            e,
            f,
            g,
            g_x_e: cross(&g, &e),
            g_x_f: cross(&g, &f),
            e_x_f: cross(&e, &f),
            corner_a,
            width_a,
            inverse_width_per_a: width_a.map(|w| 1.0 / w),
            interior,
        }
    }
}

/// The closed-form inverse's first cell along a uniform axis (the FEM grid's 4 A steps):
/// `floor((x - x_0) / width)`, clamped to the grid, without the exact search's correction
/// against the nodes ([`Axis::cell_index`]): at a node its rounding can start the walk in
/// the neighbouring cell, where the solution lies on the edge (within
/// [`CELL_EDGE_TOLERANCE`]) or one step away.
#[derive(Debug, Clone, Copy, PartialEq)]
struct UniformStart {
    first_a: f64,
    inverse_width_per_a: f64,
    last_cell: f64,
}

impl UniformStart {
    /// The start of `axis` when its cells are equally wide (to 1e-12 relative, the
    /// criterion of [`Axis::cell_index`]'s O(1) search), `None` otherwise.
    fn of(axis: &Axis) -> Option<Self> {
        let (first_a, width_a, inverse_width_per_a) = axis.cell_origin(0);
        let uniform =
            (0..axis.cells()).all(|j| (axis.cell_origin(j).1 - width_a).abs() <= 1e-12 * width_a);
        uniform.then(|| Self {
            first_a,
            inverse_width_per_a,
            last_cell: (axis.cells() - 1) as f64,
        })
    }
}

/// The closed-form inverse's first cell along `axis` for the guess `x`: the uniform start
/// when there is one, otherwise the exact search.
#[inline(always)]
fn start_cell(start: &Option<UniformStart>, axis: &Axis, x: f64) -> usize {
    match start {
        Some(s) => {
            // In [0, last_cell] (NaN: 0), so the conversions are exact.
            let t = ((x - s.first_a) * s.inverse_width_per_a)
                .max(0.0)
                .min(s.last_cell);
            t as u32 as usize
        }
        None => axis.cell_index(x),
    }
}

/// Cells the closed-form inverse walks through before it hands over to the Newton inverse.
const MAX_CELL_WALK: usize = 12;

/// Local coordinates this far outside `[0, 1]` (relative to the cell width) still count as
/// inside the cell: the neighbouring patch agrees there to ~1e-14 Wb, and a solution on a
/// grid line must not bounce between the two cells.
const CELL_EDGE_TOLERANCE: f64 = 1e-12;

/// The FEM flux map psi(i), interpolated as chosen (see [`Interpolation`]).
///
/// Evaluation is allocation-free, panic-free (NaN in gives NaN out) and deterministic.
#[derive(Debug, Clone, PartialEq)]
pub struct FemFluxMap {
    interpolation: Interpolation,
    i_d: Axis,
    i_q: Axis,
    /// `[psi_d nodes, psi_q nodes]`, each indexed `k * n_id + j` (k: i_q, j: i_d).
    nodes: [Vec<Node>; 2],
    /// Corner values per cell for the bilinear map, indexed `k * (n_id - 1) + j`.
    cells: Vec<CellCorners>,
    /// The same cells as patches for the closed-form inverse, same indexing.
    patches: Vec<Patch>,
    /// The closed-form inverse's first cell on uniform axes (`[i_d, i_q]`).
    uniform_start: [Option<UniformStart>; 2],
    /// The table range.
    current_box: CurrentBox,
}

impl FemFluxMap {
    /// The map of machine data that passed [`MachineData::validate`] (as every
    /// [`MachineData::load`] result has). Data built or changed in code must be checked
    /// first (or use [`FemFluxMap::new`]): this constructor assumes the structure.
    pub fn from_machine_data(data: &MachineData, interpolation: Interpolation) -> Self {
        Self::build(&data.fem, interpolation)
    }

    /// The map of `tables` after [`FemTables::validate_structure`] (grids, shapes,
    /// finiteness of `psi_d_wb`, `psi_q_wb`; the torque table is not used, so the tables
    /// may hold any pair of functions on the grid, e.g. derivative tables).
    pub fn new(tables: &FemTables, interpolation: Interpolation) -> Result<Self, InvalidField> {
        tables.validate_structure()?;
        Ok(Self::build(tables, interpolation))
    }

    fn build(tables: &FemTables, interpolation: Interpolation) -> Self {
        let i_d = Axis::new(&tables.i_d_a);
        let i_q = Axis::new(&tables.i_q_a);
        let nodes = [&tables.psi_d_wb, &tables.psi_q_wb].map(|t| node_data(&i_d, &i_q, t));
        let cells = cell_corners(&i_d, &i_q, &nodes);
        let patches = cells
            .iter()
            .enumerate()
            .map(|(index, corners)| {
                let (j, k) = (index % i_d.cells(), index / i_d.cells());
                let (x0, width_d, _) = i_d.cell_origin(j);
                let (y0, width_q, _) = i_q.cell_origin(k);
                let interior = (1..i_d.cells().saturating_sub(1)).contains(&j)
                    && (1..i_q.cells().saturating_sub(1)).contains(&k);
                Patch::new(
                    corners,
                    Vector2::new(x0, y0),
                    Vector2::new(width_d, width_q),
                    interior,
                )
            })
            .collect();
        let current_box = CurrentBox {
            min_dq_a: Vector2::new(i_d.first(), i_q.first()),
            max_dq_a: Vector2::new(i_d.last(), i_q.last()),
        };
        let uniform_start = [UniformStart::of(&i_d), UniformStart::of(&i_q)];
        Self {
            interpolation,
            i_d,
            i_q,
            nodes,
            cells,
            patches,
            uniform_start,
            current_box,
        }
    }

    /// The interpolation in use.
    pub fn interpolation(&self) -> Interpolation {
        self.interpolation
    }

    /// The table range (for the FEM data ±40 A on both axes), the box of the inverse.
    pub fn current_box(&self) -> CurrentBox {
        self.current_box
    }

    fn weights(&self, i_dq_a: &Vector2<f64>) -> (Weights, Weights) {
        match self.interpolation {
            Interpolation::Bilinear => (self.i_d.linear(i_dq_a.x), self.i_q.linear(i_dq_a.y)),
            Interpolation::Hermite => (self.i_d.hermite(i_dq_a.x), self.i_q.hermite(i_dq_a.y)),
        }
    }

    /// Value and both partial derivatives of both components on the bilinear map (the
    /// Hermite evaluation without its slope terms, which are zero for this map).
    fn evaluate_bilinear(&self, i_dq_a: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let (wd, wq) = (self.i_d.linear(i_dq_a.x), self.i_q.linear(i_dq_a.y));
        let cell = &self.cells[wq.j * self.i_d.cells() + wd.j];
        let component = |c: &[f64; 4]| {
            let low = wd.value[0] * c[0] + wd.value[1] * c[1];
            let high = wd.value[0] * c[2] + wd.value[1] * c[3];
            let d_low = wd.d_value[0] * c[0] + wd.d_value[1] * c[1];
            let d_high = wd.d_value[0] * c[2] + wd.d_value[1] * c[3];
            (
                wq.value[0] * low + wq.value[1] * high,
                wq.value[0] * d_low + wq.value[1] * d_high,
                wq.d_value[0] * low + wq.d_value[1] * high,
            )
        };
        let (psi_d, l_dd, l_dq) = component(&cell[0]);
        let (psi_q, l_qd, l_qq) = component(&cell[1]);
        (
            Vector2::new(psi_d, psi_q),
            Matrix2::new(l_dd, l_dq, l_qd, l_qq),
        )
    }

    /// Closed-form inverse of the bilinear map: from the cell of `i_guess_a` ([`start_cell`]), solve the
    /// cell's bilinear patch for the local coordinates ([`solve_patch`]), walk to the
    /// neighbouring cell the solution points to until it lies in its own cell
    /// ([`FemFluxMap::walk`]). `None` when the walk leaves the table, does not settle
    /// within [`MAX_CELL_WALK`] cells or meets a degenerate patch (the caller then uses the
    /// guarded Newton inverse).
    #[inline(always)]
    fn bilinear_inverse(
        &self,
        psi_target_wb: &Vector2<f64>,
        i_guess_a: &Vector2<f64>,
    ) -> Option<BilinearSolution<'_>> {
        let j_d = start_cell(&self.uniform_start[0], &self.i_d, i_guess_a.x);
        let j_q = start_cell(&self.uniform_start[1], &self.i_q, i_guess_a.y);
        let patch = self.patches.get(j_q * self.i_d.cells() + j_d)?;
        match solve_in_cell(patch, psi_target_wb) {
            Some((u, v)) => Some(self.patch_solution(patch, u, v, psi_target_wb)),
            None => self.walk(psi_target_wb, (j_d, j_q)),
        }
    }

    /// The walk of [`FemFluxMap::bilinear_inverse`] from the cell `(j_d, j_q)` (out of
    /// line: the solution is almost always in the guess's cell).
    #[cold]
    #[inline(never)]
    fn walk(
        &self,
        psi_target_wb: &Vector2<f64>,
        (mut j_d, mut j_q): (usize, usize),
    ) -> Option<BilinearSolution<'_>> {
        let (cells_d, cells_q) = (self.i_d.cells(), self.i_q.cells());
        for _ in 0..MAX_CELL_WALK {
            let patch = self.patches.get(j_q * cells_d + j_d)?;
            let (u, v) = solve_patch(patch, psi_target_wb)?;
            let (step_d, step_q) = (cell_step(u, cells_d), cell_step(v, cells_q));
            if step_d == 0 && step_q == 0 {
                return Some(self.patch_solution(patch, u, v, psi_target_wb));
            }
            let next_d = j_d.saturating_add_signed(step_d).min(cells_d - 1);
            let next_q = j_q.saturating_add_signed(step_q).min(cells_q - 1);
            if (next_d, next_q) == (j_d, j_q) {
                return None;
            }
            (j_d, j_q) = (next_d, next_q);
        }
        None
    }

    /// Current and residual of the solution `(u, v)` on `patch`.
    #[inline(always)]
    fn patch_solution<'m>(
        &self,
        patch: &'m Patch,
        u: f64,
        v: f64,
        psi_target_wb: &Vector2<f64>,
    ) -> BilinearSolution<'m> {
        let unclamped = patch.corner_a + patch.width_a.component_mul(&Vector2::new(u, v));
        // At the table edge the tolerated overshoot is clamped away: evaluate there.
        let (i_dq_a, u, v) = if patch.interior || self.current_box.contains(&unclamped) {
            (unclamped, u, v)
        } else {
            let i_dq_a = self.current_box.clamp(&unclamped);
            let local = (i_dq_a - patch.corner_a).component_mul(&patch.inverse_width_per_a);
            (i_dq_a, local.x, local.y)
        };
        let psi = patch.origin + patch.e * u + patch.f * v + patch.g * (u * v);
        BilinearSolution {
            i_dq_a,
            residual_wb: (psi - psi_target_wb).amax(),
            patch,
            u,
            v,
        }
    }

    /// The closed-form inverse when it applies and meets the tolerance (see
    /// [`FluxModel::inverse_with_jacobian`] of this map), otherwise `Err` with the guess
    /// for the Newton inverse (the closed-form result when there is one).
    #[inline(always)]
    fn closed_form_inverse(
        &self,
        psi_target_wb: &Vector2<f64>,
        i_guess_a: &Vector2<f64>,
        bounds: &CurrentBox,
        settings: &InverseSettings,
    ) -> Result<BilinearSolution<'_>, Vector2<f64>> {
        // One sum is finite only if every term is (non-finite or huge input goes to the
        // Newton inverse, which reports it).
        let table = &self.current_box;
        let closed_form = self.interpolation == Interpolation::Bilinear
            && bounds.min_dq_a.x == table.min_dq_a.x
            && bounds.min_dq_a.y == table.min_dq_a.y
            && bounds.max_dq_a.x == table.max_dq_a.x
            && bounds.max_dq_a.y == table.max_dq_a.y
            && (psi_target_wb.x + psi_target_wb.y + i_guess_a.x + i_guess_a.y).is_finite()
            && settings.tolerance_wb >= 0.0;
        if !closed_form {
            return Err(*i_guess_a);
        }
        match self.bilinear_inverse(psi_target_wb, i_guess_a) {
            Some(solution) if solution.residual_wb <= settings.tolerance_wb => Ok(solution),
            Some(solution) => Err(solution.i_dq_a),
            None => Err(*i_guess_a),
        }
    }

    /// Value and both partial derivatives of one component.
    fn evaluate(&self, component: usize, wd: &Weights, wq: &Weights) -> (f64, f64, f64) {
        let n_id = self.i_d.len();
        let nodes = &self.nodes[component];
        let (mut value, mut d_id, mut d_iq) = (0.0, 0.0, 0.0);
        for a in 0..2 {
            for b in 0..2 {
                let [f, f_d, f_q, f_dq] = nodes[(wq.j + a) * n_id + wd.j + b];
                // Along i_d: value and slope blend of this node, for value and q-slope.
                let along_d = wd.value[b] * f + wd.slope[b] * f_d;
                let along_d_q = wd.value[b] * f_q + wd.slope[b] * f_dq;
                let d_along_d = wd.d_value[b] * f + wd.d_slope[b] * f_d;
                let d_along_d_q = wd.d_value[b] * f_q + wd.d_slope[b] * f_dq;
                value += wq.value[a] * along_d + wq.slope[a] * along_d_q;
                d_id += wq.value[a] * d_along_d + wq.slope[a] * d_along_d_q;
                d_iq += wq.d_value[a] * along_d + wq.d_slope[a] * along_d_q;
            }
        }
        (value, d_id, d_iq)
    }
}

/// A solution of the closed-form bilinear inverse: the current, the residual on the
/// solving cell's patch and the local coordinates there (for the Jacobian).
struct BilinearSolution<'m> {
    i_dq_a: Vector2<f64>,
    residual_wb: f64,
    patch: &'m Patch,
    u: f64,
    v: f64,
}

impl BilinearSolution<'_> {
    /// The Jacobian of the solving cell's patch at the solution, in H.
    fn jacobian_h(&self) -> Matrix2<f64> {
        let patch = self.patch;
        let d_du = (patch.e + patch.g * self.v) * patch.inverse_width_per_a.x;
        let d_dv = (patch.f + patch.g * self.u) * patch.inverse_width_per_a.y;
        Matrix2::from_columns(&[d_du, d_dv])
    }

    /// The solution as a converged inverse (0 iterations).
    fn converged(&self) -> FluxInverse {
        FluxInverse::Converged {
            i_dq_a: self.i_dq_a,
            iterations: 0,
            residual_wb: self.residual_wb,
        }
    }
}

/// The cell step along one axis for the local coordinate `t`: 0 inside the cell (with
/// [`CELL_EDGE_TOLERANCE`]), otherwise `floor(t)` (at most the number of cells), halved
/// beyond two cells: far from the target the walk's estimate overshoots on the saturating
/// map, and full jumps would bounce between the table edges.
#[inline]
fn cell_step(t: f64, cells: usize) -> isize {
    if inside_cell(t) {
        0
    } else {
        // Saturating cast: a far-away extrapolation jumps at most across the grid.
        let jump = t.floor().clamp(-(cells as f64), cells as f64) as isize;
        if jump.abs() <= 2 { jump } else { jump / 2 }
    }
}

/// Local coordinates `(u, v)` with `patch(u, v) = psi_target` on the bilinear patch
/// `p(u, v) = origin + e u + f v + g u v` ([`Patch`]), `h = psi_target - origin`.
///
/// Eliminating `v` (cross product with `f + g u`) leaves `a_u u^2 + b_u u + c_u = 0` with
/// `a_u = g x e`, `b_u = h x g - e x f`, `c_u = h x f`; eliminating `u` (cross product
/// with `e + g v`) leaves `a_v v^2 + b_v v + c_v = 0` with `a_v = g x f`,
/// `b_v = h x g + e x f`, `c_v = h x e`. Of each quadratic the root continuing the
/// parallelogram solution (`a -> 0`) is `c / q`, `q = -(b + sign(b) sqrt(b^2 - 4 a c)) / 2`
/// (no cancellation); the two are solved independently (short dependency chain), their
/// consistency is checked by the caller's residual. When that pair lies outside the cell,
/// the other roots `q / a` are tried. For a negative discriminant (no solution on this
/// patch) the parallelogram solution, for the walk only (inside the cell the caller's
/// residual check rejects it). `None` for a degenerate patch.
fn solve_patch(patch: &Patch, psi_target_wb: &Vector2<f64>) -> Option<(f64, f64)> {
    solve_in_cell(patch, psi_target_wb)
        .or_else(|| solve_patch_otherwise(patch, &(psi_target_wb - patch.origin)))
}

/// [`solve_patch`]'s common case: the principal roots, a pair inside the cell (so finite);
/// `None` otherwise.
#[inline(always)]
fn solve_in_cell(patch: &Patch, psi_target_wb: &Vector2<f64>) -> Option<(f64, f64)> {
    match principal_roots(patch, &(psi_target_wb - patch.origin)) {
        (Some((u, _)), Some((v, _))) if inside_cell(u) && inside_cell(v) => Some((u, v)),
        _ => None,
    }
}

/// One axis of [`principal_roots`]: `(c / q, q)`, `None` for a negative discriminant.
type AxisRoot = Option<(f64, f64)>;

/// Per axis of [`solve_patch`] the root `c / q` continuing the parallelogram solution and
/// `q` (the other root is `q / a`), `None` for a negative discriminant. `c / q` is computed
/// as `(-2 c) / (b + sign(b) sqrt(b^2 - 4 a c))`: exactly the same (a power-of-two
/// scaling), one product less after the square root.
#[inline(always)]
fn principal_roots(patch: &Patch, h: &Vector2<f64>) -> (AxisRoot, AxisRoot) {
    let h_x_g = cross(h, &patch.g);
    let root = |a: f64, b: f64, c: f64| {
        let discriminant = b * b - 4.0 * a * c;
        let b_plus_root = b + discriminant.sqrt().copysign(b);
        (discriminant >= 0.0).then_some(((-2.0 * c) / b_plus_root, -0.5 * b_plus_root))
    };
    (
        root(patch.g_x_e, h_x_g - patch.e_x_f, cross(h, &patch.f)),
        root(patch.g_x_f, h_x_g + patch.e_x_f, cross(h, &patch.e)),
    )
}

/// Whether the local coordinate `t` lies in the cell (with [`CELL_EDGE_TOLERANCE`]).
#[inline(always)]
fn inside_cell(t: f64) -> bool {
    (-CELL_EDGE_TOLERANCE..=1.0 + CELL_EDGE_TOLERANCE).contains(&t)
}

/// [`solve_patch`] for `h = psi_target - origin` when the principal roots are not a
/// pair inside the cell.
#[cold]
#[inline(never)]
fn solve_patch_otherwise(patch: &Patch, h: &Vector2<f64>) -> Option<(f64, f64)> {
    let (Some((u, q_u)), Some((v, q_v))) = principal_roots(patch, h) else {
        // No real solution on this patch (far from the target, the extrapolated patch
        // folds): the parallelogram solution shows the way to walk.
        return parallelogram(patch, h);
    };
    if !(u.is_finite() && v.is_finite()) {
        return None;
    }
    // The other roots (finite only for a non-degenerate quadratic), in any combination.
    let (u_other, v_other) = (q_u / patch.g_x_e, q_v / patch.g_x_f);
    let other = [(u_other, v), (u, v_other), (u_other, v_other)]
        .into_iter()
        .find(|&(u, v)| inside_cell(u) && inside_cell(v));
    if other.is_some() {
        return other;
    }
    // Outside the cell: beyond the neighbours the parallelogram solution shows the way
    // more reliably than the patch extrapolated that far (it folds on the saturating map).
    let near = |t: f64| (-1.0..=2.0).contains(&t);
    if near(u) && near(v) {
        Some((u, v))
    } else {
        parallelogram(patch, h)
    }
}

/// The solution of the patch without its twist (`g = 0`): `h = e u + f v`, for the walk
/// only.
fn parallelogram(patch: &Patch, h: &Vector2<f64>) -> Option<(f64, f64)> {
    let u = cross(h, &patch.f) / patch.e_x_f;
    let v = -cross(h, &patch.e) / patch.e_x_f;
    (u.is_finite() && v.is_finite()).then_some((u, v))
}

impl FluxModel for FemFluxMap {
    fn psi_dq_wb(&self, i_dq_a: &Vector2<f64>) -> Vector2<f64> {
        if self.interpolation == Interpolation::Bilinear {
            return self.evaluate_bilinear(i_dq_a).0;
        }
        let (wd, wq) = self.weights(i_dq_a);
        Vector2::new(self.evaluate(0, &wd, &wq).0, self.evaluate(1, &wd, &wq).0)
    }

    fn psi_and_jacobian(&self, i_dq_a: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        if self.interpolation == Interpolation::Bilinear {
            return self.evaluate_bilinear(i_dq_a);
        }
        let (wd, wq) = self.weights(i_dq_a);
        let (psi_d, l_dd, l_dq) = self.evaluate(0, &wd, &wq);
        let (psi_q, l_qd, l_qq) = self.evaluate(1, &wd, &wq);
        (
            Vector2::new(psi_d, psi_q),
            Matrix2::new(l_dd, l_dq, l_qd, l_qq),
        )
    }

    /// The bilinear map: the closed-form per-cell inverse (in the cell of `i_guess_a`, the
    /// patch `psi = f00 + e u + f v + g u v` solved for the local coordinates by one
    /// quadratic per axis, walking to the cell the solution points to; `iterations = 0`,
    /// the residual evaluated on the solving cell's patch, the Jacobian of that patch;
    /// the guess only matters through its cell), when `bounds` is the table range and
    /// the target lies in the table; otherwise, or when the closed form misses the
    /// tolerance, the guarded Newton inverse [`current_and_jacobian_from_flux`] (from the
    /// closed-form result when there is one). The Hermite map: the Newton inverse.
    fn inverse_with_jacobian(
        &self,
        psi_target_wb: &Vector2<f64>,
        i_guess_a: &Vector2<f64>,
        bounds: &CurrentBox,
        settings: &InverseSettings,
    ) -> (FluxInverse, Matrix2<f64>) {
        match self.closed_form_inverse(psi_target_wb, i_guess_a, bounds, settings) {
            Ok(solution) => (solution.converged(), solution.jacobian_h()),
            Err(guess) => {
                current_and_jacobian_from_flux(self, psi_target_wb, &guess, bounds, settings)
            }
        }
    }

    /// As [`FluxModel::inverse_with_jacobian`] of this map (the same closed form and
    /// fallback, the same result bit for bit) without the Jacobian's arithmetic.
    #[inline(always)]
    fn inverse(
        &self,
        psi_target_wb: &Vector2<f64>,
        i_guess_a: &Vector2<f64>,
        bounds: &CurrentBox,
        settings: &InverseSettings,
    ) -> FluxInverse {
        match self.closed_form_inverse(psi_target_wb, i_guess_a, bounds, settings) {
            Ok(solution) => solution.converged(),
            Err(guess) => current_from_flux(self, psi_target_wb, &guess, bounds, settings),
        }
    }
}

/// Corner values of every cell of the bilinear map.
fn cell_corners(i_d: &Axis, i_q: &Axis, nodes: &[Vec<Node>; 2]) -> Vec<CellCorners> {
    let n_id = i_d.len();
    let mut cells = Vec::with_capacity(i_d.cells() * i_q.cells());
    for k in 0..i_q.cells() {
        for j in 0..i_d.cells() {
            let corners = |c: &Vec<Node>| {
                [
                    c[k * n_id + j][0],
                    c[k * n_id + j + 1][0],
                    c[(k + 1) * n_id + j][0],
                    c[(k + 1) * n_id + j + 1][0],
                ]
            };
            cells.push([corners(&nodes[0]), corners(&nodes[1])]);
        }
    }
    cells
}

/// Values and PCHIP slopes of one `[n_iq][n_id]` table.
fn node_data(i_d: &Axis, i_q: &Axis, table: &[Vec<f64>]) -> Vec<Node> {
    let (n_id, n_iq) = (i_d.len(), i_q.len());
    let mut nodes = vec![[0.0; 4]; n_id * n_iq];
    let mut slopes = vec![0.0; n_id.max(n_iq)];
    let mut column = vec![0.0; n_iq];
    for (k, row) in table.iter().enumerate() {
        i_d.pchip_slopes(row, &mut slopes[..n_id]);
        for j in 0..n_id {
            nodes[k * n_id + j][0] = row[j];
            nodes[k * n_id + j][1] = slopes[j];
        }
    }
    for j in 0..n_id {
        for (field, source) in [(2, 0), (3, 1)] {
            for k in 0..n_iq {
                column[k] = nodes[k * n_id + j][source];
            }
            i_q.pchip_slopes(&column, &mut slopes[..n_iq]);
            for k in 0..n_iq {
                nodes[k * n_id + j][field] = slopes[k];
            }
        }
    }
    nodes
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    fn maps() -> [FemFluxMap; 2] {
        let data =
            MachineData::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rsm_fem.json"))
                .expect("machine data");
        [Interpolation::Bilinear, Interpolation::Hermite]
            .map(|interpolation| FemFluxMap::from_machine_data(&data, interpolation))
    }

    /// `inverse` returns exactly the result of `inverse_with_jacobian` (closed form,
    /// Newton fallback outside the map, other bounds, non-finite input; both maps).
    #[test]
    fn inverse_is_inverse_with_jacobian_without_the_jacobian() {
        let settings = InverseSettings::default();
        for map in maps() {
            let table = map.current_box();
            let other = CurrentBox {
                min_dq_a: Vector2::new(-30.0, -35.0),
                max_dq_a: Vector2::new(30.0, 35.0),
            };
            let mut variants = [0usize; 4];
            for k in 0..=40 {
                for m in 0..=40 {
                    // Currents from -50 to 50 A: the fluxes beyond the table are outside
                    // the map.
                    let i = Vector2::new(2.5 * f64::from(k) - 50.0, 2.5 * f64::from(m) - 50.0);
                    let psi = map.psi_dq_wb(&table.clamp(&i)) * if k % 7 == 0 { 1.3 } else { 1.0 };
                    let guesses = [Vector2::zeros(), i * 0.9, Vector2::new(40.0, -40.0)];
                    for (guess, bounds) in guesses.iter().zip([table, table, other]) {
                        let expected = map.inverse_with_jacobian(&psi, guess, &bounds, &settings).0;
                        let result = map.inverse(&psi, guess, &bounds, &settings);
                        assert_eq!(
                            format!("{result:?}"),
                            format!("{expected:?}"),
                            "psi {psi:?}"
                        );
                        variants[match result {
                            FluxInverse::Converged { iterations: 0, .. } => 0,
                            FluxInverse::Converged { .. } => 1,
                            FluxInverse::Unreachable { .. } => 2,
                            _ => 3,
                        }] += 1;
                    }
                }
            }
            // Both paths were exercised (closed form on the bilinear map, Newton and
            // unreachable targets on both).
            if map.interpolation() == Interpolation::Bilinear {
                assert!(variants[0] > 1000, "{variants:?}");
            }
            assert!(variants[1] > 100 && variants[2] > 100, "{variants:?}");
            let nan = Vector2::new(f64::NAN, 0.5);
            assert_eq!(
                map.inverse(&nan, &Vector2::zeros(), &table, &settings),
                FluxInverse::InvalidInput
            );
        }
    }
}
