//! Errors of loading and validating the machine data file.

use std::path::PathBuf;

/// Why one field of the machine data is invalid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Problem {
    /// NaN or infinite.
    #[error("not finite")]
    NotFinite,
    /// Must be > 0.
    #[error("must be positive, got {value}")]
    NotPositive {
        /// The offending value.
        value: f64,
    },
    /// A grid entry not greater than its predecessor.
    #[error("not strictly increasing: {value} follows {previous}")]
    NotIncreasing {
        /// The entry before.
        previous: f64,
        /// This entry.
        value: f64,
    },
    /// A grid or table with fewer entries than needed.
    #[error("has {len} entries, at least {min} needed")]
    TooShort {
        /// Entries found.
        len: usize,
        /// Entries needed.
        min: usize,
    },
    /// A table dimension that does not match the grid it belongs to.
    #[error("has {len} entries, expected {expected} (the length of {of})")]
    LengthMismatch {
        /// Entries found.
        len: usize,
        /// Entries expected.
        expected: usize,
        /// The field that fixes the expected length.
        of: &'static str,
    },
    /// The FEM torque entry disagrees with eq. 2 applied to the flux entries.
    #[error(
        "{table_nm} N*m differs from eq. 2, 3/2 n_p (i_q psi_d - i_d psi_q) = {eq2_nm} N*m, by more than {tolerance_nm} N*m"
    )]
    TorqueMismatch {
        /// The table value.
        table_nm: f64,
        /// Eq. 2 at this grid point.
        eq2_nm: f64,
        /// The allowed difference.
        tolerance_nm: f64,
    },
    /// A friction entry that does not oppose the motion (sign differs from the speed's).
    #[error("{friction_nm} N*m at {speed_rad_s} rad/s does not oppose the motion")]
    FrictionSign {
        /// The speed entry.
        speed_rad_s: f64,
        /// The friction entry.
        friction_nm: f64,
    },
}

/// A field path in the data file (e.g. `fem.psi_d_wb[3][7]`) and what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct InvalidField {
    /// Dotted path of the field, with `[n]` for array entries.
    pub field: String,
    /// The reason.
    pub problem: Problem,
}

impl InvalidField {
    pub(crate) fn new(field: impl Into<String>, problem: Problem) -> Self {
        Self {
            field: field.into(),
            problem,
        }
    }
}

/// Loading the machine data file failed; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum MachineDataError {
    /// The file could not be read.
    #[error("{}: cannot read: {error}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error (in the message, not a separate `source`, so it prints once).
        error: std::io::Error,
    },
    /// Not valid JSON, or a field missing, unknown or of the wrong type.
    #[error("{}: {field}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// Where the parser stopped (dotted path; `(top level)` for the root object).
        field: String,
        /// The parser's message, with line and column.
        message: String,
    },
    /// Parsed, but a value violates a rule (see [`Problem`]).
    #[error("{}: {invalid}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The field and the reason.
        invalid: InvalidField,
    },
}
