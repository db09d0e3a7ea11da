//! Current controllers of the RSM: the RTI NMPC with EKF and MTPA references, and the
//! gain-scheduled PI baseline.
//!
//! - [`actuation`]: the measured current in the rotor frame and the output stage (angle
//!   advance, SVM) shared by both controllers.
//! - [`collocation`]: one Gauss-Legendre (order 2) step of the flux DAE (eq. 3) with its
//!   sensitivities.
//! - [`ekf`]: the offset-free EKF of eqs. 17-18.
//! - [`nmpc`]: the NMPC of eq. 14 by the real-time iteration (OCP, condensing, LQR terminal
//!   cost, RTI preparation/feedback).
//! - [`nmpc_controller`]: the NMPC current controller (EKF + references + RTI).
//! - [`pi`]: the gain-scheduled PI baseline (authors-simulation §2).
//! - [`qp`]: the warm-started dense dual active-set QP solver of the condensed NMPC problem.
//! - [`references`]: MTPA current, flux and steady-state voltage references; the encoder's
//!   electrical angle and speed.
//!
//! Both controllers implement [`CurrentController`].

pub mod actuation;
pub mod collocation;
pub mod ekf;
pub mod nmpc;
pub mod nmpc_controller;
pub mod pi;
pub mod qp;
pub mod references;

use rsm_config::{Config, ControllerKind};
use rsm_ipc::{Actuation, ControllerState, Measurement, Setpoint};
use rsm_machine::fem::{FemFluxMap, Interpolation, MachineData};
use rsm_machine::greybox::{GreyBoxFile, GreyBoxFileError};
use rsm_machine::mtpa::{MtpaError, MtpaTable};

use crate::collocation::{CollocationSetupError, Gl2Integrator};
use crate::ekf::{Ekf, EkfSetupError};
use crate::nmpc::{NmpcError, NmpcSettings, RtiSolver};
use crate::nmpc_controller::NmpcController;
use crate::pi::{PiController, PiGains, PiLaw, PiSchedule, PiSetupError};
use crate::references::{ReferenceGenerator, ReferenceSetupError, SpeedFilter};

/// A current controller: measurement and setpoint of sample k in, the actuation for period
/// k+1 (eq. 11) and telemetry out.
///
/// [`CurrentController::feedback`] is the time-critical part (send its actuation at once);
/// [`CurrentController::prepare`] runs after the actuation is sent (the RTI preparation of
/// the next sample; nothing for the PI). Neither allocates; both are deterministic: the
/// same sequence of inputs gives the same bits in every field except the stage durations.
pub trait CurrentController {
    /// Sample k: estimate, compute and return the actuation and the telemetry. The
    /// actuation's `t_ctrl_rx_ns`/`t_ctrl_tx_ns` are left at 0 for the transport to fill.
    fn feedback(
        &mut self,
        measurement: &Measurement,
        setpoint: &Setpoint,
    ) -> (Actuation, ControllerState);

    /// Prepare the next sample (after the actuation has been sent).
    fn prepare(&mut self);

    /// [`CurrentController::feedback`] then [`CurrentController::prepare`].
    fn step(
        &mut self,
        measurement: &Measurement,
        setpoint: &Setpoint,
    ) -> (Actuation, ControllerState) {
        let out = self.feedback(measurement, setpoint);
        self.prepare();
        out
    }

    /// Back to the initial state (as constructed). Not for the real-time path (the NMPC
    /// restores a copy of its initial solver, which allocates).
    fn reset(&mut self);
}

