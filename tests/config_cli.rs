//! `rsm-hil config check` and `rsm-hil config scenario`, run as the user runs them.

mod cli_support;

use std::path::{Path, PathBuf};

use cli_support::rsm_hil;
use rsm_test_support::TestDir;

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A scratch directory, removed on drop.
fn test_dir(name: &str) -> TestDir {
    TestDir::new(&format!("rsm-hil-cli-{name}"))
}

fn repo_config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config")
        .join(name)
}

#[test]
fn check_default_prints_the_resolved_configuration() {
    let output = rsm_hil(&["config", "check"]);
    let stdout = text(&output.stdout);
    assert!(output.status.success(), "stderr: {}", text(&output.stderr));
    for part in [
        "config/default.toml: valid",
        "scenario `paper-157`",
        "9 segments, 2.25 s",
        "plant.shaft.total_inertia_kg_m2 (from the machine data): 0.035",
        "[controller.nmpc]\nshooting_intervals = 2\n",
        "stator_resistance_ohm = 0.4\n",
    ] {
        assert!(stdout.contains(part), "stdout lacks {part:?}:\n{stdout}");
    }
    // The printed TOML (paths resolved to absolute) is itself a valid configuration.
    let reloaded = rsm_config::Config::from_toml(&stdout, &repo_config("printed.toml"))
        .expect("printed configuration loads");
    let original = rsm_config::Config::load(repo_config("default.toml")).expect("default.toml");
    assert_eq!(reloaded.controller, original.controller);
    assert_eq!(reloaded.machine, original.machine);
}

#[test]
fn check_bad_file_exits_2_with_file_key_and_reason() {
    let dir = test_dir("bad");
    let file = dir.write(
        "bad.toml",
        &format!(
            "[machine]\ndata_file = \"{}\"\n[controller]\nkind = \"pi\"\n[plant.dc_link]\ncapacitance_f = 0\n",
            repo_config("rsm_fem.json").display()
        ),
    );
    let file_arg = file.display().to_string();
    let output = rsm_hil(&["config", "check", &file_arg]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = text(&output.stderr);
    let expected = format!("{file_arg}: plant.dc_link.capacitance_f = 0: must be > 0");
    assert!(
        stderr.contains(&expected),
        "stderr lacks {expected:?}:\n{stderr}"
    );
    assert!(output.stdout.is_empty(), "stdout: {}", text(&output.stdout));
}

#[test]
fn check_unknown_key_and_missing_file_exit_2() {
    let dir = test_dir("unknown");
    let file = dir.write("typo.toml", "[run]\nrate_hertz = 4000.0\n");
    let output = rsm_hil(&["config", "check", &file.display().to_string()]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = text(&output.stderr);
    assert!(
        stderr.contains("typo.toml") && stderr.contains("run.rate_hertz"),
        "{stderr}"
    );

    let absent = dir.path.join("absent.toml").display().to_string();
    let output = rsm_hil(&["config", "check", &absent]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = text(&output.stderr);
    assert!(
        stderr.contains(&absent) && stderr.contains("cannot read file"),
        "{stderr}"
    );
}

#[test]
fn check_invalid_machine_data_exits_2_naming_the_key() {
    let dir = test_dir("bad-data");
    dir.write("broken.json", "{\"rsm\": 1}");
    let file = dir.write(
        "c.toml",
        "[machine]\ndata_file = \"broken.json\"\n[controller]\nkind = \"pi\"\n",
    );
    let output = rsm_hil(&["config", "check", &file.display().to_string()]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = text(&output.stderr);
    assert!(
        stderr.contains("c.toml: machine.data_file") && stderr.contains("broken.json"),
        "{stderr}"
    );
}

#[test]
fn scenario_prints_the_scenario() {
    let output = rsm_hil(&["config", "scenario", "paper-165"]);
    assert!(output.status.success(), "stderr: {}", text(&output.stderr));
    let stdout = text(&output.stdout);
    assert!(stdout.contains("speed_ref_rad_s = 165.0"), "{stdout}");
    assert!(stdout.contains("2.25 s"), "{stdout}");

    let output = rsm_hil(&["config", "scenario", "no-such-scenario"]);
    assert_eq!(output.status.code(), Some(2));
    assert!(text(&output.stderr).contains("no-such-scenario.toml"));
}

#[test]
fn help_documents_the_subcommands() {
    let output = rsm_hil(&["config", "check", "--help"]);
    assert!(output.status.success());
    let stdout = text(&output.stdout);
    assert!(stdout.contains("Validate a run configuration"), "{stdout}");
    assert!(
        stdout.contains("[default: config/default.toml]"),
        "{stdout}"
    );
}
