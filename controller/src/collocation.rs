//! One Gauss-Legendre collocation step of order 2 (one stage, the implicit midpoint rule)
//! of the flux DAE (eq. 3; eq. 17 with the disturbance v held constant):
//!
//! ```text
//! d psi/dt = u - R_s i - omega J psi + v,      0 = psi - Psi(i),      J = [0 -1; 1 0]
//! ```
//!
//! over a step `h`, with `u`, `v` and the electrical speed `omega` constant over the step.
//!
//! # Collocation equations
//!
//! The stage (at `t + h/2`) has the flux derivative `k` and the algebraic current `z`:
//!
//! ```text
//! G1(k, z) = k - (u - R_s z - omega J (psi_0 + h/2 k) + v) = 0
//! G2(k, z) = psi_0 + h/2 k - Psi(z)                       = 0
//! psi_next = psi_0 + h k
//! ```
//!
//! `G2` is linear in `k`, so `k = (2/h) (Psi(z) - psi_0)` is eliminated exactly (the Schur
//! complement of the 4x4 collocation Jacobian `[I + h/2 omega J, R_s I; h/2 I, -L(z)]` with
//! respect to its `h/2 I` block). What remains is a 2x2 system in the stage current alone,
//! scaled by `h/2` so that its residual is a flux in Wb:
//!
//! ```text
//! r(z) = (I + h/2 omega J) Psi(z) + h/2 R_s z - psi_0 - h/2 (u + v) = 0
//! M(z) = dr/dz = (I + h/2 omega J) L(z) + h/2 R_s I,      L = dPsi/di
//! psi_next = 2 Psi(z) - psi_0
//! ```
//!
//! # Uniqueness of the root, and the Newton guards
//!
//! Written in the stage flux `p = Psi(z)`, the collocation equation reads
//! `p = T(p) := (I + h/2 omega J)^-1 (c - h/2 R_s Psi^-1(p))`. If `Psi` is injective with
//! `|L(i)^-1| <= lambda` on the current box, `T` is a contraction whenever
//! `h/2 R_s lambda < 1` (`|(I + h/2 omega J)^-1| = (1 + (h omega/2)^2)^-1/2 <= 1`), so the
//! root is unique (Banach), and `M = (I + h/2 omega J) L + h/2 R_s I` is non-singular.
//! For the fitted grey-box model (eqs. 4-8, `config/greybox_fit.toml`): `L_dd, L_qq > 0`
//! everywhere (sign conditions of the fit) and `det L > 0` on the default box
//! `|i_d|, |i_q| <= 400 A`, so `L` is a P-matrix there and `Psi` is injective on it
//! (Gale-Nikaido); `lambda` = 2.2e3 A/Wb, so with `R_s = 0.4` the root is unique for every
//! step `h < 2.28 ms`, which covers `T_s` = 250 us and the NMPC's 1.6 ms intervals. The
//! test `greybox_fit_gives_a_unique_collocation_root` checks both conditions. (The
//! symmetric part of `L` is not positive definite beyond about 65 A, so a monotonicity
//! argument would cover much less.) The Newton solve is confined to that box and guarded:
//!
//! - it starts from the caller's warm start (the previous stage current), clamped to the box
//!   [`NewtonSettings::current_limit_a`],
//! - each step is limited to [`NewtonSettings::max_step_a`] (infinity norm), projected onto
//!   the box and damped by backtracking until the residual norm decreases (Armijo), so it
//!   cannot jump between basins or leave the region of uniqueness,
//! - the iteration count is capped, and it reports non-convergence, a root outside the box,
//!   a singular Jacobian or a non-finite value as a [`CollocationError`] instead of
//!   returning an unconverged result,
//! - convergence is declared only on the residual itself (`|r|_inf <= tolerance_wb`), never
//!   on a small step.
//!
//! # Sensitivities
//!
//! By the implicit function theorem at the converged `z` (one inversion of `M`):
//!
//! ```text
//! d psi_next/d psi_0 = 2 L M^-1 - I
//! d psi_next/d u     = d psi_next/d v = h L M^-1
//! d psi_next/d omega = -h L M^-1 J Psi(z)
//! ```
//!
//! Everything is fixed-size (`Vector2`, `Matrix2`) and allocation-free.

