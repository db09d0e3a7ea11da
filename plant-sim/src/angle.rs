//! Cheap, exact-to-rounding cos/sin of an electrical angle inside the integrator.
//!
//! Every right-hand-side evaluation needs the rotation `T_p(phi)` of eq. 13 at the stage's
//! electrical angle. Calling `sin_cos` there would cost more than the rest of the model, so
//! [`AngleCache`] keeps `cos`/`sin` of a base angle (set by `sin_cos` once per control
//! period, [`AngleCache::rebase`]) and rotates it by the small offset to another angle with
//! a Taylor polynomial (remainder below 3e-18 for offsets up to [`MAX_OFFSET_RAD`]).
//! Within the period the integration steps chain: each step's start angle is the previous
//! step's rotated by the step's offset ([`AngleCache::begin_step`]), and the stages rotate
//! the vectors already in the rotor frame at the step's start angle
//! ([`AngleCache::rotor_frame_in_step`]); these offsets are a few mrad, served by a
//! polynomial of a third of the degree. The chain adds a rounding error of a few 1e-16 per step
//! (so at most some 1e-14 over the period at the default 25 steps), reset at every rebase.

use nalgebra::Vector2;

/// Largest offset from the base angle served by the polynomial, in rad (a whole 250 us
/// period up to 333 rad/s mechanical on the 3-pole-pair PMSM, for steps as long as the
/// period; the first omitted terms at 0.25 rad are below 5e-20 and 2.4e-18).
pub const MAX_OFFSET_RAD: f64 = 0.25;

/// Largest offset from the step's start angle served by the short polynomial, in rad
/// (at 10 us steps: 0.006 rad electrical is 200 rad/s mechanical on the 3-pole-pair PMSM,
/// 300 rad/s on the 2-pole-pair RSM; farther offsets take the base's polynomial).
pub const MAX_STEP_OFFSET_RAD: f64 = 0.006;

/// `(cos x, sin x)` for `|x| <= MAX_STEP_OFFSET_RAD` (cos to x^4, sin to x^5; the first
/// omitted terms are below 6.5e-17 = 0.3 ulp of 1 and 5.5e-20 = 0.07 ulp of sin x).
#[inline(always)]
fn tiny_cos_sin(x: f64) -> (f64, f64) {
    // [cos, sin / x] by the same Horner steps in two lanes.
    const CS: [[f64; 2]; 2] = [[1.0 / 2.0, 1.0 / 6.0], [1.0 / 12.0, 1.0 / 20.0]];
    let x2 = x * x;
    let step = |p: [f64; 2], k: usize| [1.0 - x2 * CS[k][0] * p[0], 1.0 - x2 * CS[k][1] * p[1]];
    let p = step(step([1.0, 1.0], 1), 0);
    (p[0], x * p[1])
}

/// `(cos x, sin x)` for `|x| <= MAX_OFFSET_RAD` by Taylor polynomials (cos to x^12, sin to
/// x^11; the first omitted terms are below 5e-20 and 2.4e-18 at 0.25 rad).
#[inline]
fn small_cos_sin(x: f64) -> (f64, f64) {
    // Horner factors 1/((2k-1) 2k) and 1/(2k (2k+1)) as constants (multiplications, no
    // divisions in the integrator's inner loop).
    const C: [f64; 6] = [
        1.0 / 2.0,
        1.0 / 12.0,
        1.0 / 30.0,
        1.0 / 56.0,
        1.0 / 90.0,
        1.0 / 132.0,
    ];
    const S: [f64; 5] = [1.0 / 6.0, 1.0 / 20.0, 1.0 / 42.0, 1.0 / 72.0, 1.0 / 110.0];
    let x2 = x * x;
    let cos = 1.0
        - x2 * C[0]
            * (1.0
                - x2 * C[1]
                    * (1.0
                        - x2 * C[2] * (1.0 - x2 * C[3] * (1.0 - x2 * C[4] * (1.0 - x2 * C[5])))));
    let sin = x
        * (1.0
            - x2 * S[0]
                * (1.0 - x2 * S[1] * (1.0 - x2 * S[2] * (1.0 - x2 * S[3] * (1.0 - x2 * S[4])))));
    (cos, sin)
}

/// cos/sin of an angle by rotation of a cached base angle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AngleCache {
    base_rad: f64,
    cos_base: f64,
    sin_base: f64,
    /// Start angle of the current integration step and its cos/sin.
    step_rad: f64,
    cos_step: f64,
    sin_step: f64,
}

impl AngleCache {
    /// A cache based at `angle_rad`.
    pub fn new(angle_rad: f64) -> Self {
        let (sin_base, cos_base) = angle_rad.sin_cos();
        Self {
            base_rad: angle_rad,
            cos_base,
            sin_base,
            step_rad: angle_rad,
            cos_step: cos_base,
            sin_step: sin_base,
        }
    }

