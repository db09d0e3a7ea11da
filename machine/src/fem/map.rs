//! The FEM flux-linkage map psi(i) as an interpolated table ([`FemFluxMap`]).

use nalgebra::{Matrix2, Vector2};

use super::axis::{Axis, Weights};
use super::data::{FemTables, MachineData};
use super::error::InvalidField;
use crate::flux_model::{CurrentBox, FluxModel};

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
        Self {
            interpolation,
            i_d,
            i_q,
            nodes,
        }
    }

    /// The interpolation in use.
    pub fn interpolation(&self) -> Interpolation {
        self.interpolation
    }

    /// The table range (for the FEM data ±40 A on both axes), the box of the inverse.
    pub fn current_box(&self) -> CurrentBox {
        CurrentBox {
            min_dq_a: Vector2::new(self.i_d.first(), self.i_q.first()),
            max_dq_a: Vector2::new(self.i_d.last(), self.i_q.last()),
        }
    }

    fn weights(&self, i_dq_a: &Vector2<f64>) -> (Weights, Weights) {
        match self.interpolation {
            Interpolation::Bilinear => (self.i_d.linear(i_dq_a.x), self.i_q.linear(i_dq_a.y)),
            Interpolation::Hermite => (self.i_d.hermite(i_dq_a.x), self.i_q.hermite(i_dq_a.y)),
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

impl FluxModel for FemFluxMap {
    fn psi_dq_wb(&self, i_dq_a: &Vector2<f64>) -> Vector2<f64> {
        let (wd, wq) = self.weights(i_dq_a);
        Vector2::new(self.evaluate(0, &wd, &wq).0, self.evaluate(1, &wd, &wq).0)
    }

    fn psi_and_jacobian(&self, i_dq_a: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let (wd, wq) = self.weights(i_dq_a);
        let (psi_d, l_dd, l_dq) = self.evaluate(0, &wd, &wq);
        let (psi_q, l_qd, l_qq) = self.evaluate(1, &wd, &wq);
        (
            Vector2::new(psi_d, psi_q),
            Matrix2::new(l_dd, l_dq, l_qd, l_qq),
        )
    }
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
