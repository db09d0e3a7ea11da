//! The plant emulator of the rsm-hil bench (issue 3): a 9.6 kW reluctance synchronous
//! machine (RSM) on its FEM flux maps, fed by a two-level inverter (average or switching
//! model), coupled to a PMSM load machine with its own current and speed control, on a
//! common DC link, with a rigid shaft and configurable sensors.
//!
//! Facts matched: `shared/reference/authors-simulation.md` §3; equations: the paper (eq. 2
//! torque, eq. 3 flux dynamics, eq. 11 one-period actuation delay, eq. 12 switching
//! vectors, eq. 13 Park transform).
//!
//! - [`Plant`]: the stepping API ([`Plant::step`]: one control period, no allocation); the
//!   timing of eq. 11 and the inverter models are documented there.
//! - [`PlantParams`]: everything a plant is built from (from a [`rsm_config::Config`] and
//!   the machine data, or by hand).
//! - [`pmsm`], [`dc_link`], [`shaft`], [`sensors`], [`lpf`]: the parts.
//!
//! # Frames
//!
//! * The RSM flux is integrated in the **rotor (d, q) frame**:
//!   `dψ/dt = u - R_s i - ω_el J ψ` (eq. 3, `v = 0`), `i = Ψ_FEM^-1(ψ)` by the inverse of
//!   `rsm_machine` on the FEM map (bilinear by default: closed form per cell, the guarded
//!   Newton inverse as fallback; the C1 Hermite map selectable: Newton),
//!   `m = 3/2 n_p i' J ψ` (eq. 2), `u = T_p(n_p θ_m)^-1 u^s` (eq. 13), with
//!   `R_s = 0.45 ohm` from the machine data. The authors integrate the stator-frame flux
//!   `ψ^s = T_p(φ) ψ` (authors-simulation.md §3.3); it is the same ODE. The rotor frame is
//!   used because the map is a function of the dq current (one rotation per evaluation
//!   instead of two) and because a steady state is then a fixed point of the ODE, which
//!   the integrator reproduces exactly.
//! * The load machine's current is integrated in its own rotor frame (angle `3 θ_m`).
//! * Angles: `θ_m` is the mechanical rotor angle (no encoder offset in the truth),
//!   electrical angle `n_p θ_m`, d axis on the alpha axis at `θ_m = 0`.
//! * Stator quantities use the amplitude-invariant Clarke transform (κ = 2/3, eq. 12).
//!
//! # Integration
//!
//! An explicit Runge-Kutta method (`plant.integrator`, one step routine driven by the
//! method's Butcher tableau): Dormand-Prince 5(4), fifth order, six stages (the default), at a
//! fixed step of at most `plant.internal_step_s` (default 250 us: one step per period; the
//! cheapest choice within 1 mA and 0.01 N*m of RK4 at 1 us over paper-157, issue 12,
//! `tests/default_accuracy.rs`); the authors' solver, Bogacki-Shampine (Simulink's `ode3`)
//! at 10 us, and classical RK4 stay selectable. Every interval of constant inverter state
//! (a whole period for the average model, each segment between two switching instants for
//! the switching model) is split into equal steps, so switching instants are met exactly,
//! without quantisation to the step.

mod angle;
pub mod dc_link;
mod error;
pub mod lpf;
mod model;
mod params;
mod plant;
pub mod pmsm;
pub mod sensors;
pub mod shaft;
mod switching;

pub use error::PlantError;
pub use params::{PlantParams, ShaftMode};
pub use plant::{Diagnostics, EnergyMeters, InternalSample, Plant};
