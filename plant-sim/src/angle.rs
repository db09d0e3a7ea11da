//! Cheap, exact-to-rounding cos/sin of an electrical angle inside the integrator.
//!
//! Every right-hand-side evaluation needs the rotation `T_p(phi)` of eq. 13 at the stage's
//! electrical angle. Calling `sin_cos` there would cost more than the rest of the model, so
//! [`AngleCache`] keeps `cos`/`sin` of a base angle and rotates it by the small offset to the
//! stage angle with a Taylor polynomial (remainder below 1e-22 for offsets up to
//! [`MAX_OFFSET_RAD`]); it re-bases with `sin_cos` when the offset grows larger.

/// Largest offset from the base angle served by the polynomial, in rad.
pub const MAX_OFFSET_RAD: f64 = 0.1;

/// `(cos x, sin x)` for `|x| <= MAX_OFFSET_RAD` by Taylor polynomials (cos to x^12, sin to
/// x^11; the first omitted terms are below 1e-25 and 2e-23).
fn small_cos_sin(x: f64) -> (f64, f64) {
    let x2 = x * x;
    let cos = 1.0
        - x2 / 2.0
            * (1.0
                - x2 / 12.0
                    * (1.0
                        - x2 / 30.0 * (1.0 - x2 / 56.0 * (1.0 - x2 / 90.0 * (1.0 - x2 / 132.0)))));
    let sin = x
        * (1.0
            - x2 / 6.0
                * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0 * (1.0 - x2 / 110.0)))));
    (cos, sin)
}

/// cos/sin of an angle by rotation of a cached base angle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AngleCache {
    base_rad: f64,
    cos_base: f64,
    sin_base: f64,
}

impl AngleCache {
    /// A cache based at `angle_rad`.
    pub fn new(angle_rad: f64) -> Self {
        let (sin_base, cos_base) = angle_rad.sin_cos();
        Self {
            base_rad: angle_rad,
            cos_base,
            sin_base,
        }
    }

    /// Moves the base to `angle_rad` (one `sin_cos`).
    pub fn rebase(&mut self, angle_rad: f64) {
        *self = Self::new(angle_rad);
    }

    /// `(cos, sin)` of `angle_rad`; re-bases when it is farther than [`MAX_OFFSET_RAD`] from
    /// the base (or not finite).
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
