//! Two-level space-vector modulation (authors-simulation.md §3.1, switching vectors of eq. 12).

use nalgebra::{Vector2, Vector3};

use crate::limits::{limit_to_hexagon, usable_u_dc_v};
use crate::switching::SwitchState;
use crate::transforms::abc_from_alpha_beta;

/// One of the six 60-degree sectors of the inverter hexagon.
///
/// Sector `k` (1..=6) covers the reference angles `[(k - 1) * 60, k * 60)` degrees, as in
/// the authors' `sector = 1 + floor(mod(angle, 2 pi) / (pi/3))`. Each boundary angle belongs
/// to the sector starting there.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Sector(u8);

impl Sector {
    /// Sector of an alpha-beta vector (any scale).
    ///
    /// Decided from the ordering of the zero-sequence-free phase values (sector 1:
    /// `a > b >= c`, 2: `b >= a > c`, 3: `b > c >= a`, 4: `c >= b > a`, 5: `c > a >= b`,
    /// 6: `a >= c > b`), which is exactly the angle rule above without computing an angle, so
    /// every input gets one well-defined sector. The zero vector and non-finite input give
    /// sector 1.
    pub fn from_alpha_beta(u_alpha_beta: &Vector2<f64>) -> Sector {
        let phases = abc_from_alpha_beta(u_alpha_beta);
        let (a, b, c) = (phases.x, phases.y, phases.z);
        let number = if b >= c && a > b {
            1
        } else if b >= a && a > c {
            2
        } else if c >= a && b > c {
            3
        } else if c >= b && b > a {
            4
        } else if a >= b && c > a {
            5
        } else if a >= c && c > b {
            6
        } else {
            1
        };
        Sector(number)
    }

    /// The sector number, 1..=6.
    pub fn number(self) -> u8 {
        self.0
    }

    /// The adjacent active vectors `(V_p, V_q)` bounding the sector, counter-clockwise
    /// (authors-simulation.md §3.1): 1: 100/110, 2: 110/010, 3: 010/011, 4: 011/001,
    /// 5: 001/101, 6: 101/100.
    pub fn active_vectors(self) -> (SwitchState, SwitchState) {
        const T: bool = true;
        const F: bool = false;
        match self.0 {
            2 => ([T, T, F], [F, T, F]),
            3 => ([F, T, F], [F, T, T]),
            4 => ([F, T, T], [F, F, T]),
            5 => ([F, F, T], [T, F, T]),
            6 => ([T, F, T], [T, F, F]),
            _ => ([T, F, F], [T, T, F]),
        }
    }

    /// Indices of the legs with the (largest, middle, smallest) phase value in this sector.
    fn phase_order(self) -> (usize, usize, usize) {
        match self.0 {
            2 => (1, 0, 2),
            3 => (1, 2, 0),
            4 => (2, 1, 0),
            5 => (2, 0, 1),
            6 => (0, 2, 1),
            _ => (0, 1, 2),
        }
    }
}

/// Dwell ratios (fractions of the PWM period) of one SVM period; dwell times are
/// `t = ratio * T_pwm`. Each lies in `[0, 1]` and they sum to 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DwellRatios {
    /// `r_p`: active vector `V_p` of the sector.
    pub active_p: f64,
    /// `r_q`: active vector `V_q` of the sector.
    pub active_q: f64,
    /// `r_0 = 1 - r_p - r_q`: both zero vectors together (split equally between 000 and 111).
    pub zero: f64,
}

/// Result of [`svm_from_alpha_beta`] for one PWM period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SvmOutput {
    /// Sector of the realised voltage.
    pub sector: Sector,
    /// Dwell ratios of `V_p`, `V_q` and the zero vectors.
    pub ratios: DwellRatios,
    /// Duty cycles of legs a, b, c in `[0, 1]` for the centre-aligned pattern
    /// (see [`crate::segments_from_duty`]).
    pub duty_abc: Vector3<f64>,
    /// Period-average alpha-beta voltage the duties realise (V): the reference inside the
    /// hexagon, its radial limitation onto the hexagon boundary outside, zero for invalid
    /// input. Equals [`crate::alpha_beta_mean_from_duty`]`(duty_abc, u_dc)` up to rounding.
    pub u_alpha_beta_v: Vector2<f64>,
    /// `true` if the reference could not be realised as given: it was outside the hexagon
    /// (then radially limited), non-finite, or `u_dc` was not finite and positive.
    pub limited: bool,
}

