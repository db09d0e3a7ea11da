//! The stepping API: one call advances one control period.
//!
//! # Timing (eq. 11)
//!
//! The plant is the clock. Period `k` is `[k T_s, (k+1) T_s)`; at its start (the sampling
//! instant `t_k`) the measurement `m_k` is taken. The actuation the controller computes from
//! `m_k` is applied over period `k+1`, so the caller of [`Plant::step`] for period `k` passes
//! the actuation answering `m_{k-1}` (for period 0: the zero vector, e.g.
//! `Actuation::default()` with equal duties), and gets `m_{k+1}` back:
//!
//! ```text
//! let m0 = plant.sample();
//! let (m1, _) = plant.step(&zero_actuation, w_ref);      // a0 (from m0) is being computed
//! let (m2, _) = plant.step(&a0, w_ref);                   // a0 applied over period 1
//! ```
//!
//! The load machine's controller runs at every sampling instant with the speed reference
//! of the call and its voltage is applied one period later, as on the RSM side (both
//! interrupts are simultaneous, authors-simulation.md §3.1).
//!
//! # Inverter
//!
//! The actuation's duty cycles drive the RSM inverter:
//!
//! * average: leg voltages `duty * u_dc(t)` over the whole period, i.e. the period-average
//!   voltage of the duties at the instantaneous DC-link voltage (inside the hexagon by
//!   construction);
//! * switching: the centre-aligned 7-segment pattern of [`rsm_inverter::segments_from_duty`],
//!   leg voltages 0 or `u_dc(t)`, integrated piecewise between the exact switching instants.
//!   With a dead time `t_d`, each edge of a leg is delayed by `t_d` when the phase current
//!   at the edge flows through the diode that keeps the old level (rising edge delayed for
//!   `i > 0`, falling edge for `i < 0`); an edge delayed past the period end is cut at the
//!   end.
//!
//! Currents are sampled at the period boundary, in the middle of the `000` vector.

use nalgebra::{Vector2, Vector3};
use rsm_config::{Config, VsiModel};
use rsm_inverter::{abc_from_alpha_beta, alpha_beta_mean_from_duty};
use rsm_ipc::{Actuation, Measurement, PlantTruth};
use rsm_machine::FluxModel;
use rsm_machine::fem::{FemFluxMap, MachineData};

use crate::error::PlantError;
use crate::model::{
    Drive, Meters, Model, Outputs, RsmSource, ShaftDrive, State, StateView, VoltageIntegral,
    dynamic, initial_state, meter,
};
use crate::params::{PlantParams, ShaftMode};
use crate::pmsm::{DelayedInverter, PmsmCommand, PmsmController};
use crate::sensors::{Sensors, wrap_angle_rad};
use crate::switching::EdgeScheduler;

/// Time integrals of the power flows since t = 0, in J (integrated with the state when
/// `plant.energy_meters` is on).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EnergyMeters {
    /// Delivered by the supply into the DC link (at the capacitor node; with the ideal DC
    /// link: whatever both inverters draw).
    pub supply_j: f64,
    /// Drawn from the DC link by the RSM inverter (= `3/2 ∫ u . i dt` at the RSM terminals).
    pub rsm_dc_j: f64,
    /// RSM copper losses `3/2 ∫ R_s |i|^2 dt`.
    pub rsm_copper_j: f64,
    /// Mechanical work of the RSM torque `∫ m ω_m dt`.
    pub rsm_mechanical_j: f64,
    /// Drawn from the DC link by the load-machine inverter.
    pub pmsm_dc_j: f64,
    /// Load-machine copper losses.
    pub pmsm_copper_j: f64,
    /// Mechanical work of the load-machine torque.
    pub pmsm_mechanical_j: f64,
    /// Work of the friction torque (negative: dissipated).
    pub friction_j: f64,
}

/// Counters of conditions the plant handled but a user should know about.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Diagnostics {
    /// Flux-map inverse evaluations with the flux outside the map (current held at the
    /// table edge, ±40 A).
    pub out_of_map_evaluations: u64,
    /// Flux-map inverse evaluations that did not converge (best iterate used).
    pub inverse_failures: u64,
    /// Actuations with a non-finite duty cycle (the zero vector was applied instead).
    pub invalid_actuations: u64,
}

