//! Cheap, exact-to-rounding cos/sin of an electrical angle inside the integrator.
//!
//! Every right-hand-side evaluation needs the rotation `T_p(phi)` of eq. 13 at the stage's
//! electrical angle. Calling `sin_cos` there would cost more than the rest of the model, so
//! [`AngleCache`] keeps `cos`/`sin` of a base angle and rotates it by the small offset to the
//! stage angle with a Taylor polynomial (remainder below 1e-22 for offsets up to
//! [`MAX_OFFSET_RAD`]); it re-bases with `sin_cos` when the offset grows larger. Within one
//! integration step the stages rotate the step's start angle instead
//! ([`AngleCache::begin_step`], [`AngleCache::cos_sin_in_step`]): their offsets are a few
//! mrad, served by a polynomial of half the degree.

/// Largest offset from the base angle served by the polynomial, in rad.
pub const MAX_OFFSET_RAD: f64 = 0.1;

/// Largest offset from the step's start angle served by the short polynomial, in rad
/// (at 10 us steps: 0.02 rad electrical is 670 rad/s mechanical on the 3-pole-pair PMSM).
pub const MAX_STEP_OFFSET_RAD: f64 = 0.02;

/// `(cos x, sin x)` for `|x| <= MAX_STEP_OFFSET_RAD` (cos to x^6, sin to x^7; the first
/// omitted terms are below 7e-19 and 2e-21).
#[inline]
fn tiny_cos_sin(x: f64) -> (f64, f64) {
    const C: [f64; 3] = [1.0 / 2.0, 1.0 / 12.0, 1.0 / 30.0];
    const S: [f64; 3] = [1.0 / 6.0, 1.0 / 20.0, 1.0 / 42.0];
    let x2 = x * x;
    let cos = 1.0 - x2 * C[0] * (1.0 - x2 * C[1] * (1.0 - x2 * C[2]));
    let sin = x * (1.0 - x2 * S[0] * (1.0 - x2 * S[1] * (1.0 - x2 * S[2])));
    (cos, sin)
}

/// `(cos x, sin x)` for `|x| <= MAX_OFFSET_RAD` by Taylor polynomials (cos to x^12, sin to
/// x^11; the first omitted terms are below 1e-25 and 2e-23).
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

    /// Starts an integration step at `angle_rad`: its cos/sin by [`AngleCache::cos_sin`],
    /// kept for [`AngleCache::cos_sin_in_step`].
    pub fn begin_step(&mut self, angle_rad: f64) {
        let (cos_step, sin_step) = self.cos_sin(angle_rad);
        self.step_rad = angle_rad;
        self.cos_step = cos_step;
        self.sin_step = sin_step;
    }

    /// `(cos, sin)` of `angle_rad` by rotating the step's start angle with the short
    /// polynomial (exactly the start's values at the start angle), or by
    /// [`AngleCache::cos_sin`] when farther than [`MAX_STEP_OFFSET_RAD`] from it.
    #[inline]
    pub fn cos_sin_in_step(&mut self, angle_rad: f64) -> (f64, f64) {
        let offset = angle_rad - self.step_rad;
        if offset.abs() <= MAX_STEP_OFFSET_RAD {
            let (c, s) = tiny_cos_sin(offset);
            (
                self.cos_step * c - self.sin_step * s,
                self.sin_step * c + self.cos_step * s,
            )
        } else {
            self.cos_sin(angle_rad)
        }
    }

    /// Moves the base to `angle_rad` (one `sin_cos`).
    pub fn rebase(&mut self, angle_rad: f64) {
        *self = Self::new(angle_rad);
    }

    /// `(cos, sin)` of `angle_rad`; re-bases when it is farther than [`MAX_OFFSET_RAD`] from
    /// the base (or not finite).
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
            self.rebase(angle_rad);
            (self.cos_base, self.sin_base)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_sin_cos_to_rounding() {
        let mut cache = AngleCache::new(1.234);
        let mut worst: f64 = 0.0;
        for k in 0..20_000 {
            // Offsets sweep [-0.1, 0.1] and beyond (forcing re-bases), angles up to ~60 rad.
            let angle = 1.234 + 0.003 * f64::from(k) * (1.0 + 0.5 * (f64::from(k) * 0.1).sin());
            let (c, s) = cache.cos_sin(angle);
            let (s_ref, c_ref) = angle.sin_cos();
            worst = worst.max((c - c_ref).abs()).max((s - s_ref).abs());
        }
        assert!(worst < 2e-15, "worst deviation {worst}");
    }

    #[test]
    fn step_rotation_matches_sin_cos_to_rounding() {
        let mut cache = AngleCache::new(0.4);
        let mut worst: f64 = 0.0;
        for k in 0..2_000 {
            // Steps of 4.7 mrad (157 rad/s, 3 pole pairs, 10 us) with stage offsets up to a
            // step, and every 100th a stage beyond the short polynomial's range.
            let start = 0.4 + 0.0047 * f64::from(k);
            cache.begin_step(start);
            for offset in [
                0.0,
                0.00235,
                0.0047,
                if k % 100 == 0 { 0.05 } else { -0.001 },
            ] {
                let angle = start + offset;
                let (c, s) = cache.cos_sin_in_step(angle);
                let (s_ref, c_ref) = angle.sin_cos();
                worst = worst.max((c - c_ref).abs()).max((s - s_ref).abs());
            }
        }
        assert!(worst < 3e-15, "worst deviation {worst}");
        for x in [-MAX_STEP_OFFSET_RAD, 0.013, MAX_STEP_OFFSET_RAD] {
            let (c, s) = tiny_cos_sin(x);
            assert!(
                (c - x.cos()).abs() < 2e-16 && (s - x.sin()).abs() < 2e-16,
                "x = {x}"
            );
        }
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
