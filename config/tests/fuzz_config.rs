//! Property-based fuzzing of the configuration parser and checker (`Config::from_toml`),
//! issue 15 point 4. Fixed seeds and case counts (CI time is predictable):
//! - 3000 mutations of `config/default.toml` (1 to 6 of: delete, duplicate or swap lines,
//!   replace a value by a random TOML value of any type, insert a known or random key or
//!   section, truncate, flip or insert bytes);
//! - 1000 random TOML documents of known and random keys, sections and values;
//! - 1000 random byte strings (read as UTF-8, lossily).
//!
//! Each proves, for its inputs: the parser never panics, returns within
//! `CASE_TIME_LIMIT` (each case runs on its own thread), and rejects a bad file with an
//! error whose every line names the file and which names the place (a line and column for a
//! syntax error, the dotted key for a schema or range error); a file it accepts has no
//! range problem and survives `to_toml_string` and a second parse unchanged.
//! Failures are persisted to `tests/fuzz_config.proptest-regressions` and replayed first.

mod fuzz_support;

use std::path::{Path, PathBuf};

use fuzz_support::{
    bounded, check_error_names_place, fuzz_config, keys_of, mutate, mutation, toml_key, toml_value,
};
use proptest::prelude::*;
use rsm_config::{Config, ConfigError};

const REGRESSIONS: &str = "tests/fuzz_config.proptest-regressions";
const TOP_KEYS: &[&str] = &["machine", "plant", "controller", "run", "recording"];

fn default_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("default.toml")
}

fn default_text() -> String {
    std::fs::read_to_string(default_path()).expect("read config/default.toml")
}

/// Parses `text` as `config/default.toml` (so its relative files resolve) under the time
/// bound, and checks the result.
fn check(text: String) -> Result<(), TestCaseError> {
    let path = default_path();
    let parse_text = text.clone();
    let parse_path = path.clone();
    let result = bounded(move || Config::from_toml(&parse_text, &parse_path))?;
    check_result(&result, &path, &text)
}

fn check_result(
    result: &Result<Config, ConfigError>,
    path: &Path,
    text: &str,
) -> Result<(), TestCaseError> {
    match result {
        Ok(config) => {
            prop_assert!(config.problems().is_empty(), "accepted with problems");
            let again = config.to_toml_string().map_err(|e| {
                TestCaseError::fail(format!("an accepted file does not serialise: {e}"))
            })?;
            let reparsed = Config::from_toml(&again, path);
            prop_assert!(
                reparsed.as_ref().is_ok_and(|c| c == config),
                "an accepted file does not survive a round trip: {:?}",
                reparsed.err().map(|e| e.to_string())
            );
        }
        Err(err) => check_error_names_place(err, path, text, TOP_KEYS)?,
    }
    Ok(())
}

/// A random document: sections and `key = value` lines in any order.
fn random_document() -> impl Strategy<Value = String> {
    let keys = keys_of(&default_text());
    let line = prop_oneof![
        3 => (toml_key(keys.clone()), toml_value()).prop_map(|(k, v)| format!("{k} = {v}")),
        1 => toml_key(keys).prop_map(|k| format!("[{k}]")),
        1 => "#[ -~]{0,20}",
    ];
    proptest::collection::vec(line, 0..30).prop_map(|lines| lines.join("\n"))
}

/// The unmutated default configuration is accepted (so the mutations start from a valid
/// file).
#[test]
fn the_default_file_is_accepted() {
    let path = default_path();
    let config = Config::from_toml(&default_text(), &path);
    assert!(config.is_ok(), "{:?}", config.err().map(|e| e.to_string()));
}

proptest! {
    #![proptest_config(fuzz_config(3000, 0x5253_4D43_0001, REGRESSIONS))]
    /// Mutations of `config/default.toml`.
    #[test]
    fn mutated_default_config(
        mutations in proptest::collection::vec(mutation(keys_of(&default_text())), 1..7)
    ) {
        check(mutate(&default_text(), &mutations))?;
    }
}

proptest! {
    #![proptest_config(fuzz_config(1000, 0x5253_4D43_0002, REGRESSIONS))]
    /// Random TOML documents.
    #[test]
    fn random_toml_config(text in random_document()) {
        check(text)?;
    }

    /// Random bytes.
    #[test]
    fn random_bytes_config(bytes in proptest::collection::vec(any::<u8>(), 0..2000)) {
        check(String::from_utf8_lossy(&bytes).into_owned())?;
    }
}

/// Regression (found by `random_toml_config`, seed case `"" = 0`): an empty quoted key was
/// reported with an empty key (`...: line 1, column 1: : unknown field ```). The key is now
/// written as in the file, quoted when it is not a bare key.
#[test]
fn regression_empty_and_quoted_keys_are_named() {
    let path = default_path();
    let message = |text: &str| match Config::from_toml(text, &path) {
        Ok(_) => panic!("{text:?} was accepted"),
        Err(err) => err.to_string(),
    };
    let top = message("\"\" = 0\n");
    assert!(
        top.contains("line 1, column 1: \"\": unknown field"),
        "{top}"
    );
    let nested = message("[plant]\n\"a b\" = 1\n");
    assert!(
        nested.contains("line 2, column 1: plant.\"a b\": unknown field"),
        "{nested}"
    );
    // Found by `mutated_default_config`: an empty array-of-tables header.
    let section = message("[[\"\"]]\n");
    assert!(section.contains("\"\""), "{section}");
}
