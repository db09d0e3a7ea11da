//! The errors and the value checks of arguments the commands share.

/// A bad command-line value (exit code 2): names the option.
#[derive(Debug, thiserror::Error)]
#[error("--{option}: {message}")]
pub struct ArgumentError {
    /// The option, without its dashes.
    pub option: &'static str,
    /// What is wrong.
    pub message: String,
}

/// A finite number > 0 (a `clap` value parser; the message is the reason).
pub fn parse_positive(text: &str) -> Result<f64, String> {
    let value: f64 = text.parse().map_err(|err| format!("{err}"))?;
    if !(value.is_finite() && value > 0.0) {
        return Err(format!("must be a finite number > 0, got {value}"));
    }
    Ok(value)
}
