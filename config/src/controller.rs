//! `[controller]`: the RSM current controller, NMPC + EKF or the PI baseline
//! (authors-simulation §2 and §4, paper eqs. 14, 17-18).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::check::{Checker, fmt_f64};
use crate::error::Problem;
use crate::range::{IntRange, RealRange};

/// Which current controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// CS-NMPC (eq. 14, RTI) with the offset-free EKF (eqs. 17-18).
    Nmpc,
    /// Gain-scheduled nonlinear PI with anti-windup (authors §2).
    Pi,
}

/// Terminal cost of the OCP (eq. 14).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TerminalCost {
    /// The LQR (DARE) cost of the dynamics linearised at the origin, with the stage weights
    /// at the shooting interval (authors §4.4: W_N = 87 in the code's scaling).
    Lqr,
    /// `terminal_weight_flux` * I on the flux.
    Explicit,
}

/// `[controller]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Default `nmpc` (the authors' saved model, §1.4).
    pub kind: ControllerKind,
    /// `[controller.model]`.
    pub model: ModelConfig,
    /// `[controller.nmpc]`.
    pub nmpc: NmpcConfig,
    /// `[controller.ekf]`.
    pub ekf: EkfConfig,
    /// `[controller.pi]`.
    pub pi: PiConfig,
    /// `[controller.references]`.
    pub references: ReferencesConfig,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            kind: ControllerKind::Nmpc,
            model: ModelConfig::default(),
            nmpc: NmpcConfig::default(),
            ekf: EkfConfig::default(),
            pi: PiConfig::default(),
            references: ReferencesConfig::default(),
        }
    }
}

/// `[controller.model]`: the prediction model of the NMPC and the EKF (eq. 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Stator resistance of the model in ohm, in (0, 100]. Default 0.4: deliberately not
    /// the plant's 0.45 (authors §3.3); the EKF's disturbance states absorb the mismatch.
    pub stator_resistance_ohm: f64,
    /// The grey-box flux fit (eqs. 4-9), TOML; relative to the configuration file's
    /// directory. Default `greybox_fit.toml`. Must exist when `kind = "nmpc"`.
    pub flux_fit_file: PathBuf,
}

impl ModelConfig {
    /// `stator_resistance_ohm`: the model's stator resistance in ohm (also the GL2
    /// integrator's, `rsm_controller::collocation::Gl2Integrator`).
    pub const STATOR_RESISTANCE_OHM: RealRange = RealRange::Positive { max: 100.0 };
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            stator_resistance_ohm: 0.4,
            flux_fit_file: PathBuf::from("greybox_fit.toml"),
        }
    }
}

/// `[controller.nmpc]`: the OCP (eq. 14) and its RTI solution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NmpcConfig {
    /// Number of shooting intervals N, in 1..=20 ([`NmpcConfig::SHOOTING_INTERVALS`]).
    /// Default 2.
    pub shooting_intervals: usize,
    /// Prediction horizon T_h in s, in (0, 1]. Default 0.0032 (1.6 ms intervals, "oversampled").
    pub horizon_s: f64,
    /// Stage weight on the flux error in 1/(Wb^2 s), in (0, 1e12], scaled by T_h/(2N) as in
    /// the paper. Default 312.5.
    pub stage_weight_flux: f64,
    /// Stage weight on the voltage error in 1/(V^2 s), in (0, 1e12], scaled as above. Default 1e-4.
    pub stage_weight_voltage: f64,
    /// Terminal cost: `lqr` (default) or `explicit`.
    pub terminal_cost: TerminalCost,
    /// Terminal weight on the flux error in 1/Wb^2, in [0, 1e12]; required when
    /// `terminal_cost = "explicit"`, not allowed otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub terminal_weight_flux: Option<f64>,
    /// Newton iterations on the collocation equations (GL2) and the algebraic i(psi), in 1..=100. Default 10.
    pub newton_max_iterations: usize,
    /// Newton stops when the residual's infinity norm is below this, in Wb, in (0, 1]. Default 1e-10.
    pub newton_tolerance: f64,
    /// Active-set iterations of the QP solver per sample, in 1..=1000. Default 50.
    pub qp_max_iterations: usize,
    /// Add the 6-facet dq safety hexagon circumscribing the disk (authors §4.4). Default `true`.
    pub safety_hexagon: bool,
    /// Constrain u'u <= (u_dc/sqrt(3))^2 (SCQP, authors §4.4). Default `true`.
    pub disk_constraint: bool,
}

