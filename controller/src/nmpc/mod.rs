//! The CS-NMPC of eq. 14 solved by the real-time iteration (RTI), one SQP step per sample.
//!
//! # The OCP (eq. 14)
//!
//! States `psi_i` (flux, Wb), controls `u_i` (dq voltage, V), parameters `omega_el`, the
//! disturbance `v` and `u_dc` held constant over the horizon `T_h`, `N` shooting intervals
//! of `dt = T_h / N`:
//!
//! ```text
//! min  T_h/(2N) sum_{i<N} ( q |psi_i - psi_ref|^2 + r |u_i - u_ref|^2 ) + 1/2 |psi_N - psi_ref|^2_{W_N}
//! s.t. psi_0 = psi_est,   psi_{i+1} = g(psi_i, u_i; omega, v),
//!      u_i'u_i <= (u_dc/sqrt3)^2,   C u_i <= c(u_dc)             (i = 0..N-1)
//! ```
//!
//! with `W = blkdiag(q I, r I)` (paper: `q = 312.5`, `r = 1e-4`), `g` one Gauss-Legendre
//! (order 2) collocation step of the flux DAE (eq. 3, [`crate::collocation`]) per interval,
//! `W_N` the LQR cost of the model linearised at the origin ([`riccati`]) or explicit, and
//! `C, c` the dq safety hexagon of [`rsm_inverter::safety_hexagon_dq`].
//!
//! # SQP subproblem (eqs. 15-16) and condensing
//!
//! Around the iterate `(psi_bar, u_bar, mu)` the QP (15) has the dynamics
//! `dpsi_{i+1} = A_i dpsi_i + B_i du_i + c_i` (GL2 sensitivities, defects `c_i`), the
//! Gauss-Newton Hessian `blkdiag(dt q I, dt r I + 2 mu_i I)` (the disk's curvature weighted
//! by its multiplier: SCQP, [`ocp`]), the linearised disk
//! `|u_bar|^2 + 2 u_bar' du <= (u_dc/sqrt3)^2` and the hexagon `C du <= c - C u_bar`. It is
//! condensed densely onto the `2N` control increments ([`condensing`]) and solved by the
//! active-set solver of [`crate::qp`].
//!
//! # RTI ([`rti`])
//!
//! [`RtiSolver::feedback`] inserts the state estimate and the sample's parameters and
//! references (an affine update of the condensed gradient and the constraint offsets only),
//! solves one QP, takes the full SQP step and returns `u_0`. [`RtiSolver::prepare`] runs
//! after the actuation is sent: shifts the iterate by one sampling period, linearises
//! (collocation), builds and factorises the condensed Hessian and the constraint rows.

pub mod condensing;
pub mod ocp;
pub mod riccati;
pub mod rti;

use nalgebra::Vector2;
use rsm_config::RealRange;

use crate::collocation::{CollocationError, CollocationSetupError, NewtonSettings};
use crate::qp::{QpError, QpSettings};

pub use rti::RtiSolver;

/// Terminal weight `W_N` of eq. 14.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TerminalWeight {
    /// The cost-to-go of the discrete LQR (Riccati iteration to convergence) of the model
    /// linearised at the origin (`i = 0`, `psi = 0`, `u = 0`, `omega = 0`, `v = 0`) with the
    /// stage weights `dt q I`, `dt r I` of the OCP, discretised by the same GL2 step `dt`.
    Lqr,
    /// `W_N = w I` with this `w` in 1/Wb^2.
    Explicit(f64),
}

