//! `[plant]`: the plant emulator (RSM on the FEM map, VSI, DC link, PMSM load machine,
//! shaft, sensors). Parameter values from authors-simulation §3.

use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::range::RealRange;

/// Model of the two-level voltage-source inverter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VsiModel {
    /// The period-average voltage of the duty cycles (fast variant, authors-simulation §5.3 item 1).
    Average,
    /// The 7-segment switching pattern with its switching instants (as the authors' model).
    Switching,
}

/// Interpolation of the FEM flux maps in the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FluxInterpolation {
    /// Bilinear, inverted by inverse-bilinear interpolation (as the authors, §3.3).
    Bilinear,
    /// C1-smooth interpolation of the same grid.
    Smooth,
}

/// Fixed-step integrator of the plant's ODE (flux, load-machine current, shaft, DC link).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// Bogacki-Shampine, third order, three stages per step: Simulink's fixed-step `ode3`,
    /// the authors' solver (authors-simulation §1.1).
    BogackiShampine,
    /// Classical Runge-Kutta, fourth order, four stages per step (for verification: the
    /// fine reference of the accuracy tests).
    Rk4,
    /// Dormand-Prince 5(4), fifth order, six stages per step (Simulink's fixed-step
    /// `ode5`).
    DormandPrince5,
}

/// Initial state of the test bench.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartMode {
    /// Shaft at rest, all states zero; the load machine spins the rig up (authors §1.1).
    Standstill,
    /// Shaft already at the scenario's speed reference, load-machine loops in steady state.
    AtSpeed,
}

/// `[plant]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// Inverter model. Default `average`.
    pub vsi: VsiModel,
    /// Flux-map interpolation. Default `bilinear` (as the authors).
    pub flux_interpolation: FluxInterpolation,
    /// Fixed integration step in s, in (0, 1e-3] ([`PlantConfig::INTERNAL_STEP_S`]); must divide the PWM period 1/`run.rate_hz`
    /// into a whole number of steps, or be at least the period (one step per period). The
    /// plant splits every interval of constant inverter state into equal steps of at most
    /// this (the switching model's switching instants stay exact). Default 250e-6 (one step
    /// per 250 us period): with `dormand_prince5` the cheapest choice that keeps the average
    /// model within 1 mA (phase currents) and 0.01 N*m of classical RK4 at 1 us over
    /// paper-157 from standstill (issue 12; measured 0.26 mA, 0.0005 N*m:
    /// `plant-sim/tests/default_accuracy.rs`). The authors' solver is 1e-5 with
    /// `bogacki_shampine` (h = 10 us, 25 steps per period, Simulink's ode3).
    pub internal_step_s: f64,
    /// Integrator of the fixed step. Default `dormand_prince5` (see `internal_step_s`); the
    /// authors' is `bogacki_shampine` (ode3) at 1e-5.
    pub integrator: Integrator,
    /// Inverter dead time in s, in [0, 1e-4] ([`PlantConfig::DEAD_TIME_S`]) and below half the PWM period. Default 0 (authors: none).
    pub dead_time_s: f64,
    /// Integrate the energy meters (time integrals of the supply, inverter, copper-loss and
    /// mechanical power flows) with the state, for power-balance checks. They do not feed
    /// back into the model; off, the period costs about 12 % less. Default `false`.
    pub energy_meters: bool,
    /// `[plant.dc_link]`.
    pub dc_link: DcLinkConfig,
    /// `[plant.load_machine]`.
    pub load_machine: LoadMachineConfig,
    /// `[plant.shaft]`.
    pub shaft: ShaftConfig,
    /// `[plant.start]`.
    pub start: StartConfig,
    /// `[plant.sensors]`.
    pub sensors: SensorsConfig,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            vsi: VsiModel::Average,
            flux_interpolation: FluxInterpolation::Bilinear,
            internal_step_s: 250e-6,
            integrator: Integrator::DormandPrince5,
            dead_time_s: 0.0,
            energy_meters: false,
            dc_link: DcLinkConfig::default(),
            load_machine: LoadMachineConfig::default(),
            shaft: ShaftConfig::default(),
            start: StartConfig::default(),
            sensors: SensorsConfig::default(),
        }
    }
}

