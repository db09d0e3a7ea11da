//! Everything a [`crate::Plant`] is built from, gathered from the run configuration and the
//! machine data file, and checked.

use rsm_config::{
    Config, DcLinkConfig, FluxInterpolation, Integrator, LoadMachineConfig, PlantConfig, RealRange,
    RunConfig, SensorsConfig, ShaftConfig, StartMode, VsiModel,
};
use rsm_machine::fem::{FemFluxMap, Interpolation, MachineData};
use rsm_machine::flux_model::CurrentBox;

use crate::error::PlantError;
use crate::pmsm::PmsmParams;
use crate::shaft::{FrictionTable, ShaftParams};

/// What turns the shaft.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ShaftMode {
    /// The load machine with its speed loop holds the speed against the RSM torque (the
    /// bench).
    LoadMachine,
    /// An ideal speed source: the shaft turns at the speed reference passed to each step;
    /// the load machine is switched off (open-loop model validation).
    SpeedSource,
}

/// The plant's parameters (all SI units).
#[derive(Clone, Debug, PartialEq)]
pub struct PlantParams {
    /// Control and PWM rate in Hz (`run.rate_hz`, 4000).
    pub rate_hz: f64,
    /// Largest integration step in s (`plant.internal_step_s`, 1e-5).
    pub internal_step_s: f64,
    /// Runge-Kutta method of each step (`plant.integrator`, Bogacki-Shampine).
    pub integrator: Integrator,
    /// Inverter model of the RSM.
    pub vsi: VsiModel,
    /// Dead time of the RSM inverter in s (switching model only).
    pub dead_time_s: f64,
    /// Whether the energy meters are integrated (`plant.energy_meters`, off).
    pub energy_meters: bool,
    /// RSM pole pairs (2).
    pub rsm_pole_pairs: f64,
    /// RSM stator resistance in ohm (0.45, the machine data's plant value).
    pub rsm_resistance_ohm: f64,
    /// The box of currents of the flux-map inverse (the FEM table range).
    pub current_box: CurrentBox,
    /// Load machine.
    pub pmsm: PmsmParams,
    /// Load-machine control.
    pub load_machine: LoadMachineConfig,
    /// DC link.
    pub dc_link: DcLinkConfig,
    /// Shaft.
    pub shaft: ShaftParams,
    /// Shaft drive.
    pub shaft_mode: ShaftMode,
    /// Initial mechanical speed in rad/s (with the ideal speed source: the speed until the
    /// first step sets it).
    pub start_speed_rad_s: f64,
    /// Initial mechanical angle in rad.
    pub start_angle_rad: f64,
    /// Sensors.
    pub sensors: SensorsConfig,
}

fn invalid(name: &'static str, reason: impl Into<String>) -> PlantError {
    PlantError::InvalidParameter {
        name,
        reason: reason.into(),
    }
}

/// A value of the machine data file that must be positive (its own check,
/// `rsm_machine::fem::MachineData::validate`, requires it; not a configuration key).
const MACHINE_DATA_POSITIVE: RealRange = RealRange::Positive { max: f64::MAX };

/// `value` in `range`, else the range's reason for `name`.
fn in_range(name: &'static str, value: f64, range: RealRange) -> Result<(), PlantError> {
    range
        .check(value)
        .map(|_| ())
        .map_err(|reason| PlantError::OutOfRange {
            name,
            value,
            reason,
        })
}

fn finite(name: &'static str, value: f64) -> Result<(), PlantError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(invalid(name, format!("{value} must be finite")))
    }
}