/// Settings of the NMPC and its RTI, each within the range of its `[controller.nmpc]` key
/// (the constants of [`rsm_config::NmpcConfig`]) or of [`NmpcSettings::SAMPLE_PERIOD_S`]:
/// only [`NmpcSettings::from_config`] and [`NmpcSettingsBuilder::build`] make them, and
/// both check every value, so [`RtiSolver::new`] takes them as they are. Read them with the
/// accessors; change them with [`NmpcSettings::to_builder`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NmpcSettings {
    /// Number of shooting intervals `N`.
    shooting_intervals: usize,
    /// Prediction horizon `T_h` in s.
    horizon_s: f64,
    /// Sampling period `T_s` in s.
    sample_period_s: f64,
    /// Stage weight `q` on the flux error in 1/(Wb^2 s).
    stage_weight_flux: f64,
    /// Stage weight `r` on the voltage error in 1/(V^2 s).
    stage_weight_voltage: f64,
    /// The terminal weight.
    terminal: TerminalWeight,
    /// Newton settings of the collocation solves.
    newton: NewtonSettings,
    /// Settings of the QP solver.
    qp: QpSettings,
    /// Add the 6 facets of the dq safety hexagon on every stage.
    safety_hexagon: bool,
    /// Add the disk on every stage.
    disk_constraint: bool,
}

impl NmpcSettings {
    /// Valid `sample_period_s`: finite and >= 0 (0: the iterate is not shifted between
    /// samples). Not a key of `[controller.nmpc]`: the configuration's is `run.rate_hz`.
    pub const SAMPLE_PERIOD_S: RealRange = RealRange::NonNegative { max: f64::MAX };

    /// The settings of `[controller.nmpc]` for the sampling period `sample_period_s`; the
    /// Newton step limit and line search and the QP tolerances keep their defaults. The
    /// terminal cost is the configuration's reading of `terminal_cost` with
    /// `terminal_weight_flux` ([`rsm_config::NmpcConfig::terminal`]): an explicit cost
    /// without its weight is an error naming the key. The other values are checked as
    /// [`NmpcSettingsBuilder::build`] checks them.
    pub fn from_config(
        config: &rsm_config::NmpcConfig,
        sample_period_s: f64,
    ) -> Result<Self, NmpcError> {
        let terminal = match config.terminal().map_err(NmpcError::Config)? {
            rsm_config::Terminal::Lqr => TerminalWeight::Lqr,
            rsm_config::Terminal::Explicit { weight_flux } => TerminalWeight::Explicit(weight_flux),
        };
        Self::with_terminal(config, terminal, sample_period_s)
            .to_builder()
            .build()
    }

    /// The values of `config` with the terminal weight `terminal`, unchecked.
    fn with_terminal(
        config: &rsm_config::NmpcConfig,
        terminal: TerminalWeight,
        sample_period_s: f64,
    ) -> Self {
        Self {
            shooting_intervals: config.shooting_intervals,
            horizon_s: config.horizon_s,
            sample_period_s,
            stage_weight_flux: config.stage_weight_flux,
            stage_weight_voltage: config.stage_weight_voltage,
            terminal,
            newton: NewtonSettings {
                max_iterations: u32::try_from(config.newton_max_iterations).unwrap_or(u32::MAX),
                tolerance_wb: config.newton_tolerance,
                ..NewtonSettings::default()
            },
            qp: QpSettings {
                max_iterations: config.qp_max_iterations,
                ..QpSettings::default()
            },
            safety_hexagon: config.safety_hexagon,
            disk_constraint: config.disk_constraint,
        }
    }

    /// A builder starting from [`NmpcSettings::default`].
    pub fn builder() -> NmpcSettingsBuilder {
        Self::default().to_builder()
    }

    /// A builder starting from these settings.
    pub fn to_builder(&self) -> NmpcSettingsBuilder {
        NmpcSettingsBuilder { draft: *self }
    }

    /// Number of shooting intervals `N`, in [`rsm_config::NmpcConfig::SHOOTING_INTERVALS`].
    pub fn shooting_intervals(&self) -> usize {
        self.shooting_intervals
    }

    /// Prediction horizon `T_h` in s, in [`rsm_config::NmpcConfig::HORIZON_S`].
    pub fn horizon_s(&self) -> f64 {
        self.horizon_s
    }

    /// Sampling period `T_s` in s, in [`NmpcSettings::SAMPLE_PERIOD_S`]: the RTI
    /// preparation shifts the iterate by this much.
    pub fn sample_period_s(&self) -> f64 {
        self.sample_period_s
    }

