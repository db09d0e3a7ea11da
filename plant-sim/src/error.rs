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
}