/// `[plant.dc_link]`: supply of the back-to-back inverter pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DcLinkConfig {
    /// `true`: constant DC-link voltage `supply_voltage_v` (authors §3.2). `false`: a
    /// capacitor fed from `supply_voltage_v` through `source_resistance_ohm`, loaded by
    /// both inverters. Default `true`.
    pub ideal: bool,
    /// Supply (source) voltage in V, in (0, 2000] ([`DcLinkConfig::SUPPLY_VOLTAGE_V`]). Default 556.
    pub supply_voltage_v: f64,
    /// DC-link capacitance in F, in (0, 10] ([`DcLinkConfig::CAPACITANCE_F`]). Default 1.1e-3 (an assumption for a 22 kW
    /// back-to-back pair; the authors do not model it). Used when `ideal = false`.
    pub capacitance_f: f64,
    /// Source resistance in ohm, in (0, 1000] ([`DcLinkConfig::SOURCE_RESISTANCE_OHM`]). Default 0.5 (an assumption). Used when `ideal = false`.
    pub source_resistance_ohm: f64,
    /// Capacitor voltage at t = 0 in V, in [0, 2000] ([`DcLinkConfig::INITIAL_VOLTAGE_V`]). Default 556. Used when `ideal = false`.
    pub initial_voltage_v: f64,
}

impl Default for DcLinkConfig {
    fn default() -> Self {
        Self {
            ideal: true,
            supply_voltage_v: 556.0,
            capacitance_f: 1.1e-3,
            source_resistance_ohm: 0.5,
            initial_voltage_v: 556.0,
        }
    }
}

/// `[plant.load_machine]`: the PMSM's control (authors §3.6). Its electrical parameters
/// come from the machine data file. All filters are Tustin first-order with one sample of
/// output delay, time constant 0 = no filter; each time constant in
/// [`LoadMachineConfig::FILTER_TIME_CONSTANT_S`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoadMachineConfig {
    /// Current PI proportional gain in V/A, in (0, 1e4] ([`LoadMachineConfig::CURRENT_KP_V_PER_A`]). Default 6.7.
    pub current_kp_v_per_a: f64,
    /// Current PI integral gain in V/(A s), in [0, 1e7] ([`LoadMachineConfig::CURRENT_KI_V_PER_A_S`]). Default 300.
    pub current_ki_v_per_a_s: f64,
    /// Speed PI proportional gain in A s/rad (q current per mechanical speed error), in (0, 1e4]
    /// ([`LoadMachineConfig::SPEED_KP_A_S_PER_RAD`]). Default 1.54.
    pub speed_kp_a_s_per_rad: f64,
    /// Speed PI integral gain in A/rad, in [0, 1e7] ([`LoadMachineConfig::SPEED_KI_A_PER_RAD`]). Default 15.4.
    pub speed_ki_a_per_rad: f64,
    /// Limit of the q-current reference in A, in (0, 1e4] ([`LoadMachineConfig::Q_CURRENT_LIMIT_A`]). Default 56 (1.2 x rated 46.67 A).
    pub q_current_limit_a: f64,
    /// Speed-reference filter time constant in s, in [0, 10]. Default 0.025 (LPF1).
    pub speed_ref_filter_time_constant_s: f64,
    /// First speed-measurement filter (LPF4, on n_p * omega_m, shared by the speed
    /// feedback and the feed-forward) in s, in [0, 10]. Default 0.008.
    pub speed_measurement_filter_time_constant_s: f64,
    /// Second filter of the speed feedback (LPF2, after LPF4) in s, in [0, 10]. Default 0.005.
    /// The notes give "5 ms and 8 ms" for LPF2(LPF4(.)) without saying which is which; in
    /// series the speed feedback does not depend on the order, the feed-forward does.
    pub speed_feedback_filter_time_constant_s: f64,
    /// Filter of the feed-forward electrical speed (LPF3, after LPF4) in s, in [0, 10]. Default 0.0025.
    pub feedforward_speed_filter_time_constant_s: f64,
    /// Saturation of each dq component of the feed-forward voltage in V, in (0, 1e4]
    /// ([`LoadMachineConfig::FEEDFORWARD_VOLTAGE_LIMIT_V`]). Default 350.
    pub feedforward_voltage_limit_v: f64,
    /// Load-torque feed-forward from the shaft torque sensor (the bench's DR2212): when
    /// `true` the q-current reference gets `-m_rsm_measured / k_t` added (`k_t = 3/2 n_p
    /// psi_PM`), so the load machine answers an RSM torque step without waiting for the
    /// speed error. Not in the authors' simulation (their speed loop alone lets the
    /// 58 N*m step take the speed from 157 to about 178 rad/s). Default `false` (the
    /// authors' loop exactly); `true` holds the speed within 1 %.
    pub torque_feedforward: bool,
    /// Filter of the measured torque of the feed-forward in s, in [0, 10] (a Tustin
    /// first-order filter with one sample of output delay, as LPF1-4; 0 = the measurement
    /// as sampled). Default 0 (an ideal sensor, as all sensors by default).
    pub torque_feedforward_filter_time_constant_s: f64,
}

