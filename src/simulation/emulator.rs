//! The plant emulator as a plant side: the plant, sample `k` it is holding, and the actuation
//! it applies over the period it simulates next (eq. 11: the actuation computed from sample
//! `k` is applied over period `k+1`).
//!
//! This is the one implementation of the emulator's side of a cycle: `simulate`
//! ([`super::Simulation::step`]) and the HIL plant side ([`crate::hil::cycle::EmulatorSide`],
//! used by the `plant` process and the `io-endpoint`) both call it, so a lockstep run of the
//! process set calls the plant exactly as `simulate` does, by construction.

use rsm_ipc::{Actuation, Measurement, PlantTruth};
use rsm_plant::Plant;

/// The actuation over period 0, before the controller has answered: the zero voltage vector
/// (equal duties; centre-aligned, half in 000 and half in 111).
pub fn zero_actuation() -> Actuation {
    Actuation {
        duty_abc: [0.5; 3],
        ..Actuation::default()
    }
}

/// The emulator between two period boundaries: sample `k` taken, period `k` not yet
/// simulated.
#[derive(Debug, Clone)]
pub struct Emulator {
    plant: Plant,
    /// `m_k`: the measurement at the current sampling instant.
    measurement: Measurement,
    /// The true state at the current sampling instant.
    truth: PlantTruth,
    /// `a_{k-1}`: the actuation applied over period `k` (the zero vector for `k = 0`).
    applied: Actuation,
}

impl Emulator {
    /// The emulator of `plant` at its start: sample 0 taken (it consumes the sensors'
    /// noise of `m_0`), the zero vector applied over period 0.
    pub fn new(mut plant: Plant) -> Self {
        let measurement = plant.sample();
        let truth = plant.truth();
        Self {
            plant,
            measurement,
            truth,
            applied: zero_actuation(),
        }
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// `m_k`, the measurement of the current sampling instant `t_k`.
    pub fn measurement(&self) -> &Measurement {
        &self.measurement
    }

    /// The plant's true state at `t_k`.
    pub fn truth(&self) -> &PlantTruth {
        &self.truth
    }

    /// Simulates period `k`, `[t_k, t_{k+1})`, with the applied actuation and the load
    /// machine's speed reference `speed_ref_rad_s`; sample `k+1` is then the current one.
    /// No allocation.
    pub fn advance(&mut self, speed_ref_rad_s: f64) {
        (self.measurement, self.truth) = self.plant.step(&self.applied, speed_ref_rad_s);
    }

    /// Applies `actuation` over the next period to simulate (eq. 11).
    pub fn apply(&mut self, actuation: Actuation) {
        self.applied = actuation;
    }

    /// Applies the zero voltage vector over the next period to simulate.
    pub fn apply_zero(&mut self) {
        self.applied = zero_actuation();
    }

    /// The safe state: the load machine's torque off ([`Plant::set_load_machine_enabled`])
    /// and the zero voltage vector on the RSM from the next period on.
    pub fn enter_safe_state(&mut self) {
        self.plant.set_load_machine_enabled(false);
        self.apply_zero();
    }
}