impl Default for NmpcConfig {
    fn default() -> Self {
        Self {
            shooting_intervals: 2,
            horizon_s: 0.0032,
            stage_weight_flux: 312.5,
            stage_weight_voltage: 1e-4,
            terminal_cost: TerminalCost::Lqr,
            terminal_weight_flux: None,
            newton_max_iterations: 10,
            newton_tolerance: 1e-10,
            qp_max_iterations: 50,
            safety_hexagon: true,
            disk_constraint: true,
        }
    }
}

/// `[controller.ekf]`: the offset-free EKF (eqs. 17-18, authors §4.3). State
/// (psi_d, psi_q, v_d, v_q) in (Wb, Wb, V, V); the covariances in these units squared.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EkfConfig {
    /// Diagonal of the process-noise covariance W, each in (0, 1e12]
    /// ([`EkfConfig::COVARIANCE_DIAG`]). Default [1e-2, 1e-2, 1e4, 1e4].
    pub process_noise_diag: [f64; 4],
    /// Diagonal of the measurement-noise covariance V (flux pseudo-measurement), each in
    /// (0, 1e12] ([`EkfConfig::COVARIANCE_DIAG`]). Default [2, 2].
    pub measurement_noise_diag: [f64; 2],
    /// Diagonal of the initial covariance P0, each in (0, 1e12] ([`EkfConfig::COVARIANCE_DIAG`]).
    /// Default = W.
    pub initial_covariance_diag: [f64; 4],
    /// Predict to the instant the new voltage starts (one period later, eq. 11) instead of
    /// the sampling instant. Default `false` (authors: not compensated).
    pub delay_compensation: bool,
}

impl Default for EkfConfig {
    fn default() -> Self {
        Self {
            process_noise_diag: [1e-2, 1e-2, 1e4, 1e4],
            measurement_noise_diag: [2.0, 2.0],
            initial_covariance_diag: [1e-2, 1e-2, 1e4, 1e4],
            delay_compensation: false,
        }
    }
}

/// `[controller.pi]`: the gain-scheduled PI baseline (authors §2), per axis
/// k_p,x = bandwidth * L_xy(i), constant k_i.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PiConfig {
    /// Closed-loop bandwidth omega_c in rad/s, in (0, 1e5] ([`PiConfig::BANDWIDTH_RAD_S`]).
    /// Default 500 (1000 halved).
    pub bandwidth_rad_s: f64,
    /// Integral gain in V/(A s), in [0, 1e7] ([`PiConfig::INTEGRAL_GAIN_V_PER_A_S`]). Default 225 (= 500 * 0.45).
    pub integral_gain_v_per_a_s: f64,
    /// Stator resistance of the PI's design in ohm, in (0, 100]
    /// ([`PiConfig::STATOR_RESISTANCE_OHM`]). Default 0.45.
    pub stator_resistance_ohm: f64,
}

impl Default for PiConfig {
    fn default() -> Self {
        Self {
            bandwidth_rad_s: 500.0,
            integral_gain_v_per_a_s: 225.0,
            stator_resistance_ohm: 0.45,
        }
    }
}

/// `[controller.references]`: torque -> current -> flux and voltage references (authors §4.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReferencesConfig {
    /// Points of the MTPA table, in 3..=10001 ([`ReferencesConfig::MTPA_POINTS`]). Default 41.
    pub mtpa_points: usize,
    /// The MTPA table spans [-max, max] in N m, in (0, 1e4]
    /// ([`ReferencesConfig::MTPA_MAX_TORQUE_NM`]). Default 72.21.
    pub mtpa_max_torque_nm: f64,
    /// Filter of the speed the controller uses, in s, in [0, 10]
    /// ([`ReferencesConfig::SPEED_FILTER_TIME_CONSTANT_S`]). Default 0 (the exact
    /// encoder speed, as the authors).
    pub speed_filter_time_constant_s: f64,
}