    /// Stage weight `q` on the flux error in 1/(Wb^2 s) (with the `T_h/(2N)` factor), in
    /// [`rsm_config::NmpcConfig::STAGE_WEIGHT`].
    pub fn stage_weight_flux(&self) -> f64 {
        self.stage_weight_flux
    }

    /// Stage weight `r` on the voltage error in 1/(V^2 s) (with the `T_h/(2N)` factor), in
    /// [`rsm_config::NmpcConfig::STAGE_WEIGHT`].
    pub fn stage_weight_voltage(&self) -> f64 {
        self.stage_weight_voltage
    }

    /// The terminal weight (an explicit one in
    /// [`rsm_config::NmpcConfig::TERMINAL_WEIGHT_FLUX`]).
    pub fn terminal(&self) -> TerminalWeight {
        self.terminal
    }

    /// Newton settings of the collocation solves (iterations in
    /// [`rsm_config::NmpcConfig::NEWTON_MAX_ITERATIONS`], tolerance in
    /// [`rsm_config::NmpcConfig::NEWTON_TOLERANCE`]).
    pub fn newton(&self) -> NewtonSettings {
        self.newton
    }

    /// Settings of the QP solver (iteration cap per sample in
    /// [`rsm_config::NmpcConfig::QP_MAX_ITERATIONS`]).
    pub fn qp(&self) -> QpSettings {
        self.qp
    }

    /// Whether the 6 facets of the dq safety hexagon are added on every stage.
    pub fn safety_hexagon(&self) -> bool {
        self.safety_hexagon
    }

    /// Whether the disk `u'u <= (u_dc/sqrt3)^2` is added on every stage (SCQP).
    pub fn disk_constraint(&self) -> bool {
        self.disk_constraint
    }

    /// The shooting interval `dt = T_h / N` in s.
    pub fn interval_s(&self) -> f64 {
        self.horizon_s / self.shooting_intervals as f64
    }
}

impl Default for NmpcSettings {
    /// The paper's setup (`[controller.nmpc]`'s defaults, whose terminal cost is the LQR):
    /// N = 2, T_h = 3.2 ms, T_s = 250 us, W = blkdiag(312.5 I, 1e-4 I), LQR terminal cost,
    /// disk and hexagon, 50 QP iterations. Within every range (a test builds them).
    fn default() -> Self {
        Self::with_terminal(
            &rsm_config::NmpcConfig::default(),
            TerminalWeight::Lqr,
            250e-6,
        )
    }
}

/// [`NmpcSettings`] under construction: the setters take any value,
/// [`NmpcSettingsBuilder::build`] checks them all. From [`NmpcSettings::builder`] (the
/// defaults) or [`NmpcSettings::to_builder`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[must_use]
pub struct NmpcSettingsBuilder {
    draft: NmpcSettings,
}

impl NmpcSettingsBuilder {
    /// Number of shooting intervals `N`.
    pub fn shooting_intervals(mut self, shooting_intervals: usize) -> Self {
        self.draft.shooting_intervals = shooting_intervals;
        self
    }

    /// Prediction horizon `T_h` in s.
    pub fn horizon_s(mut self, horizon_s: f64) -> Self {
        self.draft.horizon_s = horizon_s;
        self
    }

    /// Sampling period `T_s` in s (0: no shift of the iterate).
    pub fn sample_period_s(mut self, sample_period_s: f64) -> Self {
        self.draft.sample_period_s = sample_period_s;
        self
    }

    /// Stage weight `q` on the flux error in 1/(Wb^2 s).
    pub fn stage_weight_flux(mut self, stage_weight_flux: f64) -> Self {
        self.draft.stage_weight_flux = stage_weight_flux;
        self
    }

    /// Stage weight `r` on the voltage error in 1/(V^2 s).
    pub fn stage_weight_voltage(mut self, stage_weight_voltage: f64) -> Self {
        self.draft.stage_weight_voltage = stage_weight_voltage;
        self
    }

    /// The terminal weight.
    pub fn terminal(mut self, terminal: TerminalWeight) -> Self {
        self.draft.terminal = terminal;
        self
    }

