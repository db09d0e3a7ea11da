//! Generators and checks shared by the configuration and scenario fuzz tests: TOML values of
//! every type (and some that are no TOML at all), line-level mutations of a valid file, a
//! per-case time bound, and the check that an error names the file and the place.

// Each fuzz test binary uses a different subset of these helpers.
#![allow(dead_code)]

use std::path::Path;
use std::sync::mpsc;
use std::time::Duration;

use proptest::prelude::*;
use proptest::test_runner::{Config, FileFailurePersistence, RngSeed};
use rsm_config::ConfigError;

/// Wall-clock bound of one parse. Parsing a file of a few kB takes microseconds; a case that
/// takes this long on a loaded 2-core machine is a hang.
pub const CASE_TIME_LIMIT: Duration = Duration::from_secs(10);

/// The proptest configuration: `cases` cases from a fixed seed, failures persisted to
/// `regressions` (relative to the crate directory, where cargo runs the tests).
pub fn fuzz_config(cases: u32, seed: u64, regressions: &'static str) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(regressions))),
        // Shrinking a hang would take CASE_TIME_LIMIT per step.
        max_shrink_iters: 200,
        max_shrink_time: 60_000,
        ..Config::default()
    }
}

/// Runs `parse` on its own thread: `Err` when it panics (the panic message is on stderr)
/// or takes longer than [`CASE_TIME_LIMIT`] (the thread is left behind).
pub fn bounded<T: Send + 'static>(
    parse: impl FnOnce() -> T + Send + 'static,
) -> Result<T, TestCaseError> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(parse());
    });
    match rx.recv_timeout(CASE_TIME_LIMIT) {
        Ok(value) => Ok(value),
        Err(mpsc::RecvTimeoutError::Disconnected) => {
            Err(TestCaseError::fail("the parser panicked"))
        }
        Err(mpsc::RecvTimeoutError::Timeout) => Err(TestCaseError::fail(format!(
            "the parser did not return within {CASE_TIME_LIMIT:?}"
        ))),
    }
}

/// `err` names the file (every line of the message starts with it) and the place: a line
/// (and column) inside `text` for a syntax error, a dotted key (or, for the top level, a
/// line) for a schema error, a non-empty dotted key whose first part is one of
/// `top_keys` (empty: any) for every range problem.
pub fn check_error_names_place(
    err: &ConfigError,
    path: &Path,
    text: &str,
    top_keys: &[&str],
) -> Result<(), TestCaseError> {
    let message = err.to_string();
    let file = path.display().to_string();
    for line in message.lines() {
        prop_assert!(
            line.starts_with(&file),
            "a line of the message does not name the file {file}: {message}"
        );
    }
    let lines = text.lines().count() + 1;
    let check_location = |location: &Option<rsm_config::Location>| -> Result<(), TestCaseError> {
        if let Some(l) = location {
            prop_assert!(
                l.line >= 1 && l.line <= lines && l.column >= 1,
                "location {l} outside the {lines} lines of the text: {message}"
            );
            prop_assert!(message.contains(&l.to_string()), "{message}");
        }
        Ok(())
    };
    match err {
        ConfigError::Syntax { location, .. } => {
            prop_assert!(
                location.is_some(),
                "a syntax error without a line: {message}"
            );
            check_location(location)?;
        }
        ConfigError::Schema { location, key, .. } => {
            prop_assert!(!key.is_empty(), "a schema error without a key: {message}");
            prop_assert!(
                key != "(top level)" || location.is_some(),
                "a top-level schema error without a line: {message}"
            );
            prop_assert!(message.contains(key.as_str()), "{message}");
            check_location(location)?;
        }
        ConfigError::Invalid { problems, .. } => {
            prop_assert!(!problems.is_empty(), "an invalid file without problems");
            for p in problems {
                let first = p.key.split(['.', '[']).next().unwrap_or_default();
                prop_assert!(!p.key.is_empty(), "a problem without a key: {message}");
                prop_assert!(
                    top_keys.is_empty() || top_keys.contains(&first),
                    "problem key {} is not a key of the file: {message}",
                    p.key
                );
                prop_assert!(message.contains(&p.to_string()), "{message}");
            }
        }
        other => {
            return Err(TestCaseError::fail(format!(
                "a text was rejected as if it were a file problem: {other}"
            )));
        }
    }
    Ok(())
}