impl PlantParams {
    /// The parameters of `config` and `machine`, and the FEM flux map in the configured
    /// interpolation. `speed_rad_s` is the initial speed with `plant.start.mode = "at_speed"`
    /// (the scenario's speed reference; ignored at standstill) and always with the ideal
    /// speed source.
    pub fn from_config(
        config: &Config,
        machine: &MachineData,
        speed_rad_s: f64,
        shaft_mode: ShaftMode,
    ) -> Result<(Self, FemFluxMap), PlantError> {
        let plant = &config.plant;
        let interpolation = match plant.flux_interpolation {
            FluxInterpolation::Bilinear => Interpolation::Bilinear,
            FluxInterpolation::Smooth => Interpolation::Hermite,
        };
        let flux_map = FemFluxMap::from_machine_data(machine, interpolation);
        let pmsm_data = &machine.pmsm_load_machine;
        let friction = if plant.shaft.friction {
            Some(FrictionTable::new(
                machine.shaft.coupled_friction_speed_rad_s.clone(),
                machine.shaft.coupled_friction_nm.clone(),
            )?)
        } else {
            None
        };
        let start_speed_rad_s = match (shaft_mode, plant.start.mode) {
            (ShaftMode::SpeedSource, _) | (ShaftMode::LoadMachine, StartMode::AtSpeed) => {
                speed_rad_s
            }
            (ShaftMode::LoadMachine, StartMode::Standstill) => 0.0,
        };
        let params = Self {
            rate_hz: config.run.rate_hz,
            internal_step_s: plant.internal_step_s,
            integrator: plant.integrator,
            vsi: plant.vsi,
            dead_time_s: plant.dead_time_s,
            energy_meters: plant.energy_meters,
            rsm_pole_pairs: f64::from(machine.rsm.pole_pairs),
            rsm_resistance_ohm: machine.rsm.stator_resistance_ohm,
            current_box: flux_map.current_box(),
            pmsm: PmsmParams {
                pole_pairs: f64::from(pmsm_data.pole_pairs),
                stator_resistance_ohm: pmsm_data.stator_resistance_ohm,
                stator_inductance_h: pmsm_data.stator_inductance_h,
                pm_flux_wb: pmsm_data.permanent_magnet_flux_wb,
            },
            load_machine: plant.load_machine.clone(),
            dc_link: plant.dc_link.clone(),
            shaft: ShaftParams {
                inertia_kg_m2: plant
                    .shaft
                    .total_inertia_kg_m2
                    .unwrap_or(machine.shaft.total_inertia_kg_m2),
                friction,
            },
            shaft_mode,
            start_speed_rad_s,
            start_angle_rad: plant.start.rotor_angle_rad,
            sensors: plant.sensors.clone(),
        };
        params.validate()?;
        Ok((params, flux_map))
    }