    /// Newton settings of the collocation solves.
    pub fn newton(mut self, newton: NewtonSettings) -> Self {
        self.draft.newton = newton;
        self
    }

    /// Settings of the QP solver.
    pub fn qp(mut self, qp: QpSettings) -> Self {
        self.draft.qp = qp;
        self
    }

    /// Add the 6 facets of the dq safety hexagon on every stage.
    pub fn safety_hexagon(mut self, safety_hexagon: bool) -> Self {
        self.draft.safety_hexagon = safety_hexagon;
        self
    }

    /// Add the disk `u'u <= (u_dc/sqrt3)^2` on every stage.
    pub fn disk_constraint(mut self, disk_constraint: bool) -> Self {
        self.draft.disk_constraint = disk_constraint;
        self
    }

    /// The settings, each checked against the range of its configuration key (one
    /// definition, in `rsm_config`): settings built in code get the checks a configuration
    /// file gets. The first value outside is an [`NmpcError::Setting`] naming the key and
    /// giving the configuration's reason.
    pub fn build(self) -> Result<NmpcSettings, NmpcError> {
        use rsm_config::NmpcConfig;
        let s = self.draft;
        let n = s.shooting_intervals;
        setting(
            "shooting_intervals",
            n as f64,
            NmpcConfig::SHOOTING_INTERVALS.check_usize(n),
        )?;
        setting(
            "horizon_s",
            s.horizon_s,
            NmpcConfig::HORIZON_S.check(s.horizon_s),
        )?;
        setting(
            "sample_period_s",
            s.sample_period_s,
            NmpcSettings::SAMPLE_PERIOD_S.check(s.sample_period_s),
        )?;
        setting(
            "stage_weight_flux",
            s.stage_weight_flux,
            NmpcConfig::STAGE_WEIGHT.check(s.stage_weight_flux),
        )?;
        setting(
            "stage_weight_voltage",
            s.stage_weight_voltage,
            NmpcConfig::STAGE_WEIGHT.check(s.stage_weight_voltage),
        )?;
        if let TerminalWeight::Explicit(w) = s.terminal {
            setting(
                "terminal_weight_flux",
                w,
                NmpcConfig::TERMINAL_WEIGHT_FLUX.check(w),
            )?;
        }
        let newton_iterations = s.newton.max_iterations;
        setting(
            "newton_max_iterations",
            f64::from(newton_iterations),
            NmpcConfig::NEWTON_MAX_ITERATIONS.check(u64::from(newton_iterations)),
        )?;
        setting(
            "newton_tolerance",
            s.newton.tolerance_wb,
            NmpcConfig::NEWTON_TOLERANCE.check(s.newton.tolerance_wb),
        )?;
        let qp_iterations = s.qp.max_iterations;
        setting(
            "qp_max_iterations",
            qp_iterations as f64,
            NmpcConfig::QP_MAX_ITERATIONS.check_usize(qp_iterations),
        )?;
        Ok(s)
    }
}

/// `Ok` if `result` (a range check of `rsm_config::range`) passed, else the setting's error.
fn setting<T>(field: &'static str, value: f64, result: Result<T, String>) -> Result<(), NmpcError> {
    result.map(|_| ()).map_err(|reason| NmpcError::Setting {
        field,
        value,
        reason,
    })
}

/// The parameters of eq. 14, constant over the horizon.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NmpcParams {
    /// Electrical speed in rad/s.
    pub omega_el_rad_s: f64,
    /// Estimated disturbance voltage `v` (d, q) in V (eq. 17).
    pub v_dq_v: Vector2<f64>,
    /// Measured DC-link voltage in V.
    pub u_dc_v: f64,
}

/// The steady-state references of eq. 14.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NmpcReferences {
    /// Flux reference `psi_ref` (d, q) in Wb.
    pub psi_ref_dq_wb: Vector2<f64>,
    /// Voltage reference `u_ref` (d, q) in V.
    pub u_ref_dq_v: Vector2<f64>,
}