use nalgebra::{Matrix2, Vector2};
use rsm_config::{ModelConfig, NmpcConfig};
use rsm_machine::FluxModel;

/// The rotation by +90 degrees, `J = [0 -1; 1 0]` (eq. 1).
const J: Matrix2<f64> = Matrix2::new(0.0, -1.0, 1.0, 0.0);

/// Sufficient-decrease constant of the backtracking line search (Armijo).
const ARMIJO_C: f64 = 1e-4;

/// Settings of the guarded Newton solve of the collocation equations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NewtonSettings {
    /// Maximum number of Newton steps.
    pub max_iterations: u32,
    /// Convergence tolerance on the flux residual `|r|_inf` in Wb.
    pub tolerance_wb: f64,
    /// Largest Newton step in the stage current, infinity norm, in A.
    pub max_step_a: f64,
    /// Maximum number of step halvings of the line search per Newton step.
    pub max_backtracks: u32,
    /// The iterates stay in the box `|i_d|, |i_q| <= current_limit_a` (A), where the root
    /// is known to be unique (module doc).
    pub current_limit_a: f64,
}

impl Default for NewtonSettings {
    /// 20 iterations, 1e-12 Wb, 20 A steps, 10 halvings, the ±400 A box. With a warm start
    /// from the previous sample the solve takes 1-3 steps.
    fn default() -> Self {
        Self {
            max_iterations: 20,
            tolerance_wb: 1e-12,
            max_step_a: 20.0,
            max_backtracks: 10,
            current_limit_a: 400.0,
        }
    }
}

/// Invalid integrator parameters (a configuration error).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CollocationSetupError {
    /// The step must be finite and positive.
    #[error("GL2 step: step {0} s must be finite and > 0")]
    Step(f64),
    /// The stator resistance is outside `controller.model.stator_resistance_ohm`'s range
    /// ([`ModelConfig::STATOR_RESISTANCE_OHM`]).
    #[error("GL2 step: stator resistance {value} Ohm {reason}")]
    Resistance {
        /// The value.
        value: f64,
        /// Why it is out of range (the configuration's reason).
        reason: String,
    },
    /// A Newton setting is out of range.
    #[error("GL2 Newton settings: {field} = {value} is out of range ({reason})")]
    Newton {
        /// The offending field of [`NewtonSettings`].
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is required (for the configuration's keys, the configuration's reason).
        reason: String,
    },
}

/// Why a collocation step failed. No partial result is returned.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CollocationError {
    /// The iteration cap was reached before the residual met the tolerance.
    #[error("GL2 Newton did not converge in {iterations} steps (flux residual {residual_wb:e} Wb)")]
    NotConverged {
        /// Newton steps taken.
        iterations: u32,
        /// Final residual `|r|_inf` in Wb.
        residual_wb: f64,
    },
    /// The Newton solve stalled on the boundary of the current box: the root (if any) lies
    /// outside the region where it is known to be unique.
    #[error("GL2 Newton: root outside the current box, stopped at i = ({i_d_a}, {i_q_a}) A")]
    OutOfRange {
        /// Stage current d in A where it stopped.
        i_d_a: f64,
        /// Stage current q in A where it stopped.
        i_q_a: f64,
    },
    /// No step length decreased the residual.
    #[error(
        "GL2 Newton line search failed after {iterations} steps (flux residual {residual_wb:e} Wb)"
    )]
    LineSearchFailed {
        /// Newton steps taken.
        iterations: u32,
        /// Residual `|r|_inf` in Wb where it stalled.
        residual_wb: f64,
    },
    /// The collocation Jacobian `M(z)` is singular.
    #[error("GL2 collocation Jacobian is singular at i = ({i_d_a}, {i_q_a}) A")]
    SingularJacobian {
        /// Stage current d in A.
        i_d_a: f64,
        /// Stage current q in A.
        i_q_a: f64,
    },
    /// An input or a flux-model value is not finite.
    #[error("GL2 step: non-finite input or flux-model value")]
    NonFinite,
}