/// Why a controller could not be built from the configuration and the machine data.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// The MTPA table could not be computed on the FEM map.
    #[error("MTPA table (controller.references): {0}")]
    Mtpa(#[from] MtpaError),
    /// A PI parameter is invalid.
    #[error(transparent)]
    Pi(#[from] PiSetupError),
    /// A reference or speed-filter parameter is invalid.
    #[error(transparent)]
    References(#[from] ReferenceSetupError),
    /// The grey-box flux fit file (`controller.model.flux_fit_file`) could not be loaded.
    #[error("controller.model.flux_fit_file: {0}")]
    FluxFit(#[from] GreyBoxFileError),
    /// The EKF's integrator could not be set up.
    #[error("controller.ekf: GL2 integrator: {0}")]
    EkfIntegrator(#[from] CollocationSetupError),
    /// An EKF covariance is invalid.
    #[error(transparent)]
    Ekf(#[from] EkfSetupError),
    /// The NMPC could not be built.
    #[error(transparent)]
    Nmpc(#[from] NmpcError),
}

/// The controller selected by `controller.kind`, without dynamic dispatch.
#[derive(Debug, Clone)]
pub enum Controller {
    /// The CS-NMPC with EKF.
    Nmpc(Box<NmpcController>),
    /// The gain-scheduled PI baseline.
    Pi(Box<PiController>),
}

impl CurrentController for Controller {
    fn feedback(
        &mut self,
        measurement: &Measurement,
        setpoint: &Setpoint,
    ) -> (Actuation, ControllerState) {
        match self {
            Self::Nmpc(c) => c.feedback(measurement, setpoint),
            Self::Pi(c) => c.feedback(measurement, setpoint),
        }
    }

    fn prepare(&mut self) {
        match self {
            Self::Nmpc(c) => c.prepare(),
            Self::Pi(c) => c.prepare(),
        }
    }

    fn reset(&mut self) {
        match self {
            Self::Nmpc(c) => c.reset(),
            Self::Pi(c) => c.reset(),
        }
    }
}

/// The controller `config.controller.kind` describes, for the machine `machine` (its FEM
/// maps, pole pairs). Sampling time `config.run.period_s()`. The NMPC and its EKF use the
/// grey-box fit `controller.model.flux_fit_file` (an absolute path, as [`Config::load`]
/// resolves it) with `controller.model.stator_resistance_ohm`, and the Newton settings of
/// `[controller.nmpc]` for every collocation solve. The MTPA table is computed on
/// the C1-smooth FEM map (`controller.references.mtpa_points`, `mtpa_max_torque_nm`);
/// `psi_ref` and the PI's scheduling use the bilinear FEM map, as the authors.
pub fn build_controller(
    config: &Config,
    machine: &MachineData,
) -> Result<Controller, ControllerError> {
    let sampling_time_s = config.run.period_s();
    let pole_pairs = f64::from(machine.rsm.pole_pairs);
    let refs = &config.controller.references;
    let smooth = FemFluxMap::from_machine_data(machine, Interpolation::Hermite);
    let mtpa = MtpaTable::compute(
        &smooth,
        pole_pairs,
        refs.mtpa_points,
        refs.mtpa_max_torque_nm,
    )?;
    let bilinear = FemFluxMap::from_machine_data(machine, Interpolation::Bilinear);
    let speed = SpeedFilter::new(
        pole_pairs,
        sampling_time_s,
        refs.speed_filter_time_constant_s,
    )?;
    match config.controller.kind {
        ControllerKind::Pi => {
            let pi = &config.controller.pi;
            let gains = PiGains::from_config(pi, sampling_time_s)?;
            let law = PiLaw::new(PiSchedule::from_machine_data(machine), gains);
            let references = ReferenceGenerator::new(mtpa, bilinear, pi.stator_resistance_ohm);
            Ok(Controller::Pi(Box::new(PiController::new(
                law, references, speed, pole_pairs,
            ))))
        }
        ControllerKind::Nmpc => {
            let model = &config.controller.model;
            let flux = GreyBoxFile::load(&model.flux_fit_file)?.flux();
            let settings = NmpcSettings::from_config(&config.controller.nmpc, sampling_time_s)?;
            let rti = RtiSolver::new(&settings, flux, model.stator_resistance_ohm)?;
            let predictor = Gl2Integrator::new(
                sampling_time_s,
                model.stator_resistance_ohm,
                settings.newton(),
            )?;
            let ekf = Ekf::new(&config.controller.ekf, predictor)?;
            let references =
                ReferenceGenerator::new(mtpa, bilinear.clone(), model.stator_resistance_ohm);
            Ok(Controller::Nmpc(Box::new(NmpcController::new(
                flux,
                bilinear,
                ekf,
                rti,
                references,
                speed,
                pole_pairs,
                sampling_time_s,
            ))))
        }
    }
}
