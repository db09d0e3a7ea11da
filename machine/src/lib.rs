//! Machine physics of the reluctance synchronous machine, shared by the plant emulator,
//! the controllers and the offline tools: one implementation of each model.
//!
//! - [`flux_model`]: the [`FluxModel`] trait (psi(i) and its Jacobian), torque by eq. 2,
//!   and the guarded inverse i(psi).
//! - [`fem`]: the machine data file (FEM flux maps and bench parameters) and its
//!   validation, bilinear and C1-smooth interpolation of the FEM flux maps.
//! - [`greybox`]: the grey-box flux model of eqs. 4-8 and its least-squares fit (eq. 9).
//! - [`mtpa`]: maximum-torque-per-ampere operating points on the FEM map.
//! - [`speed_limit`]: the voltage-limited speed of eqs. 19-20.

pub mod fem;
pub mod flux_model;
pub mod greybox;
pub mod mtpa;
pub mod speed_limit;

pub use flux_model::{FluxModel, torque_nm};
