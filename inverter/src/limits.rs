//! Voltage limits: the SVM disk, the rotating inverter hexagon (alpha-beta) and the paper's
//! dq-fixed safety hexagon (authors-simulation.md §4.4).
//!
//! DC-link handling, common to every function here: a `u_dc_v` that is not finite or not
//! positive is treated as 0 V, so every set collapses to the origin (only the zero vector is
//! feasible). A non-finite voltage vector is never inside any set; projections map it to zero
//! and flag it.

use nalgebra::{SMatrix, SVector, Vector2};

use crate::transforms::abc_from_alpha_beta;

/// sqrt(3).
const SQRT_3: f64 = 1.732_050_807_568_877_2;

/// The DC-link voltage actually used: `u_dc_v` if finite and positive, else 0.
pub(crate) fn usable_u_dc_v(u_dc_v: f64) -> f64 {
    if u_dc_v.is_finite() && u_dc_v > 0.0 {
        u_dc_v
    } else {
        0.0
    }
}

/// Radius of the largest disk SVM realises in every direction: `u_dc / sqrt(3)`
/// (paper, text after eq. 12; the circle inscribed in the inverter hexagon).
pub fn disk_radius_v(u_dc_v: f64) -> f64 {
    usable_u_dc_v(u_dc_v) / SQRT_3
}

/// `v / max(|v_x|, |v_y|)` and that maximum, for a finite non-zero `v` (avoids overflow in
/// norms and phase sums for huge finite inputs).
fn normalized(v: &Vector2<f64>) -> (Vector2<f64>, f64) {
    let scale = v.x.abs().max(v.y.abs());
    (v / scale, scale)
}

/// Radial projection onto the disk of radius [`disk_radius_v`]`(u_dc_v)`.
///
/// Works in any frame (alpha-beta or dq, the disk is rotation invariant). Returns the
/// projected vector and whether the input was outside. Inside (boundary included) the input
/// is returned unchanged; outside it is scaled towards the origin onto the circle, keeping
/// its angle. A non-finite input gives `(0, true)`.
pub fn project_onto_disk(u_v: &Vector2<f64>, u_dc_v: f64) -> (Vector2<f64>, bool) {
    if !(u_v.x.is_finite() && u_v.y.is_finite()) {
        return (Vector2::zeros(), true);
    }
    let radius_v = disk_radius_v(u_dc_v);
    if u_v.x.hypot(u_v.y) <= radius_v {
        return (*u_v, false);
    }
    let (unit, _) = normalized(u_v);
    (unit * (radius_v / unit.x.hypot(unit.y)), true)
}

/// Spread `max - min` of the zero-sequence-free phase values of `u_alpha_beta`: the largest
/// line-to-line voltage. The inverter hexagon is `spread <= u_dc`.
fn phase_spread(u_alpha_beta: &Vector2<f64>) -> f64 {
    let abc = abc_from_alpha_beta(u_alpha_beta);
    abc.max() - abc.min()
}

/// Radial limitation to the inverter hexagon in alpha-beta (vertices `2/3 u_dc` at angles
/// `k * 60 deg`, vertex `100` on the alpha axis; eq. 12), as used by
/// [`crate::svm_from_alpha_beta`].
///
/// The hexagon is the set where the largest line-to-line voltage of the reference does not
/// exceed `u_dc`. Inside (boundary included) the reference is returned unchanged with
/// `false`; outside it is scaled towards the origin onto the hexagon boundary, keeping its
/// angle, with `true`. A non-finite reference gives `(0, true)`.
pub fn limit_to_hexagon(u_alpha_beta_v: &Vector2<f64>, u_dc_v: f64) -> (Vector2<f64>, bool) {
    if !(u_alpha_beta_v.x.is_finite() && u_alpha_beta_v.y.is_finite()) {
        return (Vector2::zeros(), true);
    }
    if u_alpha_beta_v.x == 0.0 && u_alpha_beta_v.y == 0.0 {
        return (*u_alpha_beta_v, false);
    }
    let u_dc_v = usable_u_dc_v(u_dc_v);
    let (unit, scale) = normalized(u_alpha_beta_v);
    let unit_spread = phase_spread(&unit);
    if unit_spread * scale <= u_dc_v {
        (*u_alpha_beta_v, false)
    } else {
        (unit * (u_dc_v / unit_spread), true)
    }
}