impl Default for ReferencesConfig {
    fn default() -> Self {
        Self {
            mtpa_points: 41,
            mtpa_max_torque_nm: 72.21,
            speed_filter_time_constant_s: 0.0,
        }
    }
}

impl ControllerConfig {
    /// Range checks of `[controller]` and its subsections.
    pub(crate) fn check(&self, checker: &mut Checker) {
        checker.section("controller.model").real(
            "stator_resistance_ohm",
            self.model.stator_resistance_ohm,
            ModelConfig::STATOR_RESISTANCE_OHM,
        );
        self.nmpc.check(checker);
        self.ekf.check(checker);
        self.pi.check(checker);
        self.references.check(checker);
    }
}

impl PiConfig {
    /// Valid `bandwidth_rad_s`.
    pub const BANDWIDTH_RAD_S: RealRange = RealRange::Positive { max: 1e5 };
    /// Valid `integral_gain_v_per_a_s`.
    pub const INTEGRAL_GAIN_V_PER_A_S: RealRange = RealRange::NonNegative { max: 1e7 };
    /// Valid `stator_resistance_ohm`.
    pub const STATOR_RESISTANCE_OHM: RealRange = RealRange::Positive { max: 100.0 };

    fn check(&self, checker: &mut Checker) {
        let mut s = checker.section("controller.pi");
        s.real(
            "bandwidth_rad_s",
            self.bandwidth_rad_s,
            Self::BANDWIDTH_RAD_S,
        );
        s.real(
            "integral_gain_v_per_a_s",
            self.integral_gain_v_per_a_s,
            Self::INTEGRAL_GAIN_V_PER_A_S,
        );
        s.real(
            "stator_resistance_ohm",
            self.stator_resistance_ohm,
            Self::STATOR_RESISTANCE_OHM,
        );
    }
}

impl ReferencesConfig {
    /// Valid `mtpa_points`.
    pub const MTPA_POINTS: IntRange = IntRange::new(3, 10001);
    /// Valid `mtpa_max_torque_nm`.
    pub const MTPA_MAX_TORQUE_NM: RealRange = RealRange::Positive { max: 1e4 };
    /// Valid `speed_filter_time_constant_s`.
    pub const SPEED_FILTER_TIME_CONSTANT_S: RealRange = RealRange::NonNegative { max: 10.0 };

    fn check(&self, checker: &mut Checker) {
        let mut s = checker.section("controller.references");
        s.integer("mtpa_points", self.mtpa_points as u64, Self::MTPA_POINTS);
        s.real(
            "mtpa_max_torque_nm",
            self.mtpa_max_torque_nm,
            Self::MTPA_MAX_TORQUE_NM,
        );
        s.real(
            "speed_filter_time_constant_s",
            self.speed_filter_time_constant_s,
            Self::SPEED_FILTER_TIME_CONSTANT_S,
        );
    }
}

/// The terminal cost of eq. 14 with its weight: `terminal_cost` and
/// `terminal_weight_flux` of `[controller.nmpc]` taken together ([`NmpcConfig::terminal`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Terminal {
    /// The LQR cost of the linearised model (no weight).
    Lqr,
    /// `weight_flux` * I on the flux, in 1/Wb^2, within [`NmpcConfig::TERMINAL_WEIGHT_FLUX`].
    Explicit {
        /// The weight in 1/Wb^2.
        weight_flux: f64,
    },
}

