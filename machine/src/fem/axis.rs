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
///
/// The cell search is O(1) on a uniform grid (detected at construction: every width equal
/// to the first to 1e-12 relative, as the FEM grid's 4 A steps), a binary search otherwise;
/// both give the same cell (the uniform guess is corrected against the nodes).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Axis {
    nodes: Vec<f64>,
    /// `1 / (x_j+1 - x_j)` per cell.
    inverse_widths: Vec<f64>,
    /// `1 / width` when the grid is uniform.
    uniform_inverse_width: Option<f64>,
}

impl Axis {
    pub fn new(nodes: &[f64]) -> Self {
        let widths: Vec<f64> = nodes.windows(2).map(|w| w[1] - w[0]).collect();
        let first_width = widths.first().copied().unwrap_or(f64::NAN);
        let uniform = widths
            .iter()
            .all(|&h| (h - first_width).abs() <= 1e-12 * first_width.abs());
        Self {
            nodes: nodes.to_vec(),
            inverse_widths: widths.iter().map(|h| 1.0 / h).collect(),
            uniform_inverse_width: (uniform && first_width > 0.0).then(|| 1.0 / first_width),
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

    /// Number of cells (`len() - 1`).
    pub fn cells(&self) -> usize {
        self.nodes.len() - 1
    }

    /// Lower node of cell `j`, its width and the inverse of its width (`j < cells()`).
    #[inline]
    pub fn cell_origin(&self, j: usize) -> (f64, f64, f64) {
        (
            self.nodes[j],
            self.nodes[j + 1] - self.nodes[j],
            self.inverse_widths[j],
        )
    }

    /// Index of the cell `[x_j, x_j+1]` holding `x` (interior nodes start their right
    /// cell; the last node ends the last cell; below the grid or NaN: 0, above: the last).
    #[inline]
    pub fn cell_index(&self, x: f64) -> usize {
        let last_cell = self.nodes.len() - 2;
        match self.uniform_inverse_width {
            Some(inverse_width) => {
                // Uniform guess (saturating float-to-int cast, NaN gives 0; i32 converts
                // in fewer instructions than usize), then corrected by one node either way
                // against rounding.
                let guess = ((x - self.nodes[0]) * inverse_width) as i32;
                let mut j = usize::try_from(guess.max(0)).unwrap_or(0).min(last_cell);
                if j > 0 && x < self.nodes[j] {
                    j -= 1;
                } else if j < last_cell && x >= self.nodes[j + 1] {
                    j += 1;
                }
                j
            }
            None => self
                .nodes
                .partition_point(|&node| node <= x)
                .saturating_sub(1)
                .min(last_cell),
        }
    }

    /// The cell holding `x` (see [`Axis::cell_index`]) with its local coordinate `t` and
    /// width. `x` must be inside the grid or NaN (NaN gives `t = NaN`). `t` is a true
    /// division, so it is exactly 1 at the last node (bit-exact table values there).
    fn cell(&self, x: f64) -> (usize, f64, f64) {
        let j = self.cell_index(x);
        let (x0, x1) = (self.nodes[j], self.nodes[j + 1]);
        let h = x1 - x0;
        (j, (x - x0) / h, h)
    }

    /// Bilinear weights, clamped: outside the grid the value is that of the nearest edge
    /// node and the derivative is zero (the exact derivative of the clamped interpolant).
    pub fn linear(&self, x: f64) -> Weights {
        let inside = !(x < self.first() || x > self.last());
        let (j, t, _) = self.cell(x.clamp(self.first(), self.last()));
        let d = if inside { self.inverse_widths[j] } else { 0.0 };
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
