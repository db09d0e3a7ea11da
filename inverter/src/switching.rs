//! Switch states, their voltages (eq. 12) and the centre-aligned 7-segment pattern.

use nalgebra::{Vector2, Vector3};

use crate::transforms::alpha_beta_from_abc;

/// Switch state of the three legs `[a, b, c]`; `true` = leg on the positive DC rail.
pub type SwitchState = [bool; 3];

/// One constant-state interval of the PWM period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Duration as a fraction of the PWM period, in `[0, 1]` (may be exactly zero).
    pub duration_ratio: f64,
    /// Switch state applied during the segment.
    pub state: SwitchState,
}

/// Alpha-beta voltage of a switch state at DC-link voltage `u_dc_v` (eq. 12, kappa = 2/3):
/// the Clarke transform of the leg-to-negative-rail voltages `s * u_dc`.
///
/// `100` gives `(2/3 u_dc, 0)`; `000` and `111` give zero.
pub fn alpha_beta_from_switch_state(state: SwitchState, u_dc_v: f64) -> Vector2<f64> {
    let level = |on: bool| if on { u_dc_v } else { 0.0 };
    alpha_beta_from_abc(&Vector3::new(
        level(state[0]),
        level(state[1]),
        level(state[2]),
    ))
}

/// Period-average alpha-beta voltage of a duty triple at `u_dc_v`: the Clarke transform of
/// `duty_abc * u_dc` (eq. 12 averaged over the period). This is the average-VSI model.
///
/// Pure arithmetic (no clamping): non-finite inputs propagate.
pub fn alpha_beta_mean_from_duty(duty_abc: &Vector3<f64>, u_dc_v: f64) -> Vector2<f64> {
    alpha_beta_from_abc(&(duty_abc * u_dc_v))
}

/// The 7 segments of the centre-aligned pattern realising `duty_abc`.
///
/// Each leg `x` is high during `duty_x * T` centred in the period, i.e. on
/// `[(1 - duty_x)/2, (1 + duty_x)/2] * T`. Sorting the duties `d_1 >= d_2 >= d_3` gives
///
/// | segment | duration ratio      | state                 |
/// |---------|---------------------|-----------------------|
/// | 1       | `(1 - d_1)/2`       | `000`                 |
/// | 2       | `(d_1 - d_2)/2`     | leg 1 high            |
/// | 3       | `(d_2 - d_3)/2`     | legs 1, 2 high        |
/// | 4       | `d_3`               | `111`                 |
/// | 5, 6, 7 | mirror of 3, 2, 1   |                       |
///
/// For duties from [`crate::svm_from_alpha_beta`] this is the symmetric SVM pattern of
/// authors-simulation.md §3.1 (`000` t0/4, active t/2, active t/2, `111` t0/2, mirrored).
/// Exactly one leg switches at each instant, so in even sectors the two-legs-high vector
/// (`V_p` of that sector) comes second. Legs with equal duties switch together; the
/// corresponding segment has zero duration (its state then follows the leg index order).
///
/// Input handling: each duty is clamped into `[0, 1]`; NaN counts as 0 (leg low the whole
/// period). The durations always sum to 1 (up to rounding) and each lies in `[0, 1]`.
pub fn segments_from_duty(duty_abc: &Vector3<f64>) -> [Segment; 7] {
    let sanitize = |d: f64| if d.is_nan() { 0.0 } else { d.clamp(0.0, 1.0) };
    let d = [
        sanitize(duty_abc.x),
        sanitize(duty_abc.y),
        sanitize(duty_abc.z),
    ];
    // Legs ordered by descending duty (3-element sorting network, ties keep index order).
    let mut order = [0_usize, 1, 2];
    if d[order[0]] < d[order[1]] {
        order.swap(0, 1);
    }
    if d[order[1]] < d[order[2]] {
        order.swap(1, 2);
    }
    if d[order[0]] < d[order[1]] {
        order.swap(0, 1);
    }
    let [first, second, third] = order;
    let (d1, d2, d3) = (d[first], d[second], d[third]);

    let mut one_high = [false; 3];
    one_high[first] = true;
    let mut two_high = one_high;
    two_high[second] = true;

    let edge = Segment {
        duration_ratio: 0.5 * (1.0 - d1),
        state: [false; 3],
    };
    let one = Segment {
        duration_ratio: 0.5 * (d1 - d2),
        state: one_high,
    };
    let two = Segment {
        duration_ratio: 0.5 * (d2 - d3),
        state: two_high,
    };
    let centre = Segment {
        duration_ratio: d3,
        state: [true; 3],
    };
    [edge, one, two, centre, two, one, edge]
}