/// Whether `u_alpha_beta_v` lies in the inverter hexagon (boundary included); `false` for
/// non-finite input. Same set as [`limit_to_hexagon`].
pub fn is_in_hexagon(u_alpha_beta_v: &Vector2<f64>, u_dc_v: f64) -> bool {
    !limit_to_hexagon(u_alpha_beta_v, u_dc_v).1
}

/// The paper's dq-fixed safety hexagon (authors-simulation.md §4.4, `FORMULATION = 3`) as six
/// half-planes `C u_dq <= c`, with `rho = u_dc / sqrt(3)`:
///
/// | row | `C` row         | `c`      | facet normal angle |
/// |-----|-----------------|----------|--------------------|
/// | 0   | `[ sqrt3,  1]`  | `2 rho`  | 30 deg             |
/// | 1   | `[ 0,      1]`  | `rho`    | 90 deg             |
/// | 2   | `[-sqrt3,  1]`  | `2 rho`  | 150 deg            |
/// | 3   | `[-sqrt3, -1]`  | `2 rho`  | 210 deg            |
/// | 4   | `[ 0,     -1]`  | `rho`    | 270 deg            |
/// | 5   | `[ sqrt3, -1]`  | `2 rho`  | 330 deg            |
///
/// i.e. `|u_q| <= rho` and `|sqrt(3) u_d +- u_q| <= 2 rho`. Every facet is at distance `rho`
/// from the origin, so the hexagon circumscribes the disk of [`disk_radius_v`]; its vertices
/// are [`safety_hexagon_vertices_dq`]. Usable directly as QP inequality rows
/// (`u = (u_d, u_q)` in volts).
pub fn safety_hexagon_dq(u_dc_v: f64) -> (SMatrix<f64, 6, 2>, SVector<f64, 6>) {
    let rho = disk_radius_v(u_dc_v);
    #[rustfmt::skip]
    let c_matrix = SMatrix::<f64, 6, 2>::new(
        SQRT_3, 1.0,
        0.0, 1.0,
        -SQRT_3, 1.0,
        -SQRT_3, -1.0,
        0.0, -1.0,
        SQRT_3, -1.0,
    );
    let offsets = SVector::<f64, 6>::new(2.0 * rho, rho, 2.0 * rho, 2.0 * rho, rho, 2.0 * rho);
    (c_matrix, offsets)
}

/// Vertices of [`safety_hexagon_dq`], counter-clockwise from the positive d axis:
/// `(2 rho/sqrt3, 0)`, `(rho/sqrt3, rho)`, `(-rho/sqrt3, rho)`, `(-2 rho/sqrt3, 0)`,
/// `(-rho/sqrt3, -rho)`, `(rho/sqrt3, -rho)`. Vertex `k` lies on facets (rows) `k - 1` and `k`
/// (mod 6).
pub fn safety_hexagon_vertices_dq(u_dc_v: f64) -> [Vector2<f64>; 6] {
    let rho = disk_radius_v(u_dc_v);
    let half_width = rho / SQRT_3;
    [
        Vector2::new(2.0 * half_width, 0.0),
        Vector2::new(half_width, rho),
        Vector2::new(-half_width, rho),
        Vector2::new(-2.0 * half_width, 0.0),
        Vector2::new(-half_width, -rho),
        Vector2::new(half_width, -rho),
    ]
}

/// Whether `u_dq_v` satisfies all six rows of [`safety_hexagon_dq`] exactly
/// (`C u <= c`, boundary included); `false` for non-finite input.
pub fn is_in_safety_hexagon_dq(u_dq_v: &Vector2<f64>, u_dc_v: f64) -> bool {
    let (c_matrix, offsets) = safety_hexagon_dq(u_dc_v);
    (c_matrix * u_dq_v)
        .iter()
        .zip(offsets.iter())
        .all(|(lhs, rhs)| lhs <= rhs)
}
