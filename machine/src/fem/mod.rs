//! The machine data file and the FEM flux map.
//!
//! - [`MachineData`]: `config/rsm_fem.json` (FEM flux maps of the RSM, bench parameters),
//!   parsed with serde and validated; errors name the file and the field.
//! - [`FemFluxMap`]: psi(i) from the FEM tables by bilinear or C1-smooth bicubic Hermite
//!   interpolation ([`Interpolation`]), as a [`crate::FluxModel`] (eq. 3's algebraic map),
//!   with the closed-form per-cell inverse of the bilinear map.

mod axis;
mod data;
mod error;
mod map;

pub use data::{
    FemTables, LoadMachineData, MachineData, RsmData, ShaftData, TORQUE_TOLERANCE_NM, TestBenchData,
};
pub use error::{InvalidField, MachineDataError, Problem};
pub use map::{FemFluxMap, Interpolation};