impl NmpcConfig {
    /// Valid `shooting_intervals`.
    pub const SHOOTING_INTERVALS: IntRange = IntRange::new(1, 20);
    /// Valid `horizon_s`.
    pub const HORIZON_S: RealRange = RealRange::Positive { max: 1.0 };
    /// Valid `stage_weight_flux` and `stage_weight_voltage`.
    pub const STAGE_WEIGHT: RealRange = RealRange::Positive { max: 1e12 };
    /// Valid `terminal_weight_flux`.
    pub const TERMINAL_WEIGHT_FLUX: RealRange = RealRange::NonNegative { max: 1e12 };
    /// Valid `newton_max_iterations`.
    pub const NEWTON_MAX_ITERATIONS: IntRange = IntRange::new(1, 100);
    /// Valid `newton_tolerance`.
    pub const NEWTON_TOLERANCE: RealRange = RealRange::Positive { max: 1.0 };
    /// Valid `qp_max_iterations`.
    pub const QP_MAX_ITERATIONS: IntRange = IntRange::new(1, 1000);

    /// The terminal cost with its weight, or the problem of the pair (keyed
    /// `controller.nmpc.terminal_weight_flux`): the weight is required with
    /// `terminal_cost = "explicit"` (and must be in [`Self::TERMINAL_WEIGHT_FLUX`]), not
    /// allowed with `lqr`. The one place that decides what the pair means.
    pub fn terminal(&self) -> Result<Terminal, Problem> {
        let problem = |value: String, reason: String| Problem {
            key: "controller.nmpc.terminal_weight_flux".to_owned(),
            value,
            reason,
        };
        match (self.terminal_cost, self.terminal_weight_flux) {
            (TerminalCost::Explicit, Some(weight)) => Self::TERMINAL_WEIGHT_FLUX
                .check(weight)
                .map(|weight_flux| Terminal::Explicit { weight_flux })
                .map_err(|reason| problem(fmt_f64(weight), reason)),
            (TerminalCost::Explicit, None) => Err(problem(
                "(missing)".to_owned(),
                "required when controller.nmpc.terminal_cost = \"explicit\"".to_owned(),
            )),
            (TerminalCost::Lqr, Some(weight)) => Err(problem(
                fmt_f64(weight),
                "only allowed when controller.nmpc.terminal_cost = \"explicit\"".to_owned(),
            )),
            (TerminalCost::Lqr, None) => Ok(Terminal::Lqr),
        }
    }

    fn check(&self, checker: &mut Checker) {
        let mut s = checker.section("controller.nmpc");
        s.integer(
            "shooting_intervals",
            self.shooting_intervals as u64,
            Self::SHOOTING_INTERVALS,
        );
        s.real("horizon_s", self.horizon_s, Self::HORIZON_S);
        s.real(
            "stage_weight_flux",
            self.stage_weight_flux,
            Self::STAGE_WEIGHT,
        );
        s.real(
            "stage_weight_voltage",
            self.stage_weight_voltage,
            Self::STAGE_WEIGHT,
        );
        if let Err(problem) = self.terminal() {
            s.push(problem);
        }
        s.integer(
            "newton_max_iterations",
            self.newton_max_iterations as u64,
            Self::NEWTON_MAX_ITERATIONS,
        );
        s.real(
            "newton_tolerance",
            self.newton_tolerance,
            Self::NEWTON_TOLERANCE,
        );
        s.integer(
            "qp_max_iterations",
            self.qp_max_iterations as u64,
            Self::QP_MAX_ITERATIONS,
        );
    }
}

impl EkfConfig {
    /// Valid entries of `process_noise_diag`, `measurement_noise_diag` and
    /// `initial_covariance_diag`.
    pub const COVARIANCE_DIAG: RealRange = RealRange::Positive { max: 1e12 };

    fn check(&self, checker: &mut Checker) {
        let mut s = checker.section("controller.ekf");
        s.real_each(
            "process_noise_diag",
            &self.process_noise_diag,
            Self::COVARIANCE_DIAG,
        );
        s.real_each(
            "measurement_noise_diag",
            &self.measurement_noise_diag,
            Self::COVARIANCE_DIAG,
        );
        s.real_each(
            "initial_covariance_diag",
            &self.initial_covariance_diag,
            Self::COVARIANCE_DIAG,
        );
    }
}