/// Outcome of one feedback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtiStatus {
    /// The QP was solved; `u_0` is the new iterate's first control.
    Solved,
    /// The QP hit its iteration cap: safe output.
    QpIterationLimit,
    /// The QP was infeasible (e.g. `u_dc` collapsed): safe output.
    QpInfeasible,
    /// Non-finite input or QP data: safe output.
    InvalidInput,
    /// The last preparation failed (collocation or Hessian): safe output.
    NotPrepared,
}

impl RtiStatus {
    /// `true` unless the output is the safe fallback.
    pub fn is_solved(self) -> bool {
        self == Self::Solved
    }
}

/// The result of [`RtiSolver::feedback`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RtiOutput {
    /// The voltage to apply, (d, q) in V. Inside the safety hexagon (if enabled) whenever
    /// the status is [`RtiStatus::Solved`]; otherwise the previous output projected onto the
    /// disk.
    pub u_dq_v: Vector2<f64>,
    /// What happened.
    pub status: RtiStatus,
    /// Active-set iterations of the QP.
    pub qp_iterations: usize,
}

/// Outcome of one preparation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PrepareStatus {
    /// Linearised, condensed and factorised.
    Ready,
    /// The linearisation of the shifted iterate failed and was repeated from a reset
    /// trajectory (constant flux, the last control), which succeeded.
    ReadyAfterReset(CollocationError),
    /// The preparation failed; the next feedback returns the safe output.
    Failed(PrepareError),
}