    /// The control period in s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Checks ranges and consistency (the configuration checks them too, against the same
    /// constants of `rsm_config`; this guards parameters built by hand).
    pub fn validate(&self) -> Result<(), PlantError> {
        in_range("run.rate_hz", self.rate_hz, RunConfig::RATE_HZ)?;
        in_range(
            "plant.internal_step_s",
            self.internal_step_s,
            PlantConfig::INTERNAL_STEP_S,
        )?;
        if self.internal_step_s > self.period_s() * (1.0 + 1e-9) {
            return Err(invalid(
                "plant.internal_step_s",
                "must not exceed the control period",
            ));
        }
        in_range(
            "plant.dead_time_s",
            self.dead_time_s,
            PlantConfig::DEAD_TIME_S,
        )?;
        if self.dead_time_s >= 0.5 * self.period_s() {
            return Err(invalid(
                "plant.dead_time_s",
                format!("{} must be in [0, T/2)", self.dead_time_s),
            ));
        }
        in_range("rsm.pole_pairs", self.rsm_pole_pairs, MACHINE_DATA_POSITIVE)?;
        in_range(
            "rsm.stator_resistance_ohm",
            self.rsm_resistance_ohm,
            MACHINE_DATA_POSITIVE,
        )?;
        if !self.current_box.is_valid() {
            return Err(invalid("fem current grid", "the current box is not valid"));
        }
        in_range(
            "pmsm_load_machine.pole_pairs",
            self.pmsm.pole_pairs,
            MACHINE_DATA_POSITIVE,
        )?;
        in_range(
            "pmsm_load_machine.stator_resistance_ohm",
            self.pmsm.stator_resistance_ohm,
            MACHINE_DATA_POSITIVE,
        )?;
        in_range(
            "pmsm_load_machine.stator_inductance_h",
            self.pmsm.stator_inductance_h,
            MACHINE_DATA_POSITIVE,
        )?;
        finite(
            "pmsm_load_machine.permanent_magnet_flux_wb",
            self.pmsm.pm_flux_wb,
        )?;
        in_range(
            "plant.shaft.total_inertia_kg_m2",
            self.shaft.inertia_kg_m2,
            ShaftConfig::TOTAL_INERTIA_KG_M2,
        )?;
        in_range(
            "plant.dc_link.supply_voltage_v",
            self.dc_link.supply_voltage_v,
            DcLinkConfig::SUPPLY_VOLTAGE_V,
        )?;
        if !self.dc_link.ideal {
            in_range(
                "plant.dc_link.capacitance_f",
                self.dc_link.capacitance_f,
                DcLinkConfig::CAPACITANCE_F,
            )?;
            in_range(
                "plant.dc_link.source_resistance_ohm",
                self.dc_link.source_resistance_ohm,
                DcLinkConfig::SOURCE_RESISTANCE_OHM,
            )?;
            in_range(
                "plant.dc_link.initial_voltage_v",
                self.dc_link.initial_voltage_v,
                DcLinkConfig::INITIAL_VOLTAGE_V,
            )?;
        }
        finite("start speed", self.start_speed_rad_s)?;
        finite("plant.start.rotor_angle_rad", self.start_angle_rad)?;
        let lm = &self.load_machine;
        for (name, value, range) in [
            (
                "plant.load_machine.current_kp_v_per_a",
                lm.current_kp_v_per_a,
                LoadMachineConfig::CURRENT_KP_V_PER_A,
            ),
            (
                "plant.load_machine.current_ki_v_per_a_s",
                lm.current_ki_v_per_a_s,
                LoadMachineConfig::CURRENT_KI_V_PER_A_S,
            ),
            (
                "plant.load_machine.speed_kp_a_s_per_rad",
                lm.speed_kp_a_s_per_rad,
                LoadMachineConfig::SPEED_KP_A_S_PER_RAD,
            ),
            (
                "plant.load_machine.speed_ki_a_per_rad",
                lm.speed_ki_a_per_rad,
                LoadMachineConfig::SPEED_KI_A_PER_RAD,
            ),
            (
                "plant.load_machine.q_current_limit_a",
                lm.q_current_limit_a,
                LoadMachineConfig::Q_CURRENT_LIMIT_A,
            ),
            (
                "plant.load_machine.speed_ref_filter_time_constant_s",
                lm.speed_ref_filter_time_constant_s,
                LoadMachineConfig::FILTER_TIME_CONSTANT_S,
            ),
            (
                "plant.load_machine.speed_measurement_filter_time_constant_s",
                lm.speed_measurement_filter_time_constant_s,
                LoadMachineConfig::FILTER_TIME_CONSTANT_S,
            ),
            (
                "plant.load_machine.speed_feedback_filter_time_constant_s",
                lm.speed_feedback_filter_time_constant_s,
                LoadMachineConfig::FILTER_TIME_CONSTANT_S,
            ),
            (
                "plant.load_machine.feedforward_speed_filter_time_constant_s",
                lm.feedforward_speed_filter_time_constant_s,
                LoadMachineConfig::FILTER_TIME_CONSTANT_S,
            ),
            (
                "plant.load_machine.torque_feedforward_filter_time_constant_s",
                lm.torque_feedforward_filter_time_constant_s,
                LoadMachineConfig::FILTER_TIME_CONSTANT_S,
            ),
            (
                "plant.load_machine.feedforward_voltage_limit_v",
                lm.feedforward_voltage_limit_v,
                LoadMachineConfig::FEEDFORWARD_VOLTAGE_LIMIT_V,
            ),
        ] {
            in_range(name, value, range)?;
        }
        Ok(())
    }
}