    /// Starts an integration step at `angle_rad`: the previous step's start rotated by the
    /// short polynomial when within [`MAX_STEP_OFFSET_RAD`] of it, otherwise
    /// [`AngleCache::cos_sin`]; kept for [`AngleCache::rotor_frame_in_step`].
    #[inline(always)]
    pub fn begin_step(&mut self, angle_rad: f64) {
        let offset = angle_rad - self.step_rad;
        let (cos_step, sin_step) = if offset.abs() <= MAX_STEP_OFFSET_RAD {
            let (c, s) = tiny_cos_sin(offset);
            (
                self.cos_step * c - self.sin_step * s,
                self.sin_step * c + self.cos_step * s,
            )
        } else {
            self.cos_sin_far(angle_rad)
        };
        self.step_rad = angle_rad;
        self.cos_step = cos_step;
        self.sin_step = sin_step;
    }

    /// `v_ab` in the rotor frame at the step's start angle: `T_p(phi_step)^-1 v_ab` (eq. 13).
    #[inline]
    pub fn rotor_frame_at_step(&self, v_ab: &Vector2<f64>) -> Vector2<f64> {
        rotate_back(self.cos_step, self.sin_step, v_ab)
    }

    /// `v_ab` in the rotor frame at `angle_rad`, `T_p(angle)^-1 v_ab` (eq. 13), from
    /// `v_dq_step` = the same vector at the step's start angle
    /// ([`AngleCache::rotor_frame_at_step`]) rotated back by the offset with the short
    /// polynomial (exactly `v_dq_step` at the start angle), or by [`AngleCache::cos_sin`]
    /// when farther than [`MAX_STEP_OFFSET_RAD`] from it.
    #[inline(always)]
    pub fn rotor_frame_in_step(
        &mut self,
        angle_rad: f64,
        v_ab: &Vector2<f64>,
        v_dq_step: &Vector2<f64>,
    ) -> Vector2<f64> {
        let offset = angle_rad - self.step_rad;
        if offset.abs() <= MAX_STEP_OFFSET_RAD {
            let (c, s) = tiny_cos_sin(offset);
            rotate_back(c, s, v_dq_step)
        } else {
            let (c, s) = self.cos_sin_far(angle_rad);
            rotate_back(c, s, v_ab)
        }
    }

    /// [`AngleCache::cos_sin`] for an angle far from the step's start (rare: out of line).
    #[cold]
    #[inline(never)]
    fn cos_sin_far(&mut self, angle_rad: f64) -> (f64, f64) {
        self.cos_sin(angle_rad)
    }

    /// Moves the base to `angle_rad` (one `sin_cos`).
    pub fn rebase(&mut self, angle_rad: f64) {
        *self = Self::new(angle_rad);
    }

    /// `(cos, sin)` of `angle_rad`; moves the base there when it is farther than
    /// [`MAX_OFFSET_RAD`] from the base (or not finite). The current step's start angle
    /// and its cos/sin stay as they are (a stage of a long step may land here; the later
    /// stages of the step still rotate from the step's start).
    #[inline]
    pub fn cos_sin(&mut self, angle_rad: f64) -> (f64, f64) {
        let offset = angle_rad - self.base_rad;
        if offset.abs() <= MAX_OFFSET_RAD {
            let (c, s) = small_cos_sin(offset);
            (
                self.cos_base * c - self.sin_base * s,
                self.sin_base * c + self.cos_base * s,
            )
        } else {
            let (sin_base, cos_base) = angle_rad.sin_cos();
            self.base_rad = angle_rad;
            self.cos_base = cos_base;
            self.sin_base = sin_base;
            (cos_base, sin_base)
        }
    }

    /// `(cos, sin)` of `angle_rad` by `sin_cos`, without touching the cache: the base's
    /// values (bit for bit the same) when it is the base angle.
    pub fn cos_sin_exact(&self, angle_rad: f64) -> (f64, f64) {
        if angle_rad == self.base_rad {
            (self.cos_base, self.sin_base)
        } else {
            let (sin, cos) = angle_rad.sin_cos();
            (cos, sin)
        }
    }
}