impl Default for LoadMachineConfig {
    fn default() -> Self {
        Self {
            current_kp_v_per_a: 6.7,
            current_ki_v_per_a_s: 300.0,
            speed_kp_a_s_per_rad: 1.54,
            speed_ki_a_per_rad: 15.4,
            q_current_limit_a: 56.0,
            speed_ref_filter_time_constant_s: 0.025,
            speed_measurement_filter_time_constant_s: 0.008,
            speed_feedback_filter_time_constant_s: 0.005,
            feedforward_speed_filter_time_constant_s: 0.0025,
            feedforward_voltage_limit_v: 350.0,
            torque_feedforward: false,
            torque_feedforward_filter_time_constant_s: 0.0,
        }
    }
}

/// `[plant.shaft]`: the rigid shaft of RSM and PMSM (authors §3.7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ShaftConfig {
    /// Apply the coupled friction table of the machine data file. Default `false` (authors:
    /// friction disabled).
    pub friction: bool,
    /// Total inertia in kg m^2, in (0, 100] ([`ShaftConfig::TOTAL_INERTIA_KG_M2`]). Absent (default): the machine data file's
    /// `shaft.total_inertia_kg_m2` (0.0352 = 0.0189 + 0.0163).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub total_inertia_kg_m2: Option<f64>,
}

/// `[plant.start]`: initial state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StartConfig {
    /// Default `standstill` (the authors' spin-up during the first torque segment).
    pub mode: StartMode,
    /// Initial mechanical rotor angle in rad, in [0, 2 pi). Default 0 (authors).
    pub rotor_angle_rad: f64,
}

impl Default for StartConfig {
    fn default() -> Self {
        Self {
            mode: StartMode::Standstill,
            rotor_angle_rad: 0.0,
        }
    }
}

/// `[plant.sensors]`: measurement errors of the I/O boundary. Every value 0 = ideal
/// (authors §3.8: ideal sensors).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SensorsConfig {
    /// Relative gain error of the phase-current channels (a, b, c), each in [-0.5, 0.5]:
    /// measured = (1 + gain_error) * true + offset + noise, then quantised.
    pub current_gain_error: [f64; 3],
    /// Offset of the phase-current channels (a, b, c) in A, each in [-100, 100].
    pub current_offset_a: [f64; 3],
    /// Standard deviation of the Gaussian current noise in A, in [0, 100].
    pub current_noise_std_a: f64,
    /// Current quantisation step (ADC LSB) in A, in [0, 10]; 0 = no quantisation.
    pub current_lsb_a: f64,
    /// Encoder angle resolution in rad, in [0, 1]; 0 = ideal. The bench encoder has
    /// 2 pi/2048 = 0.0030679615757712823 (machine data `test_bench.encoder_resolution_rad`).
    pub encoder_resolution_rad: f64,
    /// Encoder mounting offset (measured minus true mechanical angle) in rad, in [-pi, pi].
    pub encoder_offset_rad: f64,
    /// Standard deviation of the Gaussian noise on the measured speed in rad/s, in [0, 1000].
    pub speed_noise_std_rad_s: f64,
    /// Standard deviation of the Gaussian DC-link voltage noise in V, in [0, 1000].
    pub dc_link_noise_std_v: f64,
    /// DC-link voltage quantisation step in V, in [0, 100]; 0 = no quantisation.
    pub dc_link_lsb_v: f64,
    /// Seed of the noise generator (any integer in [0, 2^63 - 1]): same seed, same noise.
    pub seed: u64,
}

impl PlantConfig {
    /// Makes `internal_step_s` divide `period_s`: the largest step not above the configured
    /// one with a whole number of steps per period (at least one). A non-positive step, or
    /// a period that is not finite and positive, is left for the checks to report.
    pub fn fit_internal_step(&mut self, period_s: f64) {
        let step_s = self.internal_step_s;
        if step_s > 0.0 && period_s.is_finite() && period_s > 0.0 {
            let steps = (period_s / step_s * (1.0 - 1e-12)).ceil().max(1.0);
            self.internal_step_s = period_s / steps;
        }
    }

