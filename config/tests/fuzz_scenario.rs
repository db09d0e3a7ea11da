//! Property-based fuzzing of the scenario files (`Scenario::from_toml`), issue 15 point 4.
//! Fixed seeds and case counts:
//! - 3000 mutations of `config/scenarios/paper-157.toml` (1 to 6 of: delete, duplicate or
//!   swap lines, replace a value by a random TOML value of any type, insert a known or random
//!   key or section, truncate, flip or insert bytes);
//! - 1000 random scenario documents (the scenario's keys with random values, long torque
//!   arrays included);
//! - 1000 random byte strings.
//!
//! Each proves: the parser never panics, returns within `CASE_TIME_LIMIT`, and rejects a
//! bad file with an error whose every line names the file and which names the place (line
//! and column, or the key, `torque_steps_nm[i]` for an element); an accepted scenario has a
//! finite duration and a finite torque reference at every instant, and survives
//! `to_toml_string` and a second parse unchanged.
//! Failures are persisted to `tests/fuzz_scenario.proptest-regressions` and replayed first.

mod fuzz_support;

use std::path::{Path, PathBuf};

use fuzz_support::{
    bounded, check_error_names_place, fuzz_config, keys_of, mutate, mutation, toml_key, toml_value,
};
use proptest::prelude::*;
use rsm_config::Scenario;

const REGRESSIONS: &str = "tests/fuzz_scenario.proptest-regressions";
const KEYS: &[&str] = &[
    "description",
    "speed_ref_rad_s",
    "segment_duration_s",
    "torque_steps_nm",
    "start_time_s",
];

fn scenario_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/paper-157.toml")
}

fn scenario_text() -> String {
    std::fs::read_to_string(scenario_path()).expect("read paper-157.toml")
}

fn check(text: String) -> Result<(), TestCaseError> {
    let path = scenario_path();
    let parse_text = text.clone();
    let parse_path = path.clone();
    let result = bounded(move || Scenario::from_toml(&parse_text, &parse_path))?;
    match result {
        Ok(scenario) => {
            let duration = scenario.duration_s();
            prop_assert!(
                duration.is_finite() && duration >= 0.0,
                "duration {duration}"
            );
            for k in 0..=16 {
                let t = duration * f64::from(k) / 16.0;
                prop_assert!(scenario.torque_ref_at(t).is_finite(), "torque at {t}");
            }
            let again = scenario.to_toml_string().map_err(|e| {
                TestCaseError::fail(format!("an accepted scenario does not serialise: {e}"))
            })?;
            let reparsed = Scenario::from_toml(&again, &path);
            prop_assert!(
                reparsed.as_ref().is_ok_and(|s| *s == scenario),
                "an accepted scenario does not survive a round trip: {:?}",
                reparsed.err().map(|e| e.to_string())
            );
        }
        Err(err) => check_error_names_place(&err, &path, &text, KEYS)?,
    }
    Ok(())
}

/// A document of the scenario's keys (each possibly missing or repeated) with random values.
fn random_document() -> impl Strategy<Value = String> {
    let number = prop_oneof![
        3 => (-2000.0_f64..2000.0).prop_map(|v| format!("{v:?}")),
        1 => toml_value(),
    ];
    let steps = prop_oneof![
        3 => proptest::collection::vec(number.clone(), 0..40).prop_map(|v| format!("[{}]", v.join(", "))),
        1 => (0_usize..200_000).prop_map(|n| format!("[{}]", vec!["1.0"; n % 120_000].join(","))),
        1 => toml_value(),
    ];
    let line = prop_oneof![
        2 => (proptest::sample::select(KEYS), number).prop_map(|(k, v)| format!("{k} = {v}")),
        1 => steps.prop_map(|v| format!("torque_steps_nm = {v}")),
        1 => (toml_key(KEYS.iter().map(|k| (*k).to_owned()).collect()), toml_value())
            .prop_map(|(k, v)| format!("{k} = {v}")),
    ];
    proptest::collection::vec(line, 0..8).prop_map(|lines| lines.join("\n"))
}

/// The unmutated scenario is accepted.
#[test]
fn the_paper_scenario_is_accepted() {
    let scenario = Scenario::from_toml(&scenario_text(), &scenario_path());
    assert!(
        scenario.is_ok(),
        "{:?}",
        scenario.err().map(|e| e.to_string())
    );
}

proptest! {
    #![proptest_config(fuzz_config(3000, 0x5253_4D53_0001, REGRESSIONS))]
    /// Mutations of `paper-157.toml`.
    #[test]
    fn mutated_paper_scenario(
        mutations in proptest::collection::vec(mutation(keys_of(&scenario_text())), 1..7)
    ) {
        check(mutate(&scenario_text(), &mutations))?;
    }
}

proptest! {
    #![proptest_config(fuzz_config(1000, 0x5253_4D53_0002, REGRESSIONS))]
    /// Random scenario documents.
    #[test]
    fn random_scenario_documents(text in random_document()) {
        check(text)?;
    }

    /// Random bytes.
    #[test]
    fn random_bytes_scenario(bytes in proptest::collection::vec(any::<u8>(), 0..2000)) {
        check(String::from_utf8_lossy(&bytes).into_owned())?;
    }
}