/// `T_p(phi)^-1 v = [c v_1 + s v_2, c v_2 - s v_1]` for `(c, s) = (cos phi, sin phi)`.
#[inline(always)]
fn rotate_back(cos: f64, sin: f64, v: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(cos * v.x + sin * v.y, cos * v.y - sin * v.x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_sin_cos_to_rounding() {
        let mut cache = AngleCache::new(1.234);
        let mut worst: f64 = 0.0;
        for k in 0..20_000 {
            // Offsets sweep [-0.25, 0.25] and beyond (forcing re-bases), angles up to ~60 rad.
            let angle = 1.234 + 0.003 * f64::from(k) * (1.0 + 0.5 * (f64::from(k) * 0.1).sin());
            let (c, s) = cache.cos_sin(angle);
            let (s_ref, c_ref) = angle.sin_cos();
            worst = worst.max((c - c_ref).abs()).max((s - s_ref).abs());
        }
        assert!(worst < 2e-15, "worst deviation {worst}");
    }

    /// The rotor-frame vector at the stage angle against `sin_cos` of that angle.
    fn stage_error(cache: &mut AngleCache, angle: f64, v_ab: &Vector2<f64>) -> f64 {
        let v_dq_step = cache.rotor_frame_at_step(v_ab);
        let v_dq = cache.rotor_frame_in_step(angle, v_ab, &v_dq_step);
        let (sin, cos) = angle.sin_cos();
        (v_dq - rotate_back(cos, sin, v_ab)).amax()
    }

    #[test]
    fn chained_steps_match_sin_cos_to_rounding() {
        // A unit vector (the errors are relative to its length).
        let v_ab = Vector2::new(0.6, -0.8);
        let mut worst_period: f64 = 0.0;
        let mut worst_fine: f64 = 0.0;
        // 25 steps of 4.7 mrad per period (157 rad/s, 3 pole pairs, 10 us), re-based every
        // period, stage offsets up to a step, every 7th stage beyond the short polynomial.
        let mut cache = AngleCache::new(0.4);
        for period in 0..80 {
            let period_start = 0.4 + 0.1175 * f64::from(period);
            cache.rebase(period_start);
            for k in 0..25u32 {
                let start = period_start + 0.0047 * f64::from(k);
                cache.begin_step(start);
                for (m, offset) in [0.0, 0.00235, 0.003525, 0.0047, -0.001]
                    .into_iter()
                    .enumerate()
                {
                    let offset = if (k as usize * 5 + m).is_multiple_of(7) {
                        0.05
                    } else {
                        offset
                    };
                    worst_period = worst_period.max(stage_error(&mut cache, start + offset, &v_ab));
                }
            }
        }
        // 2500 steps of 0.047 mrad (a step of 0.1 us) without a rebase: the chain's
        // rounding grows with the number of steps, about 1e-16 per step (random walk:
        // far less).
        let mut cache = AngleCache::new(-2.0);
        for k in 0..2500 {
            let start = -2.0 + 0.000047 * f64::from(k);
            cache.begin_step(start);
            worst_fine = worst_fine.max(stage_error(&mut cache, start + 0.00002, &v_ab));
        }
        println!("largest error: {worst_period:e} (25-step periods), {worst_fine:e} (2500 steps)");
        // Per step at most ~2 ulp of the rotation (4.4e-16) accumulate over 25 steps.
        assert!(
            worst_period < 25.0 * 4.4e-16,
            "worst deviation {worst_period}"
        );
        assert!(
            worst_fine < 2500.0 * 4.4e-16,
            "worst deviation {worst_fine}"
        );
        for x in [-MAX_STEP_OFFSET_RAD, 0.0043, MAX_STEP_OFFSET_RAD] {
            let (c, s) = tiny_cos_sin(x);
            assert!(
                (c - x.cos()).abs() < 2e-16 && (s - x.sin()).abs() < 2e-16,
                "x = {x}"
            );
        }
    }

    /// A long step (one step per 250 us period at 180 rad/s on 3 pole pairs: stage offsets
    /// up to 0.135 rad) whose stage lands beyond [`MAX_OFFSET_RAD`] from the base: the base
    /// moves, the step's start stays, and the later stages of the step are still exact.
    #[test]
    fn a_stage_beyond_the_base_range_keeps_the_step_frame() {
        let v_ab = Vector2::new(0.6, -0.8);
        let mut cache = AngleCache::new(0.2);
        // A step starting 0.2 rad from the base; the inverter's vector in its frame is
        // formed once, at the start, as in the model.
        cache.begin_step(0.4);
        let v_dq_step = cache.rotor_frame_at_step(&v_ab);
        let mut worst: f64 = 0.0;
        // The third stage is 0.33 rad from the base (the base moves); the next ones are
        // near it (and near the start again).
        for offset in [0.0, 0.03, 0.13, 0.133, 0.06, 0.0, 0.004] {
            let angle = 0.4 + offset;
            let v_dq = cache.rotor_frame_in_step(angle, &v_ab, &v_dq_step);
            let (sin, cos) = angle.sin_cos();
            worst = worst.max((v_dq - rotate_back(cos, sin, &v_ab)).amax());
        }
        assert!(worst < 4.4e-16, "worst deviation {worst}");
    }

    #[test]
    fn exact_cos_sin_is_sin_cos_and_leaves_the_cache() {
        let mut cache = AngleCache::new(1.0);
        cache.begin_step(1.003);
        let before = cache;
        for angle in [1.0, 1.003, -7.5] {
            let (sin, cos) = f64::sin_cos(angle);
            assert_eq!(cache.cos_sin_exact(angle), (cos, sin));
        }
        assert_eq!(cache, before);
    }

    #[test]
    fn polynomial_is_exact_at_the_offset_limit() {
        for x in [-MAX_OFFSET_RAD, -0.05, 1e-9, 0.07, MAX_OFFSET_RAD] {
            let (c, s) = small_cos_sin(x);
            assert!(
                (c - x.cos()).abs() < 2e-16 && (s - x.sin()).abs() < 2e-16,
                "x = {x}"
            );
        }
    }
}