/// A TOML value as text: every type, extremes, special floats, nested arrays and inline
/// tables, and a few tokens that are not TOML values.
pub fn toml_value() -> impl Strategy<Value = String> {
    let leaf = prop_oneof![
        any::<i64>().prop_map(|v| v.to_string()),
        Just("9223372036854775808".to_owned()),
        Just("-0".to_owned()),
        Just("0x7fff_ffff".to_owned()),
        Just("0o777".to_owned()),
        Just("0b1010".to_owned()),
        (0_u64..100_000).prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        (-1e4_f64..1e4).prop_map(|v| format!("{v:e}")),
        prop_oneof![
            Just("nan"),
            Just("+nan"),
            Just("-nan"),
            Just("inf"),
            Just("-inf"),
            Just("1e400"),
            Just("-1e-400"),
            Just("1e308"),
            Just("5e-324"),
            Just("0.0"),
            Just("-0.0"),
            Just("1_000.5"),
        ]
        .prop_map(str::to_owned),
        any::<bool>().prop_map(|v| v.to_string()),
        "[ -~]{0,12}".prop_map(|s| format!("{s:?}")),
        "[a-z_/.]{0,16}".prop_map(|s| format!("'{s}'")),
        Just("\"\"\"multi\nline\"\"\"".to_owned()),
        Just("1979-05-27T07:32:00Z".to_owned()),
        Just("07:32:00".to_owned()),
        Just("1979-05-27".to_owned()),
        prop_oneof![
            Just("average"),
            Just("switching"),
            Just("nmpc"),
            Just("pi"),
            Just("realtime"),
            Just("lockstep"),
            Just("spin"),
            Just("hold"),
            Just("zero"),
        ]
        .prop_map(|s| format!("\"{s}\"")),
        // Not values.
        prop_oneof![
            Just(""),
            Just("="),
            Just("[1,"),
            Just("{a = 1"),
            Just("\"unterminated"),
            Just("1.2.3"),
            Just("--1"),
            Just("0x"),
            Just("true false"),
        ]
        .prop_map(str::to_owned),
    ];
    leaf.prop_recursive(3, 24, 6, |inner| {
        prop_oneof![
            proptest::collection::vec(inner.clone(), 0..6)
                .prop_map(|v| format!("[{}]", v.join(", "))),
            proptest::collection::vec(("[a-z_]{1,10}", inner), 0..4).prop_map(|kv| {
                let body: Vec<String> = kv.iter().map(|(k, v)| format!("{k} = {v}")).collect();
                format!("{{ {} }}", body.join(", "))
            }),
        ]
    })
}

/// A number as text: special and extreme floats and integers, and ordinary ones.
pub fn toml_number() -> impl Strategy<Value = String> {
    prop_oneof![
        prop_oneof![
            Just("nan"),
            Just("-nan"),
            Just("inf"),
            Just("-inf"),
            Just("1e400"),
            Just("1e308"),
            Just("-1e308"),
            Just("5e-324"),
            Just("0.0"),
            Just("-0.0"),
            Just("0"),
            Just("-1"),
            Just("9223372036854775807"),
            Just("-9223372036854775808"),
            Just("18446744073709551615"),
        ]
        .prop_map(str::to_owned),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        (-1e6_f64..1e6).prop_map(|v| format!("{v:?}")),
        any::<i64>().prop_map(|v| v.to_string()),
    ]
}

/// The indices of the `key = value` lines (not comments, not section headers).
fn key_lines(lines: &[String]) -> Vec<usize> {
    (0..lines.len())
        .filter(|&k| {
            let line = lines[k].trim_start();
            line.contains('=') && !line.starts_with('#') && !line.starts_with('[')
        })
        .collect()
}

/// The byte ranges of the numbers in `value` (runs of digits, signs, dots, exponents).
fn number_spans(value: &str) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut start = None;
    let bytes = value.as_bytes();
    for (k, &b) in bytes.iter().enumerate() {
        let part = b.is_ascii_digit() || b"+-.eE_".contains(&b);
        match (start, part) {
            (None, true) if b.is_ascii_digit() || b == b'-' || b == b'+' || b == b'.' => {
                start = Some(k)
            }
            (Some(s), false) => {
                spans.push((s, k));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        spans.push((s, bytes.len()));
    }
    spans
}

/// A key as text: one of `known` (the file's own keys and sections), a random bare key, a
/// dotted key, or a quoted key.
pub fn toml_key(known: Vec<String>) -> impl Strategy<Value = String> {
    let n = known.len().max(1);
    prop_oneof![
        3 => (0..n).prop_map(move |i| known.get(i).cloned().unwrap_or_else(|| "k".to_owned())),
        1 => "[a-z_][a-z0-9_-]{0,15}",
        1 => "[a-z_]{1,8}\\.[a-z_]{1,8}(\\.[a-z_]{1,8})?",
        1 => "[ -~]{0,10}".prop_map(|s| format!("{s:?}")),
    ]
}

/// The keys (`key` of `key = value` lines, and dotted section names) of `text`.
pub fn keys_of(text: &str) -> Vec<String> {
    let mut keys = Vec::new();
    for line in text.lines() {
        let line = line.trim();
        if let Some(section) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            keys.push(section.to_owned());
            keys.extend(section.rsplit('.').next().map(str::to_owned));
        } else if let Some((key, _)) = line.split_once('=')
            && !line.starts_with('#')
        {
            keys.push(key.trim().to_owned());
        }
    }
    keys.sort();
    keys.dedup();
    keys
}

