//! One grid axis of the FEM tables: cell search, the 1-D interpolation weights of both
//! interpolations, and the shape-preserving slopes of the smooth one.

/// Weights of one axis at one abscissa: the value of the 1-D interpolant is
/// `value[0] f_j + value[1] f_{j+1} + slope[0] m_j + slope[1] m_{j+1}` (node values f,
/// node slopes m), its derivative the same with `d_value`, `d_slope`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Weights {
    /// Index of the lower node of the cell.
    pub j: usize,
    pub value: [f64; 2],
    pub slope: [f64; 2],
    pub d_value: [f64; 2],
    pub d_slope: [f64; 2],
}

/// A strictly increasing grid with at least two nodes (validated by the data loader).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Axis {
    nodes: Vec<f64>,
}

impl Axis {
    pub fn new(nodes: &[f64]) -> Self {
        Self {
            nodes: nodes.to_vec(),
        }
    }

    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    pub fn first(&self) -> f64 {
        self.nodes[0]
    }

    pub fn last(&self) -> f64 {
        self.nodes[self.nodes.len() - 1]
    }

    /// The cell `[x_j, x_j+1]` holding `x` (interior nodes start their right cell; the
    /// last node ends the last cell), with its local coordinate `t` and width. `x` must be
    /// inside the grid or NaN (NaN gives cell 0 and `t = NaN`).
    fn cell(&self, x: f64) -> (usize, f64, f64) {
        let j = self
            .nodes
            .partition_point(|&node| node <= x)
            .saturating_sub(1)
            .min(self.nodes.len() - 2);
        let (x0, x1) = (self.nodes[j], self.nodes[j + 1]);
        let h = x1 - x0;
        (j, (x - x0) / h, h)
    }

    /// Bilinear weights, clamped: outside the grid the value is that of the nearest edge
    /// node and the derivative is zero (the exact derivative of the clamped interpolant).
    pub fn linear(&self, x: f64) -> Weights {
        let inside = !(x < self.first() || x > self.last());
        let (j, t, h) = self.cell(x.clamp(self.first(), self.last()));
        let d = if inside { 1.0 / h } else { 0.0 };
        Weights {
            j,
            value: [1.0 - t, t],
            slope: [0.0; 2],
            d_value: [-d, d],
            d_slope: [0.0; 2],
        }
    }

    /// Cubic Hermite weights; outside the grid the first-order Taylor extension at the
    /// edge node (value plus edge slope times distance), so the interpolant stays C1.
    pub fn hermite(&self, x: f64) -> Weights {
        if x < self.first() {
            return Weights {
                j: 0,
                value: [1.0, 0.0],
                slope: [x - self.first(), 0.0],
                d_value: [0.0; 2],
                d_slope: [1.0, 0.0],
            };
        }
        if x > self.last() {
            return Weights {
                j: self.nodes.len() - 2,
                value: [0.0, 1.0],
                slope: [0.0, x - self.last()],
                d_value: [0.0; 2],
                d_slope: [0.0, 1.0],
            };
        }
        let (j, t, h) = self.cell(x);
        let s = 1.0 - t;
        Weights {
            j,
            value: [(1.0 + 2.0 * t) * s * s, t * t * (3.0 - 2.0 * t)],
            slope: [h * t * s * s, -h * t * t * s],
            d_value: [-6.0 * t * s / h, 6.0 * t * s / h],
            d_slope: [s * (1.0 - 3.0 * t), t * (3.0 * t - 2.0)],
        }
    }

    /// Shape-preserving (monotone piecewise cubic, Fritsch-Carlson/Fritsch-Butland as in
    /// PCHIP) node slopes of the samples `f` (one per node) along this axis, into `out`.
    ///
    /// Interior node: 0 where the neighbouring secants differ in sign or one is zero,
    /// otherwise their weighted harmonic mean. End nodes: the three-point formula,
    /// limited to keep the sign of the end secant and to at most 3 times it. With these
    /// slopes a monotone sample sequence gives a monotone interpolant.
    pub fn pchip_slopes(&self, f: &[f64], out: &mut [f64]) {
        let x = &self.nodes;
        let n = x.len();
        let h = |k: usize| x[k + 1] - x[k];
        let delta = |k: usize| (f[k + 1] - f[k]) / h(k);
        if n == 2 {
            out[0] = delta(0);
            out[1] = delta(0);
            return;
        }
        for (k, slope) in out.iter_mut().enumerate().take(n - 1).skip(1) {
            let (d0, d1) = (delta(k - 1), delta(k));
            *slope = if d0 * d1 <= 0.0 {
                0.0
            } else {
                let w0 = 2.0 * h(k) + h(k - 1);
                let w1 = h(k) + 2.0 * h(k - 1);
                (w0 + w1) / (w0 / d0 + w1 / d1)
            };
        }
        out[0] = end_slope(h(0), h(1), delta(0), delta(1));
        out[n - 1] = end_slope(h(n - 2), h(n - 3), delta(n - 2), delta(n - 3));
    }
}

/// The non-centred three-point end slope of PCHIP, shape-preserving.
fn end_slope(h0: f64, h1: f64, d0: f64, d1: f64) -> f64 {
    let m = ((2.0 * h0 + h1) * d0 - h0 * d1) / (h0 + h1);
    if m * d0 <= 0.0 {
        0.0
    } else if d0 * d1 < 0.0 && m.abs() > 3.0 * d0.abs() {
        3.0 * d0
    } else {
        m
    }
}
