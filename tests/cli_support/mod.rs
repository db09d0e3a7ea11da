//! Shared helpers of the CLI tests: running `rsm-hil` as a user does (from the repository
//! root) and reading its `--json` output.

#![allow(dead_code)] // Each test binary uses a part.

use std::process::{Command, Output};

use serde_json::Value;

/// `rsm-hil args...` run from the repository root, to its end.
pub fn rsm_hil(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rsm-hil"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run rsm-hil")
}

/// The JSON document on stdout of a successful run (panics with stderr otherwise).
pub fn json_of(output: &Output) -> Result<Value, Box<dyn std::error::Error>> {
    assert!(
        output.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    Ok(serde_json::from_slice(&output.stdout)?)
}

/// The keys of an object, sorted.
pub fn keys(value: &Value) -> Vec<String> {
    let mut keys: Vec<String> = value
        .as_object()
        .expect("JSON object")
        .keys()
        .cloned()
        .collect();
    keys.sort();
    keys
}
