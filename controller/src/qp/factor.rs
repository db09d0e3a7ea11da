//! Dense kernels of the active-set solver on column-major `n x n` slices: the Cholesky
//! factorisation `H = L L'`, `J0 = L^-T`, triangular solves with the working-set factor `R`,
//! and the Givens rotations that update `J = L^-T Q` and `R`.
//!
//! The caller guarantees the slice lengths (`n * n` and `n`); all loops are bounded by them.

use super::QpError;

/// Index of entry `(row, col)` of a column-major matrix with `n` rows.
#[inline(always)]
pub(super) fn at(n: usize, row: usize, col: usize) -> usize {
    row + col * n
}

/// Cholesky factorisation of the symmetric `h` (lower triangle read) into the lower
/// triangular `l`, then `j0 = L^-T` (upper triangular).
pub(super) fn cholesky_inverse_transpose(
    n: usize,
    h: &[f64],
    l: &mut [f64],
    j0: &mut [f64],
) -> Result<(), QpError> {
    l.fill(0.0);
    for col in 0..n {
        let mut diag = h[at(n, col, col)];
        for k in 0..col {
            diag -= l[at(n, col, k)] * l[at(n, col, k)];
        }
        if !(diag.is_finite() && diag > 0.0) {
            return Err(QpError::NotPositiveDefinite {
                pivot: col,
                value: diag,
            });
        }
        let l_cc = diag.sqrt();
        l[at(n, col, col)] = l_cc;
        for row in col + 1..n {
            let mut v = h[at(n, row, col)];
            for k in 0..col {
                v -= l[at(n, row, k)] * l[at(n, col, k)];
            }
            if !v.is_finite() {
                return Err(QpError::NotPositiveDefinite {
                    pivot: col,
                    value: v,
                });
            }
            l[at(n, row, col)] = v / l_cc;
        }
    }
    // Column k of L^-1 by forward substitution on e_k, stored transposed: J0 = (L^-1)'.
    j0.fill(0.0);
    for k in 0..n {
        for row in k..n {
            let mut v = if row == k { 1.0 } else { 0.0 };
            for c in k..row {
                v -= l[at(n, row, c)] * j0[at(n, k, c)];
            }
            j0[at(n, k, row)] = v / l[at(n, row, row)];
        }
    }
    Ok(())
}

/// `out = M' v` for the `n x n` column-major `m`.
pub(super) fn mat_t_vec(n: usize, m: &[f64], v: &[f64], out: &mut [f64]) {
    for (col, o) in out.iter_mut().enumerate().take(n) {
        let column = &m[col * n..col * n + n];
        *o = column.iter().zip(v).map(|(a, b)| a * b).sum();
    }
}

/// Solves `R w = rhs` for the leading `q x q` upper-triangular block of `r` (back
/// substitution); `w` and `rhs` have length >= `q`.
pub(super) fn solve_upper(n: usize, q: usize, r: &[f64], rhs: &[f64], w: &mut [f64]) {
    for i in (0..q).rev() {
        let mut v = rhs[i];
        for k in i + 1..q {
            v -= r[at(n, i, k)] * w[k];
        }
        w[i] = v / r[at(n, i, i)];
    }
}

/// Solves `R' w = rhs` for the leading `q x q` upper-triangular block of `r` (forward
/// substitution).
pub(super) fn solve_upper_transpose(n: usize, q: usize, r: &[f64], rhs: &[f64], w: &mut [f64]) {
    for i in 0..q {
        let mut v = rhs[i];
        for k in 0..i {
            v -= r[at(n, k, i)] * w[k];
        }
        w[i] = v / r[at(n, i, i)];
    }
}

/// The Givens rotation `(c, s)` with `[c s; -s c] [a; b] = [hypot(a, b); 0]`.
#[inline]
fn givens(a: f64, b: f64) -> (f64, f64, f64) {
    let h = a.hypot(b);
    if h == 0.0 {
        (1.0, 0.0, 0.0)
    } else {
        (a / h, b / h, h)
    }
}

/// Replaces columns `c1`, `c2` of the `n x n` column-major `j` by `c j1 + s j2` and
/// `-s j1 + c j2`.
#[inline]
fn rotate_columns(n: usize, j: &mut [f64], c1: usize, c2: usize, c: f64, s: f64) {
    for row in 0..n {
        let a = j[at(n, row, c1)];
        let b = j[at(n, row, c2)];
        j[at(n, row, c1)] = c * a + s * b;
        j[at(n, row, c2)] = -s * a + c * b;
    }
}

/// Adds a constraint whose `d = J' n_p` is given: rotates `d[q..n]` onto `d[q]` (applying
/// the rotations to the columns of `j`) and writes `d[0..=q]` as column `q` of `r`.
/// Requires `q < n`.
pub(super) fn add_column(n: usize, q: usize, d: &mut [f64], j: &mut [f64], r: &mut [f64]) {
    for i in (q + 1..n).rev() {
        let (c, s, h) = givens(d[i - 1], d[i]);
        if s != 0.0 {
            d[i - 1] = h;
            d[i] = 0.0;
            rotate_columns(n, j, i - 1, i, c, s);
        }
    }
    for i in 0..=q {
        r[at(n, i, q)] = d[i];
    }
    for i in q + 1..n {
        r[at(n, i, q)] = 0.0;
    }
}

/// Removes column `k` of the `q`-column working-set factor `r` and restores its upper
/// triangular form by Givens rotations on rows `(i, i+1)`, applied to columns `(i, i+1)` of
/// `j` as well. Requires `k < q <= n`.
pub(super) fn drop_column(n: usize, q: usize, k: usize, j: &mut [f64], r: &mut [f64]) {
    for col in k..q - 1 {
        for row in 0..n {
            r[at(n, row, col)] = r[at(n, row, col + 1)];
        }
    }
    for row in 0..n {
        r[at(n, row, q - 1)] = 0.0;
    }
    // Columns k..q-2 now have one sub-diagonal entry each.
    for i in k..q - 1 {
        let (c, s, h) = givens(r[at(n, i, i)], r[at(n, i + 1, i)]);
        if s == 0.0 {
            continue;
        }
        r[at(n, i, i)] = h;
        r[at(n, i + 1, i)] = 0.0;
        for col in i + 1..q - 1 {
            let a = r[at(n, i, col)];
            let b = r[at(n, i + 1, col)];
            r[at(n, i, col)] = c * a + s * b;
            r[at(n, i + 1, col)] = -s * a + c * b;
        }
        rotate_columns(n, j, i, i + 1, c, s);
    }
}