/// The plant state after one internal integration step (for validation and tests).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InternalSample {
    /// Simulated time in s.
    pub t_s: f64,
    /// RSM flux (d, q) in Wb.
    pub psi_dq_wb: Vector2<f64>,
    /// RSM current (d, q) in A.
    pub i_dq_a: Vector2<f64>,
    /// Mechanical speed in rad/s.
    pub omega_m_rad_s: f64,
    /// DC-link voltage in V.
    pub u_dc_v: f64,
    /// Energy meters (`None` unless `plant.energy_meters` is on).
    pub energy: Option<EnergyMeters>,
}

/// The bench emulator: RSM on a flux map (the FEM map by default), RSM inverter, DC link,
/// load machine with its control, shaft and sensors.
#[derive(Clone, Debug)]
pub struct Plant<M: FluxModel = FemFluxMap> {
    params: PlantParams,
    model: Model<M>,
    x: State,
    period_s: f64,
    /// Index of the current period.
    k: u64,
    /// Time into the current period in s.
    offset_s: f64,
    /// Whether the sampling-instant work of period `k` (load-machine control) is done.
    period_started: bool,
    pmsm: PmsmController,
    /// The load machine's inverter with its one period of delay.
    pmsm_inverter: DelayedInverter,
    pmsm_command: PmsmCommand,
    sensors: Sensors,
    u_applied_dq_v: Vector2<f64>,
    invalid_actuations: u64,
    /// The outputs at the current state once computed (at each sampling instant, for the
    /// measurement, the truth and the torque feed-forward); `None` after the state changed.
    outputs_now: Option<Outputs>,
}

/// Duty cycles checked: clamped to `[0, 1]`; `None` if any is not finite.
fn checked_duty(duty_abc: &[f64; 3]) -> Option<Vector3<f64>> {
    duty_abc
        .iter()
        .all(|d| d.is_finite())
        .then(|| Vector3::from_fn(|r, _| duty_abc[r].clamp(0.0, 1.0)))
}

impl Plant<FemFluxMap> {
    /// The bench of `config` and `machine` with the load machine holding the speed.
    /// `speed_rad_s` is the initial speed with `plant.start.mode = "at_speed"` (pass the
    /// scenario's speed reference; ignored at standstill).
    pub fn new(
        config: &Config,
        machine: &MachineData,
        speed_rad_s: f64,
    ) -> Result<Self, PlantError> {
        Self::with_shaft_mode(config, machine, speed_rad_s, ShaftMode::LoadMachine)
    }

    /// As [`Plant::new`] with a choice of shaft drive.
    pub fn with_shaft_mode(
        config: &Config,
        machine: &MachineData,
        speed_rad_s: f64,
        shaft_mode: ShaftMode,
    ) -> Result<Self, PlantError> {
        let (params, flux_map) =
            PlantParams::from_config(config, machine, speed_rad_s, shaft_mode)?;
        Self::from_params(params, flux_map)
    }
}

impl<M: FluxModel> Plant<M> {
    /// A plant from explicit parameters and any flux map.
    pub fn from_params(params: PlantParams, flux_map: M) -> Result<Self, PlantError> {
        params.validate()?;
        let period_s = params.period_s();
        let start_speed = params.start_speed_rad_s;
        let u_dc_start = if params.dc_link.ideal {
            params.dc_link.supply_voltage_v
        } else {
            params.dc_link.initial_voltage_v
        };
        let x = initial_state(start_speed, params.start_angle_rad, u_dc_start);
        let model = Model::new(
            flux_map,
            params.current_box,
            params.rsm_pole_pairs,
            params.rsm_resistance_ohm,
            params.pmsm,
            params.dc_link.clone(),
            params.shaft.clone(),
            params.internal_step_s,
            params.integrator,
            params.energy_meters,
            params.start_angle_rad,
        );
        let pmsm = PmsmController::new(params.pmsm, &params.load_machine, period_s, start_speed);
        let sensors = Sensors::new(&params.sensors);
        // With the at-speed start, the first load-machine command is applied at once.
        let pmsm_inverter =
            DelayedInverter::new(params.shaft_mode == ShaftMode::LoadMachine && start_speed != 0.0);
        Ok(Self {
            params,
            model,
            x,
            period_s,
            k: 0,
            offset_s: 0.0,
            period_started: false,
            pmsm,
            pmsm_inverter,
            pmsm_command: PmsmCommand::default(),
            sensors,
            u_applied_dq_v: Vector2::zeros(),
            invalid_actuations: 0,
            outputs_now: None,
        })
    }