    /// Valid `internal_step_s` (it must also divide the PWM period, see the field).
    pub const INTERNAL_STEP_S: RealRange = RealRange::Positive { max: 1e-3 };
    /// Valid `dead_time_s` (it must also be below half the PWM period).
    pub const DEAD_TIME_S: RealRange = RealRange::NonNegative { max: 1e-4 };

    /// Range checks of `[plant]` and its subsections; `pwm_period_s` = 1/`run.rate_hz`.
    pub(crate) fn check(&self, checker: &mut Checker, pwm_period_s: f64) {
        let mut s = checker.section("plant");
        s.real(
            "internal_step_s",
            self.internal_step_s,
            Self::INTERNAL_STEP_S,
        );
        s.real("dead_time_s", self.dead_time_s, Self::DEAD_TIME_S);
        if pwm_period_s.is_finite() && pwm_period_s > 0.0 {
            let steps = pwm_period_s / self.internal_step_s;
            // A step of at least the period is one step per period.
            if self.internal_step_s > 0.0
                && self.internal_step_s.is_finite()
                && steps >= 1.0 - 1e-6
                && (steps - steps.round()).abs() > 1e-6 * steps
            {
                s.problem(
                    "internal_step_s",
                    self.internal_step_s,
                    format!(
                        "must divide the PWM period 1/run.rate_hz = {pwm_period_s} s into a whole number of steps (or be at least the period)"
                    ),
                );
            }
            if self.dead_time_s >= 0.5 * pwm_period_s {
                s.problem(
                    "dead_time_s",
                    self.dead_time_s,
                    format!("must be below half the PWM period ({pwm_period_s} s)"),
                );
            }
        }
        self.dc_link.check(checker);
        self.load_machine.check(checker);
        self.shaft.check(checker);
        self.start.check(checker);
        self.sensors.check(checker);
    }
}

impl DcLinkConfig {
    /// Valid `supply_voltage_v`.
    pub const SUPPLY_VOLTAGE_V: RealRange = RealRange::Positive { max: 2000.0 };
    /// Valid `capacitance_f`.
    pub const CAPACITANCE_F: RealRange = RealRange::Positive { max: 10.0 };
    /// Valid `source_resistance_ohm`.
    pub const SOURCE_RESISTANCE_OHM: RealRange = RealRange::Positive { max: 1000.0 };
    /// Valid `initial_voltage_v`.
    pub const INITIAL_VOLTAGE_V: RealRange = RealRange::NonNegative { max: 2000.0 };

    fn check(&self, checker: &mut Checker) {
        let mut s = checker.section("plant.dc_link");
        s.real(
            "supply_voltage_v",
            self.supply_voltage_v,
            Self::SUPPLY_VOLTAGE_V,
        );
        s.real("capacitance_f", self.capacitance_f, Self::CAPACITANCE_F);
        s.real(
            "source_resistance_ohm",
            self.source_resistance_ohm,
            Self::SOURCE_RESISTANCE_OHM,
        );
        s.real(
            "initial_voltage_v",
            self.initial_voltage_v,
            Self::INITIAL_VOLTAGE_V,
        );
    }
}

impl LoadMachineConfig {
    /// Valid `current_kp_v_per_a`.
    pub const CURRENT_KP_V_PER_A: RealRange = RealRange::Positive { max: 1e4 };
    /// Valid `current_ki_v_per_a_s`.
    pub const CURRENT_KI_V_PER_A_S: RealRange = RealRange::NonNegative { max: 1e7 };
    /// Valid `speed_kp_a_s_per_rad`.
    pub const SPEED_KP_A_S_PER_RAD: RealRange = RealRange::Positive { max: 1e4 };
    /// Valid `speed_ki_a_per_rad`.
    pub const SPEED_KI_A_PER_RAD: RealRange = RealRange::NonNegative { max: 1e7 };
    /// Valid `q_current_limit_a`.
    pub const Q_CURRENT_LIMIT_A: RealRange = RealRange::Positive { max: 1e4 };
    /// Valid time constant of each filter (the `*_filter_time_constant_s` keys).
    pub const FILTER_TIME_CONSTANT_S: RealRange = RealRange::NonNegative { max: 10.0 };
    /// Valid `feedforward_voltage_limit_v`.
    pub const FEEDFORWARD_VOLTAGE_LIMIT_V: RealRange = RealRange::Positive { max: 1e4 };