/// Why a preparation failed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PrepareError {
    /// A collocation step failed (also from the reset trajectory).
    #[error("NMPC linearisation: {0}")]
    Collocation(#[from] CollocationError),
    /// The condensed Hessian could not be factorised (or the constraint rows were invalid).
    #[error("NMPC condensed QP: {0}")]
    Qp(#[from] QpError),
}

/// Why an [`RtiSolver`] could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NmpcError {
    /// A setting is outside the configuration's range of its key.
    #[error("controller.nmpc: {field} = {value}: {reason}")]
    Setting {
        /// The setting (config key name).
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is required (the configuration's reason, e.g. `must be > 0`).
        reason: String,
    },
    /// The configuration's terminal cost and weight do not go together.
    #[error("{0}")]
    Config(rsm_config::Problem),
    /// The integrator could not be set up.
    #[error("controller.nmpc: GL2 integrator: {0}")]
    Integrator(#[from] CollocationSetupError),
    /// The linearisation at the origin (for the LQR terminal cost) failed.
    #[error("controller.nmpc: linearisation at the origin for the LQR terminal cost: {0}")]
    Origin(#[from] CollocationError),
    /// The Riccati iteration did not converge.
    #[error("controller.nmpc: terminal cost: {0}")]
    Riccati(#[from] riccati::RiccatiError),
    /// The QP workspace could not be built.
    #[error("controller.nmpc: QP: {0}")]
    Qp(#[from] QpError),
    /// The initial preparation failed.
    #[error("controller.nmpc: initial preparation: {0}")]
    Prepare(#[from] PrepareError),
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default settings are those of `[controller.nmpc]`'s defaults (the terminal cost
    /// the default spells out is the one `from_config` reads), and an explicit cost
    /// without its weight is the configuration's problem, not a NaN weight.
    #[test]
    fn settings_follow_the_configuration() -> Result<(), NmpcError> {
        let config = rsm_config::NmpcConfig::default();
        assert_eq!(
            NmpcSettings::from_config(&config, 250e-6)?,
            NmpcSettings::default()
        );
        let explicit = rsm_config::NmpcConfig {
            terminal_cost: rsm_config::TerminalCost::Explicit,
            terminal_weight_flux: Some(87.0),
            ..config.clone()
        };
        assert_eq!(
            NmpcSettings::from_config(&explicit, 250e-6)?.terminal(),
            TerminalWeight::Explicit(87.0)
        );
        let missing = rsm_config::NmpcConfig {
            terminal_weight_flux: None,
            ..explicit
        };
        match NmpcSettings::from_config(&missing, 250e-6) {
            Err(NmpcError::Config(problem)) => {
                assert_eq!(problem.key, "controller.nmpc.terminal_weight_flux");
                assert_eq!(problem.value, "(missing)");
            }
            other => panic!("{other:?}"),
        }
        Ok(())
    }

    /// The defaults are within every range: building them changes nothing.
    #[test]
    fn the_defaults_build() -> Result<(), NmpcError> {
        assert_eq!(NmpcSettings::builder().build()?, NmpcSettings::default());
        Ok(())
    }

    /// No value outside its range becomes settings, whether from a builder or from a
    /// configuration that skipped [`rsm_config::Config::problems`]; the error names the
    /// key and gives the reason of the key's constant, the one the configuration's message
    /// gives.
    #[test]
    fn out_of_range_settings_cannot_be_built() {
        use rsm_config::NmpcConfig;
        let max_n = NmpcConfig::SHOOTING_INTERVALS.max as usize;
        let newton = NmpcSettings::default().newton();
        let qp = NmpcSettings::default().qp();
        let cases = [
            (
                NmpcSettings::builder().shooting_intervals(0),
                "shooting_intervals",
                NmpcConfig::SHOOTING_INTERVALS.check_usize(0),
            ),
            (
                NmpcSettings::builder().shooting_intervals(max_n + 1),
                "shooting_intervals",
                NmpcConfig::SHOOTING_INTERVALS.check_usize(max_n + 1),
            ),
            (
                NmpcSettings::builder().horizon_s(f64::NAN),
                "horizon_s",
                NmpcConfig::HORIZON_S.check(f64::NAN).map(|_| 0),
            ),
            (
                NmpcSettings::builder().horizon_s(2.0),
                "horizon_s",
                NmpcConfig::HORIZON_S.check(2.0).map(|_| 0),
            ),
            (
                NmpcSettings::builder().sample_period_s(-1e-3),
                "sample_period_s",
                NmpcSettings::SAMPLE_PERIOD_S.check(-1e-3).map(|_| 0),
            ),
            (
                NmpcSettings::builder().stage_weight_flux(0.0),
                "stage_weight_flux",
                NmpcConfig::STAGE_WEIGHT.check(0.0).map(|_| 0),
            ),
            (
                NmpcSettings::builder().stage_weight_voltage(f64::INFINITY),
                "stage_weight_voltage",
                NmpcConfig::STAGE_WEIGHT.check(f64::INFINITY).map(|_| 0),
            ),
            (
                NmpcSettings::builder().terminal(TerminalWeight::Explicit(-1.0)),
                "terminal_weight_flux",
                NmpcConfig::TERMINAL_WEIGHT_FLUX.check(-1.0).map(|_| 0),
            ),
            (
                NmpcSettings::builder().newton(NewtonSettings {
                    max_iterations: 0,
                    ..newton
                }),
                "newton_max_iterations",
                NmpcConfig::NEWTON_MAX_ITERATIONS.check_usize(0),
            ),
            (
                NmpcSettings::builder().newton(NewtonSettings {
                    tolerance_wb: 0.0,
                    ..newton
                }),
                "newton_tolerance",
                NmpcConfig::NEWTON_TOLERANCE.check(0.0).map(|_| 0),
            ),
            (
                NmpcSettings::builder().qp(QpSettings {
                    max_iterations: 1001,
                    ..qp
                }),
                "qp_max_iterations",
                NmpcConfig::QP_MAX_ITERATIONS.check_usize(1001),
            ),
        ];
        for (builder, key, expected) in cases {
            let Err(expected) = expected else {
                panic!("{key}: the case is inside the range");
            };
            match builder.build() {
                Err(NmpcError::Setting { field, reason, .. }) => {
                    assert_eq!(field, key);
                    assert_eq!(reason, expected, "{key}");
                }
                other => panic!("{key}: {other:?}"),
            }
        }
        // The same through the configuration (its problems are not looked at here).
        let zero = rsm_config::NmpcConfig {
            shooting_intervals: 0,
            ..rsm_config::NmpcConfig::default()
        };
        assert!(matches!(
            NmpcSettings::from_config(&zero, 250e-6),
            Err(NmpcError::Setting {
                field: "shooting_intervals",
                ..
            })
        ));
    }
}