    /// The parameters in use.
    pub fn params(&self) -> &PlantParams {
        &self.params
    }

    /// The RSM flux map in use.
    pub fn flux_map(&self) -> &M {
        &self.model.flux_map
    }

    /// The control period T_s in s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Simulated time in s.
    pub fn time_s(&self) -> f64 {
        self.k as f64 * self.period_s + self.offset_s
    }

    /// Index of the current period (the sequence number of the last sampling instant).
    pub fn period_index(&self) -> u64 {
        self.k
    }

    /// The energy meters, `None` unless `plant.energy_meters` is on.
    pub fn energy(&self) -> Option<EnergyMeters> {
        self.model.meters.as_ref().map(energy_of)
    }

    /// The diagnostic counters.
    pub fn diagnostics(&self) -> Diagnostics {
        Diagnostics {
            out_of_map_evaluations: self.model.out_of_map_count,
            inverse_failures: self.model.inverse_failure_count,
            invalid_actuations: self.invalid_actuations,
        }
    }

    /// The load machine's rotor-frame current in A.
    pub fn pmsm_current_dq_a(&self) -> Vector2<f64> {
        self.x.i_pmsm_dq_a()
    }

    /// The load machine controller's last decision (references and filtered speeds).
    pub fn pmsm_command(&self) -> PmsmCommand {
        self.pmsm_command
    }

    /// Switches the load machine's torque on (the default) or off, e.g. for a safe state
    /// with the RSM on the zero voltage vector. Off means zero-current control of the load
    /// machine's inverter: both current references 0 and the speed and current PI
    /// integrators reset, so its current and torque decay with the current loop's time
    /// constant `L / k_p` (0.5 ms with the authors' gains) after the usual period of delay
    /// (see [`crate::pmsm`], "Torque off", for why not pulse blocking); the shaft then
    /// coasts. Takes effect at the next sampling instant that starts a period: its command
    /// is applied over the period after it (eq. 11, as every load-machine command), so
    /// the torque starts to fall one period after the call. With
    /// [`ShaftMode::SpeedSource`] there is no load machine and this does nothing. No
    /// allocation.
    pub fn set_load_machine_enabled(&mut self, enabled: bool) {
        self.pmsm.set_torque_enabled(enabled);
    }

    /// Whether the load machine produces torque (see [`Plant::set_load_machine_enabled`]).
    pub fn load_machine_enabled(&self) -> bool {
        self.pmsm.torque_enabled()
    }

    /// The measurement of the sensors now (consumes noise; call it once for `m_0`).
    pub fn sample(&mut self) -> Measurement {
        let out = self.outputs();
        let i_ab = out.rsm_rotation.transform_vector(&out.i_rsm_dq_a);
        let reading = self.sensors.read(
            &abc_from_alpha_beta(&i_ab),
            self.x.theta_m_rad(),
            self.x.omega_m_rad_s(),
            self.x.u_dc_v(),
        );
        Measurement {
            seq: self.k,
            t_sample_ns: (self.time_s() * 1e9).round() as u64,
            i_abc_a: reading.i_abc_a,
            theta_m_rad: reading.theta_m_rad,
            omega_m_rad_s: reading.omega_m_rad_s,
            u_dc_v: reading.u_dc_v,
        }
    }

    /// The true state now (reading it does not change the simulation).
    pub fn truth(&self) -> PlantTruth {
        let out = self.outputs();
        PlantTruth {
            seq: self.k,
            t_s: self.time_s(),
            i_dq_a: [out.i_rsm_dq_a.x, out.i_rsm_dq_a.y],
            psi_dq_wb: self.x.psi_dq_wb().into(),
            torque_rsm_nm: out.torque_rsm_nm,
            torque_load_nm: match self.params.shaft_mode {
                ShaftMode::LoadMachine => out.torque_pmsm_nm,
                ShaftMode::SpeedSource => 0.0,
            },
            omega_m_rad_s: self.x.omega_m_rad_s(),
            theta_m_rad: wrap_angle_rad(self.x.theta_m_rad()),
            u_dc_v: self.x.u_dc_v(),
            u_applied_dq_v: [self.u_applied_dq_v.x, self.u_applied_dq_v.y],
        }
    }