    fn check(&self, checker: &mut Checker) {
        let mut s = checker.section("plant.load_machine");
        s.real(
            "current_kp_v_per_a",
            self.current_kp_v_per_a,
            Self::CURRENT_KP_V_PER_A,
        );
        s.real(
            "current_ki_v_per_a_s",
            self.current_ki_v_per_a_s,
            Self::CURRENT_KI_V_PER_A_S,
        );
        s.real(
            "speed_kp_a_s_per_rad",
            self.speed_kp_a_s_per_rad,
            Self::SPEED_KP_A_S_PER_RAD,
        );
        s.real(
            "speed_ki_a_per_rad",
            self.speed_ki_a_per_rad,
            Self::SPEED_KI_A_PER_RAD,
        );
        s.real(
            "q_current_limit_a",
            self.q_current_limit_a,
            Self::Q_CURRENT_LIMIT_A,
        );
        for (name, value) in [
            (
                "speed_ref_filter_time_constant_s",
                self.speed_ref_filter_time_constant_s,
            ),
            (
                "speed_measurement_filter_time_constant_s",
                self.speed_measurement_filter_time_constant_s,
            ),
            (
                "speed_feedback_filter_time_constant_s",
                self.speed_feedback_filter_time_constant_s,
            ),
            (
                "feedforward_speed_filter_time_constant_s",
                self.feedforward_speed_filter_time_constant_s,
            ),
            (
                "torque_feedforward_filter_time_constant_s",
                self.torque_feedforward_filter_time_constant_s,
            ),
        ] {
            s.real(name, value, Self::FILTER_TIME_CONSTANT_S);
        }
        s.real(
            "feedforward_voltage_limit_v",
            self.feedforward_voltage_limit_v,
            Self::FEEDFORWARD_VOLTAGE_LIMIT_V,
        );
    }
}

impl ShaftConfig {
    /// Valid `total_inertia_kg_m2`.
    pub const TOTAL_INERTIA_KG_M2: RealRange = RealRange::Positive { max: 100.0 };

    fn check(&self, checker: &mut Checker) {
        if let Some(inertia) = self.total_inertia_kg_m2 {
            checker.section("plant.shaft").real(
                "total_inertia_kg_m2",
                inertia,
                Self::TOTAL_INERTIA_KG_M2,
            );
        }
    }
}

impl StartConfig {
    fn check(&self, checker: &mut Checker) {
        let mut s = checker.section("plant.start");
        if !self.rotor_angle_rad.is_finite() {
            s.problem(
                "rotor_angle_rad",
                crate::check::fmt_f64(self.rotor_angle_rad),
                "must be a finite number",
            );
        } else if !(0.0..std::f64::consts::TAU).contains(&self.rotor_angle_rad) {
            s.problem(
                "rotor_angle_rad",
                self.rotor_angle_rad,
                "must be in [0, 2 pi)",
            );
        }
    }
}

impl SensorsConfig {
    fn check(&self, checker: &mut Checker) {
        let mut s = checker.section("plant.sensors");
        s.range_each("current_gain_error", &self.current_gain_error, -0.5, 0.5);
        s.range_each("current_offset_a", &self.current_offset_a, -100.0, 100.0);
        s.non_negative("current_noise_std_a", self.current_noise_std_a, 100.0);
        s.non_negative("current_lsb_a", self.current_lsb_a, 10.0);
        s.non_negative("encoder_resolution_rad", self.encoder_resolution_rad, 1.0);
        s.range(
            "encoder_offset_rad",
            self.encoder_offset_rad,
            -std::f64::consts::PI,
            std::f64::consts::PI,
        );
        s.non_negative("speed_noise_std_rad_s", self.speed_noise_std_rad_s, 1000.0);
        s.non_negative("dc_link_noise_std_v", self.dc_link_noise_std_v, 1000.0);
        s.non_negative("dc_link_lsb_v", self.dc_link_lsb_v, 100.0);
        if self.seed > i64::MAX as u64 {
            s.problem("seed", self.seed, "must be <= 2^63 - 1 (a TOML integer)");
        }
    }
}
