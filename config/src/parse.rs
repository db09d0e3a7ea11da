//! Strict TOML parsing with full dotted key paths in every error.

use std::path::Path;

use serde::de::DeserializeOwned;

use crate::error::{ConfigError, Location};

/// Reads `path` as UTF-8 text.
pub(crate) fn read_text(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|reason| ConfigError::Read {
        path: path.to_path_buf(),
        reason,
    })
}

/// Parses `text` (the contents of `path`) into `T`. Unknown keys, wrong types and unknown
/// enum variants are [`ConfigError::Schema`] errors naming the full dotted key.
pub(crate) fn parse_toml<T: DeserializeOwned>(path: &Path, text: &str) -> Result<T, ConfigError> {
    let deserializer = toml::Deserializer::parse(text).map_err(|err| ConfigError::Syntax {
        path: path.to_path_buf(),
        location: err.span().map(|span| Location::of_offset(text, span.start)),
        message: err.message().trim().to_owned(),
    })?;
    serde_path_to_error::deserialize(deserializer).map_err(|err| {
        let key = dotted_key(err.path());
        let inner = err.into_inner();
        ConfigError::Schema {
            path: path.to_path_buf(),
            location: inner
                .span()
                .map(|span| Location::of_offset(text, span.start)),
            key: if key.is_empty() {
                "(top level)".to_owned()
            } else {
                key
            },
            message: readable(inner.message().trim()),
        }
    })
}

/// The dotted TOML key of `path`: `plant.dc_link.capacitance_f`, `torque_steps_nm[2]`; a
/// key that is not a bare TOML key (empty, or with spaces, dots or quotes) is written
/// quoted, as in the file (`plant."".x`), so the message always shows which key it is.
/// Empty for the top level.
fn dotted_key(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let mut key = String::new();
    for segment in path.iter() {
        let name = match segment {
            Segment::Seq { index } => {
                key.push_str(&format!("[{index}]"));
                continue;
            }
            Segment::Map { key } => key.as_str(),
            Segment::Enum { variant } => variant.as_str(),
            Segment::Unknown => "?",
        };
        if !key.is_empty() {
            key.push('.');
        }
        let bare = !name.is_empty()
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if bare || matches!(segment, Segment::Unknown) {
            key.push_str(name);
        } else {
            key.push_str(&format!("{name:?}"));
        }
    }
    key
}

/// Serde names the Rust type a section deserialises to (`expected struct PlantConfig`);
/// the user wrote TOML, where it is a table.
fn readable(message: &str) -> String {
    match message.split_once("expected struct ") {
        Some((before, _)) => format!("{before}expected a table"),
        None => message.to_owned(),
    }
}