    /// One control period (the rest of the current one, if an earlier
    /// [`Plant::advance_dq_voltage`] stopped inside a period) with the RSM inverter driven by
    /// `actuation.duty_abc`; `speed_ref_rad_s` is the load machine's speed reference (or
    /// the speed of the ideal speed source). Returns the measurement and the truth at the
    /// next sampling instant. No allocation.
    pub fn step(
        &mut self,
        actuation: &Actuation,
        speed_ref_rad_s: f64,
    ) -> (Measurement, PlantTruth) {
        self.step_inner(actuation, speed_ref_rad_s, None)
    }

    /// As [`Plant::step`], calling `observer` after every internal integration step.
    pub fn step_observed(
        &mut self,
        actuation: &Actuation,
        speed_ref_rad_s: f64,
        observer: &mut dyn FnMut(&InternalSample),
    ) -> (Measurement, PlantTruth) {
        self.step_inner(actuation, speed_ref_rad_s, Some(observer))
    }

    /// Integrates `duration_s` with the rotor-frame voltage `u_dq_v` applied directly to the
    /// RSM (no inverter, no DC-link current: the open-loop driver's ideal source). Crosses
    /// sampling instants as needed (the load machine's control runs at each). A duration
    /// that is not finite and positive does nothing.
    pub fn advance_dq_voltage(
        &mut self,
        u_dq_v: &Vector2<f64>,
        duration_s: f64,
        speed_ref_rad_s: f64,
    ) {
        if !duration_s.is_finite() {
            return;
        }
        let mut remaining = duration_s;
        while remaining > 0.0 {
            self.begin_period(speed_ref_rad_s);
            let chunk = remaining.min(self.period_s - self.offset_s);
            let drive = self.drive(RsmSource::DirectDq(*u_dq_v), speed_ref_rad_s);
            self.integrate(chunk, &drive, &mut None);
            remaining -= chunk;
            self.offset_s += chunk;
            if self.offset_s >= self.period_s * (1.0 - 1e-12) {
                self.end_period();
            }
        }
    }

    fn step_inner(
        &mut self,
        actuation: &Actuation,
        speed_ref_rad_s: f64,
        mut observer: Option<&mut dyn FnMut(&InternalSample)>,
    ) -> (Measurement, PlantTruth) {
        self.begin_period(speed_ref_rad_s);
        let duty = checked_duty(&actuation.duty_abc).unwrap_or_else(|| {
            self.invalid_actuations += 1;
            Vector3::zeros()
        });
        match self.params.vsi {
            VsiModel::Average => {
                let leg_ab = alpha_beta_mean_from_duty(&duty, 1.0);
                let drive = self.drive(RsmSource::Legs(leg_ab), speed_ref_rad_s);
                self.integrate(self.period_s - self.offset_s, &drive, &mut observer);
            }
            VsiModel::Switching => self.switching_period(&duty, speed_ref_rad_s, &mut observer),
        }
        self.end_period();
        (self.sample(), self.truth())
    }

    /// Work at the sampling instant of period `k`, once: the load machine's control.
    fn begin_period(&mut self, speed_ref_rad_s: f64) {
        if self.period_started {
            return;
        }
        self.period_started = true;
        if self.params.shaft_mode == ShaftMode::SpeedSource {
            return;
        }
        let i = self.pmsm_current_dq_a();
        let u_dc = self.x.u_dc_v();
        // The shaft torque sensor reads the RSM air-gap torque (the sensor's share of the
        // inertia neglected); only the torque feed-forward uses it.
        let torque_measured_nm = if self.pmsm.torque_feedforward() {
            self.outputs().torque_rsm_nm
        } else {
            0.0
        };
        self.pmsm_command = self.pmsm.update(
            &i,
            self.x.theta_m_rad(),
            self.x.omega_m_rad_s(),
            speed_ref_rad_s,
            u_dc,
            torque_measured_nm,
        );
        self.pmsm_inverter
            .command(&self.pmsm_command.u_alpha_beta_v, u_dc);
    }