/// The inputs of one step: the initial flux and the quantities held constant over it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInputs {
    /// Flux at the start of the step (d, q) in Wb.
    pub psi_dq_wb: Vector2<f64>,
    /// Stator voltage (d, q) in V.
    pub u_dq_v: Vector2<f64>,
    /// Additive voltage disturbance v (d, q) in V (eq. 3).
    pub v_dq_v: Vector2<f64>,
    /// Electrical speed in rad/s.
    pub omega_el_rad_s: f64,
}

/// The result of one converged step and its sensitivities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gl2Step {
    /// Flux at the end of the step (d, q) in Wb.
    pub psi_next_dq_wb: Vector2<f64>,
    /// Stage (midpoint) flux `Psi(z)` (d, q) in Wb.
    pub psi_stage_dq_wb: Vector2<f64>,
    /// Stage (midpoint) algebraic current `z` (d, q) in A: the natural warm start of the
    /// next step.
    pub i_stage_dq_a: Vector2<f64>,
    /// `d psi_next / d psi_0`.
    pub d_psi_next_d_psi: Matrix2<f64>,
    /// `d psi_next / d u` in Wb/V; equal to `d psi_next / d v` (u and v enter eq. 3 only as
    /// the sum u + v).
    pub d_psi_next_d_u: Matrix2<f64>,
    /// `d psi_next / d omega` in Wb s/rad.
    pub d_psi_next_d_omega: Vector2<f64>,
    /// Newton steps taken (0 if the warm start already met the tolerance).
    pub iterations: u32,
}

impl Gl2Step {
    /// `d psi_next / d v` in Wb/V, the same matrix as [`Gl2Step::d_psi_next_d_u`].
    pub fn d_psi_next_d_v(&self) -> Matrix2<f64> {
        self.d_psi_next_d_u
    }
}

/// The GL2 integrator of the flux DAE (eq. 3) for a fixed step and stator resistance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gl2Integrator {
    step_s: f64,
    stator_resistance_ohm: f64,
    newton: NewtonSettings,
}

impl Gl2Integrator {
    /// An integrator with step `step_s` (s) and model stator resistance
    /// `stator_resistance_ohm` (Ohm).
    pub fn new(
        step_s: f64,
        stator_resistance_ohm: f64,
        newton: NewtonSettings,
    ) -> Result<Self, CollocationSetupError> {
        if !(step_s.is_finite() && step_s > 0.0) {
            return Err(CollocationSetupError::Step(step_s));
        }
        ModelConfig::STATOR_RESISTANCE_OHM
            .check(stator_resistance_ohm)
            .map_err(|reason| CollocationSetupError::Resistance {
                value: stator_resistance_ohm,
                reason,
            })?;
        NmpcConfig::NEWTON_MAX_ITERATIONS
            .check(u64::from(newton.max_iterations))
            .map_err(|reason| CollocationSetupError::Newton {
                field: "max_iterations",
                value: f64::from(newton.max_iterations),
                reason,
            })?;
        NmpcConfig::NEWTON_TOLERANCE
            .check(newton.tolerance_wb)
            .map_err(|reason| CollocationSetupError::Newton {
                field: "tolerance_wb",
                value: newton.tolerance_wb,
                reason,
            })?;
        if !(newton.max_step_a.is_finite() && newton.max_step_a > 0.0) {
            return Err(CollocationSetupError::Newton {
                field: "max_step_a",
                value: newton.max_step_a,
                reason: "must be finite and > 0".to_owned(),
            });
        }
        if !(newton.current_limit_a.is_finite() && newton.current_limit_a > 0.0) {
            return Err(CollocationSetupError::Newton {
                field: "current_limit_a",
                value: newton.current_limit_a,
                reason: "must be finite and > 0".to_owned(),
            });
        }
        Ok(Self {
            step_s,
            stator_resistance_ohm,
            newton,
        })
    }

    /// The step `h` in s.
    pub fn step_s(&self) -> f64 {
        self.step_s
    }

    /// The model stator resistance in Ohm.
    pub fn stator_resistance_ohm(&self) -> f64 {
        self.stator_resistance_ohm
    }

    /// The Newton settings.
    pub fn newton_settings(&self) -> NewtonSettings {
        self.newton
    }

