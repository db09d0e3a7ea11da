//! Errors of building a plant.

/// Building a [`crate::Plant`] failed: the parameters are inconsistent or out of range.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    /// A parameter is out of its valid range.
    #[error("invalid plant parameter {name}: {reason}")]
    InvalidParameter {
        /// Which parameter (the configuration key where there is one).
        name: &'static str,
        /// Why it is rejected.
        reason: String,
    },
    /// A parameter is outside the range of its key (defined once, in `rsm_config`).
    #[error("invalid plant parameter {name} = {value}: {reason}")]
    OutOfRange {
        /// Which parameter (the configuration or machine data key).
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is required: the range's reason, the one the configuration's message
        /// gives (e.g. `must be > 0`).
        reason: String,
    },
}
