//! The valid ranges of configuration values, each defined once: the configuration's checks
//! ([`crate::Config::problems`]) and every consumer that validates values built in code
//! (e.g. the NMPC solver for hand-made settings) test a value against the same constant and
//! report the same reason.

/// The valid range of a real value. Non-finite values are always outside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RealRange {
    /// `0 < value <= max`.
    Positive {
        /// The largest valid value.
        max: f64,
    },
    /// `0 <= value <= max`.
    NonNegative {
        /// The largest valid value.
        max: f64,
    },
    /// `min <= value <= max`.
    Closed {
        /// The smallest valid value.
        min: f64,
        /// The largest valid value.
        max: f64,
    },
}

impl RealRange {
    /// `Ok(value)` inside the range, else why not (e.g. `must be > 0`), the reason the
    /// configuration's messages give after `key = value: `.
    pub fn check(self, value: f64) -> Result<f64, String> {
        if !value.is_finite() {
            return Err("must be a finite number".to_owned());
        }
        match self {
            Self::Positive { .. } if value <= 0.0 => Err("must be > 0".to_owned()),
            Self::NonNegative { .. } if value < 0.0 => Err("must be >= 0".to_owned()),
            Self::Positive { max } | Self::NonNegative { max } if value > max => {
                Err(format!("must be <= {max}"))
            }
            Self::Closed { min, max } if !(min..=max).contains(&value) => {
                Err(format!("must be in [{min}, {max}]"))
            }
            _ => Ok(value),
        }
    }
}

/// The valid range `min..=max` of an integer value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IntRange {
    /// The smallest valid value.
    pub min: u64,
    /// The largest valid value.
    pub max: u64,
}

impl IntRange {
    /// `min..=max`.
    pub const fn new(min: u64, max: u64) -> Self {
        Self { min, max }
    }

    /// `Ok(value)` inside the range, else why not (`must be in MIN..=MAX`).
    pub fn check(self, value: u64) -> Result<u64, String> {
        if (self.min..=self.max).contains(&value) {
            Ok(value)
        } else {
            Err(format!("must be in {}..={}", self.min, self.max))
        }
    }

    /// [`IntRange::check`] for a count (`usize`).
    pub fn check_usize(self, value: usize) -> Result<usize, String> {
        // A usize beyond u64 (not on any supported target) is outside every range.
        let wide = u64::try_from(value).unwrap_or(u64::MAX);
        self.check(wide).map(|_| value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each bound is inclusive or exclusive as its doc says, NaN and infinities are
    /// outside, and the reasons are the configuration's messages.
    #[test]
    fn bounds_and_reasons() {
        let positive = RealRange::Positive { max: 1.0 };
        assert_eq!(positive.check(1.0), Ok(1.0));
        assert_eq!(positive.check(f64::MIN_POSITIVE), Ok(f64::MIN_POSITIVE));
        assert_eq!(positive.check(0.0), Err("must be > 0".to_owned()));
        assert_eq!(
            positive.check(1.0 + f64::EPSILON),
            Err("must be <= 1".to_owned())
        );
        let non_negative = RealRange::NonNegative { max: 1e12 };
        assert_eq!(non_negative.check(0.0), Ok(0.0));
        assert_eq!(non_negative.check(-0.5), Err("must be >= 0".to_owned()));
        assert_eq!(
            non_negative.check(2e12),
            Err("must be <= 1000000000000".to_owned())
        );
        let closed = RealRange::Closed {
            min: -1.0,
            max: 2.0,
        };
        assert_eq!(closed.check(-1.0), Ok(-1.0));
        assert_eq!(closed.check(2.5), Err("must be in [-1, 2]".to_owned()));
        for range in [positive, non_negative, closed] {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                assert_eq!(range.check(bad), Err("must be a finite number".to_owned()));
            }
        }
        let ints = IntRange::new(1, 20);
        assert_eq!(ints.check(1), Ok(1));
        assert_eq!(ints.check_usize(20), Ok(20));
        assert_eq!(ints.check(0), Err("must be in 1..=20".to_owned()));
        assert_eq!(ints.check_usize(21), Err("must be in 1..=20".to_owned()));
    }
}