    /// Closes period `k` at its end: the period-average applied voltage, the next period,
    /// the angle caches re-based at the sampling instant (before anything reads the angle
    /// there) and the outputs at it (for the measurement, the truth and the next period's
    /// torque feed-forward).
    fn end_period(&mut self) {
        self.u_applied_dq_v = self.x.u_integral_dq_v_s() / self.period_s;
        self.x.reset_u_integral();
        self.k += 1;
        self.offset_s = 0.0;
        self.period_started = false;
        self.model.rebase_angles(self.x.theta_m_rad());
        self.outputs_now = Some(self.model.outputs_peek(&dynamic(&self.x)));
    }

    /// Current, torques and rotation at the current state (computed once per state;
    /// reading them does not change the simulation).
    fn outputs(&self) -> Outputs {
        self.outputs_now
            .unwrap_or_else(|| self.model.outputs_peek(&dynamic(&self.x)))
    }

    fn drive(&self, rsm: RsmSource, speed_ref_rad_s: f64) -> Drive {
        Drive {
            rsm,
            pmsm_leg_ab_per_v: self.pmsm_inverter.applied_ab_per_v(),
            shaft: match self.params.shaft_mode {
                ShaftMode::LoadMachine => ShaftDrive::Free,
                ShaftMode::SpeedSource => ShaftDrive::Held(speed_ref_rad_s),
            },
        }
    }

    /// Integrates `duration_s` from the current offset (does not move the offset).
    fn integrate(
        &mut self,
        duration_s: f64,
        drive: &Drive,
        observer: &mut Option<&mut dyn FnMut(&InternalSample)>,
    ) {
        let t0 = self.time_s();
        self.outputs_now = None;
        match observer {
            None => self
                .model
                .advance(&mut self.x, duration_s, drive, &mut |_, _, _| {}),
            Some(observe) => {
                self.model
                    .advance(&mut self.x, duration_s, drive, &mut |model, t, state| {
                        let psi = state.psi_dq_wb();
                        (*observe)(&InternalSample {
                            t_s: t0 + t,
                            psi_dq_wb: psi,
                            i_dq_a: model.rsm_current_peek_a(&psi),
                            omega_m_rad_s: state.omega_m_rad_s(),
                            u_dc_v: state.u_dc_v(),
                            energy: model.meters.as_ref().map(energy_of),
                        });
                    })
            }
        }
    }

    /// The switching model over the rest of the current period.
    fn switching_period(
        &mut self,
        duty: &Vector3<f64>,
        speed_ref_rad_s: f64,
        observer: &mut Option<&mut dyn FnMut(&InternalSample)>,
    ) {
        let period = self.period_s;
        let mut edges = EdgeScheduler::new(duty, period, self.params.dead_time_s, self.offset_s);
        loop {
            let t_next = edges.next_time_s();
            let legs = edges.legs();
            let leg_ab = alpha_beta_mean_from_duty(
                &Vector3::from_fn(|r, _| if legs[r] { 1.0 } else { 0.0 }),
                1.0,
            );
            let drive = self.drive(RsmSource::Legs(leg_ab), speed_ref_rad_s);
            self.integrate(t_next - self.offset_s, &drive, observer);
            self.offset_s = t_next;
            if t_next >= period {
                break;
            }
            edges.cross(t_next, || self.phase_currents_a());
        }
    }

    /// The RSM phase currents now.
    fn phase_currents_a(&self) -> Vector3<f64> {
        let out = self.outputs();
        abc_from_alpha_beta(&out.rsm_rotation.transform_vector(&out.i_rsm_dq_a))
    }
}

fn energy_of(meters: &Meters) -> EnergyMeters {
    EnergyMeters {
        supply_j: meters[meter::SUPPLY],
        rsm_dc_j: meters[meter::RSM_DC],
        rsm_copper_j: meters[meter::RSM_COPPER],
        rsm_mechanical_j: meters[meter::RSM_MECHANICAL],
        pmsm_dc_j: meters[meter::PMSM_DC],
        pmsm_copper_j: meters[meter::PMSM_COPPER],
        pmsm_mechanical_j: meters[meter::PMSM_MECHANICAL],
        friction_j: meters[meter::FRICTION],
    }
}