/// One mutation of a TOML file; indices are taken modulo the line count (or byte count).
#[derive(Debug, Clone)]
pub enum Mutation {
    /// Delete line `i`.
    DeleteLine(usize),
    /// Insert a copy of line `i` after it.
    DuplicateLine(usize),
    /// Replace the value of the `key = value` line at or after `i` with the value.
    ReplaceValue(usize, String),
    /// Replace number `j` (an array element or the value) of the `i`-th `key = value` line
    /// by the number.
    ReplaceNumber(usize, usize, String),
    /// Insert `key = value` before line `i`.
    InsertKey(usize, String, String),
    /// Insert the section header `[name]` (or `[[name]]`) before line `i`.
    InsertSection(usize, String, bool),
    /// Swap lines `i` and `j`.
    SwapLines(usize, usize),
    /// Cut the text at byte `i`.
    Truncate(usize),
    /// XOR byte `i` with the mask (the text is then read as UTF-8, lossily).
    FlipByte(usize, u8),
    /// Insert random bytes at byte `i`.
    InsertBytes(usize, Vec<u8>),
}

/// Mutations whose keys come from `known`.
pub fn mutation(known: Vec<String>) -> impl Strategy<Value = Mutation> {
    prop_oneof![
        2 => any::<usize>().prop_map(Mutation::DeleteLine),
        1 => any::<usize>().prop_map(Mutation::DuplicateLine),
        4 => (any::<usize>(), toml_value()).prop_map(|(i, v)| Mutation::ReplaceValue(i, v)),
        4 => (any::<usize>(), any::<usize>(), toml_number())
            .prop_map(|(i, j, v)| Mutation::ReplaceNumber(i, j, v)),
        2 => (any::<usize>(), toml_key(known.clone()), toml_value())
            .prop_map(|(i, k, v)| Mutation::InsertKey(i, k, v)),
        1 => (any::<usize>(), toml_key(known), any::<bool>())
            .prop_map(|(i, k, a)| Mutation::InsertSection(i, k, a)),
        1 => (any::<usize>(), any::<usize>()).prop_map(|(i, j)| Mutation::SwapLines(i, j)),
        1 => any::<usize>().prop_map(Mutation::Truncate),
        2 => (any::<usize>(), 1_u8..=255).prop_map(|(i, m)| Mutation::FlipByte(i, m)),
        1 => (any::<usize>(), proptest::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(i, b)| Mutation::InsertBytes(i, b)),
    ]
}

/// `text` with `mutations` applied in order.
pub fn mutate(text: &str, mutations: &[Mutation]) -> String {
    let mut text = text.to_owned();
    for m in mutations {
        let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
        let n = lines.len();
        match m {
            Mutation::DeleteLine(i) if n > 0 => {
                lines.remove(i % n);
            }
            Mutation::DuplicateLine(i) if n > 0 => {
                let line = lines[i % n].clone();
                lines.insert(i % n, line);
            }
            Mutation::ReplaceValue(i, value) => {
                let keyed = key_lines(&lines);
                if let Some(&k) = keyed.get(i % keyed.len().max(1))
                    && let Some((key, _)) = lines[k].split_once('=')
                {
                    lines[k] = format!("{key}= {value}");
                }
            }
            Mutation::ReplaceNumber(i, j, number) => {
                let keyed = key_lines(&lines);
                if let Some(&k) = keyed.get(i % keyed.len().max(1))
                    && let Some((key, value)) = lines[k].split_once('=')
                {
                    let numbers = number_spans(value);
                    if let Some(&(start, end)) = numbers.get(j % numbers.len().max(1)) {
                        lines[k] = format!("{key}={}{number}{}", &value[..start], &value[end..]);
                    }
                }
            }
            Mutation::InsertKey(i, key, value) => {
                lines.insert(i % (n + 1), format!("{key} = {value}"));
            }
            Mutation::InsertSection(i, name, array) => {
                let header = if *array {
                    format!("[[{name}]]")
                } else {
                    format!("[{name}]")
                };
                lines.insert(i % (n + 1), header);
            }
            Mutation::SwapLines(i, j) if n > 0 => lines.swap(i % n, j % n),
            _ => {}
        }
        let mut joined = lines.join("\n");
        joined.push('\n');
        text = match m {
            Mutation::Truncate(i) => {
                let mut bytes = text.into_bytes();
                let len = bytes.len();
                bytes.truncate(i % (len + 1));
                String::from_utf8_lossy(&bytes).into_owned()
            }
            Mutation::FlipByte(i, mask) if !text.is_empty() => {
                let mut bytes = text.into_bytes();
                let len = bytes.len();
                bytes[i % len] ^= mask;
                String::from_utf8_lossy(&bytes).into_owned()
            }
            Mutation::InsertBytes(i, more) => {
                let mut bytes = text.into_bytes();
                let at = i % (bytes.len() + 1);
                bytes.splice(at..at, more.iter().copied());
                String::from_utf8_lossy(&bytes).into_owned()
            }
            Mutation::FlipByte(..) => text,
            _ => joined,
        };
    }
    text
}
