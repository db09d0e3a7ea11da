//! The Tustin first-order low-pass filter of the load machine's control (authors-simulation.md
//! §3.6, blocks LPF1-LPF4): bilinear discretisation of `1 / (1 + s T_F)` with one extra
//! sample of output delay and an output saturation. A time constant of 0 means no filter:
//! the output is the (saturated) input, without delay.

/// `w_k = (u_k + u_{k-1} - (1 - 2 T_F/T_s) w_{k-1}) / (1 + 2 T_F/T_s)`, `y_k = sat(w_{k-1})`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TustinLpf {
    /// `2 T_F / T_s`.
    ratio: f64,
    /// Symmetric output limit (`f64::INFINITY` for none).
    limit: f64,
    u_prev: f64,
    w_prev: f64,
}

impl TustinLpf {
    /// A filter with time constant `time_constant_s` sampled every `sample_time_s`, output
    /// limited to `[-limit, limit]`, at rest at zero.
    pub fn new(time_constant_s: f64, sample_time_s: f64, limit: f64) -> Self {
        Self {
            ratio: 2.0 * time_constant_s / sample_time_s,
            limit,
            u_prev: 0.0,
            w_prev: 0.0,
        }
    }

    /// Puts the filter in the steady state of a constant input `value`.
    pub fn reset(&mut self, value: f64) {
        self.u_prev = value;
        self.w_prev = value;
    }

    /// One sample: feeds `u` and returns the delayed, saturated output `sat(w_{k-1})`
    /// (`sat(u)` when the time constant is 0).
    pub fn update(&mut self, u: f64) -> f64 {
        if self.ratio == 0.0 {
            return u.clamp(-self.limit, self.limit);
        }
        let y = self.w_prev.clamp(-self.limit, self.limit);
        let w = (u + self.u_prev - (1.0 - self.ratio) * self.w_prev) / (1.0 + self.ratio);
        self.u_prev = u;
        self.w_prev = w;
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The step response matches the bilinear discretisation of 1/(1 + s T_F): the Tustin
    /// pole is (2 T_F/T_s - 1)/(2 T_F/T_s + 1), the output is one sample late, and the
    /// filter converges to the input.
    #[test]
    fn step_response_is_the_delayed_tustin_response() {
        let (t_f, t_s) = (0.005, 0.00025);
        let mut lpf = TustinLpf::new(t_f, t_s, f64::INFINITY);
        let a = 2.0 * t_f / t_s;
        let pole = (a - 1.0) / (a + 1.0);
        // Closed form of the recursion for a unit step: w_k = 1 - c pole^k, w_0 = 1/(1+a).
        let c = 1.0 - 1.0 / (1.0 + a);
        assert_eq!(lpf.update(1.0), 0.0, "one-sample output delay");
        for k in 0..2000 {
            let y = lpf.update(1.0);
            let expected = 1.0 - c * pole.powi(k);
            assert!((y - expected).abs() < 1e-12, "k = {k}: {y} vs {expected}");
        }
    }

    #[test]
    fn reset_is_a_steady_state_and_limit_saturates() {
        let mut lpf = TustinLpf::new(0.0025, 0.00025, 350.0);
        lpf.reset(471.0);
        for _ in 0..10 {
            assert_eq!(lpf.update(471.0), 350.0);
        }
        lpf.reset(100.0);
        assert_eq!(lpf.update(100.0), 100.0);
        let mut none = TustinLpf::new(0.0, 0.00025, 350.0);
        assert_eq!(none.update(3.0), 3.0);
        assert_eq!(none.update(-400.0), -350.0);
    }
}