impl SvmOutput {
    /// Zero voltage (`r_0 = 1`, all duties 1/2), flagged as limited: the result for invalid
    /// input.
    fn invalid() -> SvmOutput {
        SvmOutput {
            sector: Sector(1),
            ratios: DwellRatios {
                active_p: 0.0,
                active_q: 0.0,
                zero: 1.0,
            },
            duty_abc: Vector3::repeat(0.5),
            u_alpha_beta_v: Vector2::zeros(),
            limited: true,
        }
    }
}

/// Two-level SVM of an alpha-beta voltage reference at DC-link voltage `u_dc_v`
/// (authors-simulation.md §3.1; switching vectors of eq. 12 with kappa = 2/3).
///
/// 1. The reference is limited radially to the inverter hexagon ([`crate::limit_to_hexagon`];
///    the authors' SVM has no overmodulation handling, here the result is always realisable).
/// 2. Sector ([`Sector::from_alpha_beta`]) and dwell ratios of the two adjacent active vectors,
///    equal to the authors' `[r_p; r_q] = T_si T_p(-(sec-1) pi/3) u` with
///    `T_si = 1/(2/3 u_dc) [1 -1/sqrt3; 0 2/sqrt3]`, computed here as differences of the
///    sorted phase values divided by `u_dc` (non-negative by construction); `r_0 = 1 - r_p - r_q`.
/// 3. Duty of leg `x` in the centre-aligned 7-segment pattern
///    (000 t0/4, V_p tp/2, V_q tq/2, 111 t0/2, mirrored): `r_0/2 + r_p s_p[x] + r_q s_q[x]`.
///
/// Invalid input (non-finite reference, `u_dc_v` not finite or not positive) gives zero
/// voltage (all duties 1/2) with `limited = true`. Never panics, never allocates.
pub fn svm_from_alpha_beta(u_alpha_beta_v: &Vector2<f64>, u_dc_v: f64) -> SvmOutput {
    let finite = u_alpha_beta_v.x.is_finite() && u_alpha_beta_v.y.is_finite();
    if !finite || usable_u_dc_v(u_dc_v) == 0.0 {
        return SvmOutput::invalid();
    }
    let (u_realised_v, limited) = limit_to_hexagon(u_alpha_beta_v, u_dc_v);
    let sector = Sector::from_alpha_beta(&u_realised_v);
    let phases_pu = abc_from_alpha_beta(&u_realised_v) / u_dc_v;
    let (max, mid, min) = sector.phase_order();
    let upper = phases_pu[max] - phases_pu[mid];
    let lower = phases_pu[mid] - phases_pu[min];
    // Odd sectors: V_p has one leg high (the largest phase); even sectors: V_p has two.
    let (active_p, active_q) = if sector.number() % 2 == 1 {
        (upper, lower)
    } else {
        (lower, upper)
    };
    let zero = (1.0 - active_p - active_q).max(0.0);
    let (state_p, state_q) = sector.active_vectors();
    let on = |high: bool, ratio: f64| if high { ratio } else { 0.0 };
    let duty = |leg: usize| {
        (0.5 * zero + on(state_p[leg], active_p) + on(state_q[leg], active_q)).clamp(0.0, 1.0)
    };
    SvmOutput {
        sector,
        ratios: DwellRatios {
            active_p,
            active_q,
            zero,
        },
        duty_abc: Vector3::new(duty(0), duty(1), duty(2)),
        u_alpha_beta_v: u_realised_v,
        limited,
    }
}