    /// One GL2 step of eq. 3 from `inputs`, the Newton solve starting at the stage current
    /// `i_warm_dq_a` (pass the previous step's [`Gl2Step::i_stage_dq_a`]).
    pub fn step<F: FluxModel>(
        &self,
        model: &F,
        inputs: &StepInputs,
        i_warm_dq_a: &Vector2<f64>,
    ) -> Result<Gl2Step, CollocationError> {
        let half_h = 0.5 * self.step_s;
        let r_s = self.stator_resistance_ohm;
        // I + h/2 omega J
        let rot = Matrix2::identity() + J * (half_h * inputs.omega_el_rad_s);
        // psi_0 + h/2 (u + v)
        let constant = inputs.psi_dq_wb + (inputs.u_dq_v + inputs.v_dq_v) * half_h;
        let residual =
            |z: &Vector2<f64>, psi: &Vector2<f64>| rot * psi + z * (half_h * r_s) - constant;

        let limit = self.newton.current_limit_a;
        let clamp = |z: Vector2<f64>| z.map(|c| c.clamp(-limit, limit));
        // A NaN warm start stays NaN through the clamp and is reported below.
        let mut z = clamp(*i_warm_dq_a);
        let (mut psi, mut l) = model.psi_and_jacobian(&z);
        let mut r = residual(&z, &psi);
        let mut iterations = 0_u32;
        loop {
            if !r.iter().chain(l.iter()).all(|x| x.is_finite()) {
                return Err(CollocationError::NonFinite);
            }
            let r_inf = r.amax();
            let m = rot * l + Matrix2::identity() * (half_h * r_s);
            let m_inv = m.try_inverse().ok_or(CollocationError::SingularJacobian {
                i_d_a: z.x,
                i_q_a: z.y,
            })?;
            if r_inf <= self.newton.tolerance_wb {
                return Ok(self.sensitivities(&z, &psi, &l, &m_inv, &inputs.psi_dq_wb, iterations));
            }
            if iterations >= self.newton.max_iterations {
                return Err(CollocationError::NotConverged {
                    iterations,
                    residual_wb: r_inf,
                });
            }
            let mut dz = -(m_inv * r);
            let dz_inf = dz.amax();
            if dz_inf > self.newton.max_step_a {
                dz *= self.newton.max_step_a / dz_inf;
            }
            let r_norm = r.norm();
            let mut alpha = 1.0;
            let mut accepted = false;
            for _ in 0..=self.newton.max_backtracks {
                let z_trial = clamp(z + dz * alpha);
                if z_trial == z {
                    break;
                }
                let (psi_trial, l_trial) = model.psi_and_jacobian(&z_trial);
                let r_trial = residual(&z_trial, &psi_trial);
                if r_trial.norm() <= (1.0 - ARMIJO_C * alpha) * r_norm {
                    z = z_trial;
                    psi = psi_trial;
                    l = l_trial;
                    r = r_trial;
                    accepted = true;
                    break;
                }
                alpha *= 0.5;
            }
            iterations += 1;
            if !accepted {
                return Err(if z.amax() >= limit {
                    CollocationError::OutOfRange {
                        i_d_a: z.x,
                        i_q_a: z.y,
                    }
                } else {
                    CollocationError::LineSearchFailed {
                        iterations,
                        residual_wb: r_inf,
                    }
                });
            }
        }
    }

    /// The end flux and the implicit-function-theorem sensitivities at the converged `z`.
    fn sensitivities(
        &self,
        z: &Vector2<f64>,
        psi_stage: &Vector2<f64>,
        l: &Matrix2<f64>,
        m_inv: &Matrix2<f64>,
        psi_0: &Vector2<f64>,
        iterations: u32,
    ) -> Gl2Step {
        let l_m_inv = l * m_inv;
        let d_psi_next_d_u = l_m_inv * self.step_s;
        Gl2Step {
            psi_next_dq_wb: psi_stage * 2.0 - psi_0,
            psi_stage_dq_wb: *psi_stage,
            i_stage_dq_a: *z,
            d_psi_next_d_psi: l_m_inv * 2.0 - Matrix2::identity(),
            d_psi_next_d_u,
            d_psi_next_d_omega: -(d_psi_next_d_u * (J * psi_stage)),
            iterations,
        }
    }
}
