//! `rsm-hil sweep plan | run | report` (issue 13, points 2, 3 and 5), run as the user runs
//! them on short scenarios (80 control periods a trial): the trial list is deterministic and
//! complete, bad sweep and trial files exit 2 naming the key and the line, results are the
//! same bits run after run and on 1 or 2 workers (wall and compute times aside) and equal
//! `simulate --set ... --json`, a failing trial is a result, an interrupted campaign resumes
//! with only the missing trials, and the report's worst trial is reproduced by its command.

mod cli_support;

use std::path::{Path, PathBuf};
use std::process::Output;

use serde_json::Value;

use cli_support::rsm_hil;

type TestResult = Result<(), Box<dyn std::error::Error>>;

/// A fresh directory for one test's files.
fn scratch(test: &str) -> PathBuf {
    rsm_test_support::scratch_dir(&format!("rsm-hil-sweep-{test}"))
}

/// The repository's default configuration, absolute.
fn base_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config/default.toml")
}

/// A sweep file of 8 short trials (2 supply voltages x 2 samples of the model's stator
/// resistance x 2 controllers) with sensor noise, so that the seed matters; `extra` is
/// appended (more `[grid]` lines, say).
fn sweep_file(dir: &Path, seed: u64, grid_extra: &str) -> PathBuf {
    let path = dir.join("sweep.toml");
    let text = format!(
        "base = \"{}\"\nscenarios = [\"paper-157\"]\ncontrollers = [\"nmpc\", \"pi\"]\n\
         seed = {seed}\nsamples = 2\n\n[set]\n\"plant.start.mode\" = \"at_speed\"\n\
         \"scenario.segment_duration_s\" = 0.01\n\"scenario.torque_steps_nm\" = [0.0, 29.0]\n\
         \"plant.sensors.current_noise_std_a\" = 0.05\n\n[grid]\n\
         \"plant.dc_link.supply_voltage_v\" = [540.0, 580.0]\n{grid_extra}\n[monte_carlo]\n\
         \"controller.model.stator_resistance_ohm\" = {{ uniform = [0.4, 0.6] }}\n",
        base_config().display()
    );
    std::fs::write(&path, text).expect("sweep file");
    path
}

fn s(path: &Path) -> &str {
    path.to_str().expect("UTF-8 path")
}

fn lines(text: &[u8]) -> Vec<Value> {
    String::from_utf8_lossy(text)
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

fn ok(output: &Output) -> String {
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(
        output.status.success(),
        "exit {:?}: {stderr}",
        output.status.code()
    );
    stderr
}

/// A result without what measures time (the trial's wall time, the controller's compute
/// times): what must be the same bits run after run.
fn untimed(mut result: Value) -> Value {
    if let Some(object) = result.as_object_mut() {
        object.remove("wall_s");
        if let Some(metrics) = object.get_mut("metrics").and_then(Value::as_object_mut) {
            metrics.remove("compute_us");
        }
    }
    result
}

fn plan(sweep: &Path, out: &Path) {
    ok(&rsm_hil(&["sweep", "plan", s(sweep), "--out", s(out)]));
}

/// The same sweep file gives the same bytes; the list is every combination in the
/// documented order with ids t00000.., the controllers of a sample point share its seed and
/// Monte Carlo draw, draws stay in the uniform's bounds and change with the base seed.
#[test]
fn plan_is_deterministic_and_complete() -> TestResult {
    let dir = scratch("plan");
    let sweep = sweep_file(&dir, 7, "");
    let a = rsm_hil(&["sweep", "plan", s(&sweep)]);
    let b = rsm_hil(&["sweep", "plan", s(&sweep)]);
    ok(&a);
    assert_eq!(a.stdout, b.stdout, "same sweep file, same trial list");
    let trials = lines(&a.stdout);
    assert_eq!(trials.len(), 8);
    let base = base_config().display().to_string();
    for (i, t) in trials.iter().enumerate() {
        assert_eq!(t["id"], format!("t{i:05}"));
        assert_eq!(t["index"], i as u64);
        assert_eq!(t["config"], base.as_str());
        let o = &t["overrides"];
        assert_eq!(o["controller.kind"], if i % 2 == 0 { "nmpc" } else { "pi" });
        assert_eq!(o["run.scenario"], "paper-157");
        assert_eq!(o["plant.sensors.seed"], t["seed"]);
        assert_eq!(
            o["plant.dc_link.supply_voltage_v"],
            if i < 4 { 540.0 } else { 580.0 }
        );
        let r = o["controller.model.stator_resistance_ohm"]
            .as_f64()
            .ok_or("draw")?;
        assert!((0.4..=0.6).contains(&r), "uniform draw {r}");
        assert_eq!(
            o["scenario.torque_steps_nm"],
            serde_json::json!([0.0, 29.0])
        );
    }
    for pair in trials.chunks(2) {
        assert_eq!(pair[0]["seed"], pair[1]["seed"], "common random numbers");
        assert_eq!(
            pair[0]["overrides"]["controller.model.stator_resistance_ohm"],
            pair[1]["overrides"]["controller.model.stator_resistance_ohm"]
        );
    }
    let seeds: std::collections::BTreeSet<u64> =
        trials.iter().filter_map(|t| t["seed"].as_u64()).collect();
    assert_eq!(seeds.len(), 4, "one seed per sample point");
    let other = lines(&rsm_hil(&["sweep", "plan", s(&sweep_file(&dir, 8, ""))]).stdout);
    assert_ne!(
        other[0]["overrides"]["controller.model.stator_resistance_ohm"],
        trials[0]["overrides"]["controller.model.stator_resistance_ohm"],
        "another base seed, other draws"
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// 4000 Monte Carlo draws follow their distribution: the normal's mean within 4 standard
/// errors (sd/sqrt(n)) and its standard deviation within 4 of its standard errors
/// (sd/sqrt(2n)); the uniform's in its bounds with the mean within 4 standard errors.
#[test]
fn monte_carlo_draws_follow_their_distribution() -> TestResult {
    let dir = scratch("draws");
    let sweep = dir.join("mc.toml");
    std::fs::write(
        &sweep,
        format!(
            "base = \"{}\"\nsamples = 4000\nseed = 3\n[monte_carlo]\n\
             \"controller.model.stator_resistance_ohm\" = {{ normal = [0.5, 0.05] }}\n\
             \"plant.dc_link.supply_voltage_v\" = {{ uniform = [500.0, 600.0] }}\n",
            base_config().display()
        ),
    )?;
    let trials = lines(&rsm_hil(&["sweep", "plan", s(&sweep)]).stdout);
    let n = trials.len() as f64;
    assert_eq!(trials.len(), 4000);
    let values = |key: &str| -> Vec<f64> {
        trials
            .iter()
            .filter_map(|t| t["overrides"][key].as_f64())
            .collect()
    };
    let r = values("controller.model.stator_resistance_ohm");
    let mean = r.iter().sum::<f64>() / n;
    let sd = (r.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    assert!(
        (mean - 0.5).abs() < 4.0 * 0.05 / n.sqrt(),
        "normal mean {mean}"
    );
    assert!(
        (sd - 0.05).abs() < 4.0 * 0.05 / (2.0 * n).sqrt(),
        "normal sd {sd}"
    );
    let u = values("plant.dc_link.supply_voltage_v");
    assert!(u.iter().all(|x| (500.0..=600.0).contains(x)));
    let mean = u.iter().sum::<f64>() / n;
    assert!(
        (mean - 550.0).abs() < 4.0 * (100.0 / 12f64.sqrt()) / n.sqrt(),
        "uniform mean {mean}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// Bad sweep files exit 2 naming the sweep file's key and the line.
#[test]
fn sweep_file_errors_exit_2_with_key_and_line() {
    let dir = scratch("bad");
    let base = format!("base = \"{}\"\n", base_config().display());
    let cases: [(&str, &[&str]); 9] = [
        ("bogus = 1\n", &["line 2", "bogus: unknown field `bogus`"]),
        (
            "[grid]\n\"plant.dc_link.capacitanse_f\" = [1e-3]\n",
            &[
                "line 3",
                "grid.\"plant.dc_link.capacitanse_f\"",
                "unknown field `capacitanse_f`",
            ],
        ),
        (
            "[grid]\n\"plant.dc_link.capacitance_f\" = [1e-3, \"x\"]\n",
            &[
                "line 3",
                "grid.\"plant.dc_link.capacitance_f\"",
                "invalid type: string \"x\"",
            ],
        ),
        (
            "[grid]\n\"scenario.speed_ref\" = [1.0]\n",
            &[
                "line 3",
                "grid.\"scenario.speed_ref\"",
                "unknown field `speed_ref`",
            ],
        ),
        (
            "\n[monte_carlo]\n\"plant.dc_link.capacitance_f\" = { gauss = [1, 2] }\n",
            &["line 4", "monte_carlo", "unknown variant `gauss`"],
        ),
        (
            "[monte_carlo]\n\"plant.dc_link.capacitance_f\" = { uniform = [2.0, 1.0] }\n",
            &[
                "line 3",
                "monte_carlo.\"plant.dc_link.capacitance_f\"",
                "low <= high",
            ],
        ),
        (
            "controllers = [\"nmpc\", \"lqr\"]\n",
            &["line 2", "controllers", "`lqr`"],
        ),
        (
            "scenarios = [\"paper-157\", \"nope\"]\n",
            &["line 2", "scenarios", "`nope` not found"],
        ),
        (
            "[set]\n\"plant.dc_link.capacitance_f\" = 0.0\n",
            &[
                "line 3",
                "set.\"plant.dc_link.capacitance_f\"",
                "must be > 0",
            ],
        ),
    ];
    for (i, (tail, needles)) in cases.iter().enumerate() {
        let path = dir.join(format!("bad{i}.toml"));
        std::fs::write(&path, format!("{base}{tail}")).expect("sweep file");
        let output = rsm_hil(&["sweep", "plan", s(&path)]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "case {i}: {stderr}");
        assert!(output.stdout.is_empty(), "case {i}: wrote trials");
        for needle in *needles {
            assert!(
                stderr.contains(needle),
                "case {i}: `{needle}` not in {stderr}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The same trials give the same results (every metric bit-equal; wall and compute times
/// aside) run after run and on 2 workers as on 1; a single `--index` trial prints exactly one
/// line, equal to that trial's line of the campaign and to `rsm-hil simulate --config ...
/// --set ... --json` of its overrides, field for field.
#[test]
fn results_are_deterministic_on_any_number_of_workers() -> TestResult {
    let dir = scratch("determinism");
    let trials = dir.join("trials.jsonl");
    plan(&sweep_file(&dir, 7, ""), &trials);
    let run = |name: &str, jobs: &str| -> Vec<Value> {
        let out = dir.join(name);
        ok(&rsm_hil(&[
            "sweep",
            "run",
            s(&trials),
            "--jobs",
            jobs,
            "--out",
            s(&out),
        ]));
        lines(&std::fs::read(&out).expect("results"))
    };
    let a = run("a.jsonl", "1");
    let b = run("b.jsonl", "1");
    let c = run("c.jsonl", "2");
    assert_eq!(a.len(), 8);
    for (i, result) in a.iter().enumerate() {
        assert_eq!(result["index"], i as u64, "sorted by index");
        assert_eq!(result["ok"], true, "{result}");
        assert!(result["error"].is_null());
        assert!(result["wall_s"].as_f64().is_some_and(|w| w > 0.0));
    }
    let untimed_all = |v: &[Value]| v.iter().cloned().map(untimed).collect::<Vec<_>>();
    assert_eq!(untimed_all(&a), untimed_all(&b), "run after run");
    assert_eq!(untimed_all(&a), untimed_all(&c), "--jobs 2 as --jobs 1");
    // The seed reaches the noise: the PI (which has no model resistance to draw) differs
    // between the two samples of a grid point only by their seeds.
    assert_ne!(a[1]["seed"], a[3]["seed"]);
    assert_ne!(
        a[1]["metrics"]["rms_current_error_a"],
        a[3]["metrics"]["rms_current_error_a"]
    );

    let one = rsm_hil(&["sweep", "run", s(&trials), "--index", "5", "--out", "-"]);
    ok(&one);
    let printed = lines(&one.stdout);
    assert_eq!(printed.len(), 1, "exactly one line");
    assert_eq!(untimed(printed[0].clone()), untimed(a[5].clone()));

    let mut args = vec![
        "simulate".to_owned(),
        "--config".to_owned(),
        base_config().display().to_string(),
    ];
    for (key, value) in a[5]["overrides"].as_object().ok_or("overrides")? {
        args.push("--set".to_owned());
        args.push(format!("{key}={value}"));
    }
    args.push("--json".to_owned());
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let simulated: Value = serde_json::from_slice(&ok_stdout(&rsm_hil(&args)))?;
    let keys = |v: &Value| -> Vec<String> {
        v.as_object()
            .map(|o| o.keys().cloned().collect())
            .unwrap_or_default()
    };
    assert_eq!(
        keys(&simulated),
        keys(&a[5]["metrics"]),
        "the fields of simulate --json"
    );
    let mut metrics = a[5]["metrics"].clone();
    let mut simulated = simulated;
    for m in [&mut metrics, &mut simulated] {
        if let Some(o) = m.as_object_mut() {
            o.remove("compute_us");
        }
    }
    assert_eq!(metrics, simulated, "a trial is `simulate --set ... --json`");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

fn ok_stdout(output: &Output) -> Vec<u8> {
    ok(output);
    output.stdout.clone()
}

/// A value the checker rejects fails its trials, recorded with the error naming the key; the
/// others complete and the campaign exits 0 with the count of failures.
#[test]
fn failing_trials_are_recorded_and_the_rest_complete() -> TestResult {
    let dir = scratch("failing");
    let trials = dir.join("trials.jsonl");
    plan(
        &sweep_file(&dir, 7, "\"plant.dc_link.capacitance_f\" = [0.0, 1e-3]\n"),
        &trials,
    );
    let out = dir.join("results.jsonl");
    let stderr = ok(&rsm_hil(&[
        "sweep",
        "run",
        s(&trials),
        "--jobs",
        "2",
        "--out",
        s(&out),
    ]));
    assert!(stderr.contains("16 run (8 ok, 8 failed)"), "{stderr}");
    let results = lines(&std::fs::read(&out)?);
    assert_eq!(results.len(), 16);
    for r in &results {
        let zero = r["overrides"]["plant.dc_link.capacitance_f"] == 0.0;
        assert_eq!(r["ok"], !zero, "{r}");
        if zero {
            assert!(r["metrics"].is_null());
            let error = r["error"].as_str().ok_or("error")?;
            assert!(
                error.contains("--set plant.dc_link.capacitance_f=0.0:")
                    && error.contains("must be > 0"),
                "{error}"
            );
        } else {
            assert!(r["metrics"]["rms_current_error_a"].as_f64().is_some());
        }
    }

    // The report: figures, summary.json, and the worst trial's command reproduces it.
    let report_dir = dir.join("report");
    let output = rsm_hil(&["sweep", "report", s(&out), "--out", s(&report_dir)]);
    ok(&output);
    let summary: Value = serde_json::from_slice(&std::fs::read(report_dir.join("summary.json"))?)?;
    assert_eq!(summary["trials"], 16);
    assert_eq!(summary["ok"], 8);
    assert_eq!(summary["failed"], 8);
    assert_eq!(summary["failures"].as_array().map(Vec::len), Some(8));
    let groups: Vec<&str> = summary["groups"]
        .as_array()
        .ok_or("groups")?
        .iter()
        .filter_map(|g| g["group"].as_str())
        .collect();
    assert_eq!(groups, ["nmpc", "pi"]);
    let figures: Vec<&str> = summary["figures"]
        .as_array()
        .ok_or("figures")?
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(
        figures,
        [
            "rms_distribution.png",
            "rms_vs_controller_model_stator_resistance_ohm.png",
            "rms_vs_plant_dc_link_capacitance_f.png",
            "rms_vs_plant_dc_link_supply_voltage_v.png",
        ]
    );
    for figure in figures {
        let bytes = std::fs::read(report_dir.join(figure))?;
        assert!(
            bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000,
            "{figure}"
        );
    }
    let worst = &summary["worst"][0];
    let largest = results
        .iter()
        .filter_map(|r| r["metrics"]["rms_current_error_a"].as_f64())
        .fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(worst["rms_current_error_a"].as_f64(), Some(largest));
    let command = worst["command"].as_str().ok_or("command")?;
    let command = command
        .strip_prefix("rsm-hil ")
        .ok_or("starts with rsm-hil")?;
    let shell = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!("'{}' {command}", env!("CARGO_BIN_EXE_rsm-hil")))
        .output()?;
    let reproduced: Value = serde_json::from_slice(&ok_stdout(&shell))?;
    assert_eq!(reproduced["rms_current_error_a"].as_f64(), Some(largest));
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// An interrupted campaign (a torn last line, a lost line) resumes with only the missing
/// trials, and ends with the file it would have had: the kept lines byte for byte, the rerun
/// ones equal but for the timing. A complete file runs nothing, nor does `--index` of a trial
/// already in it.
#[test]
fn resume_runs_only_what_is_missing() -> TestResult {
    let dir = scratch("resume");
    let trials = dir.join("trials.jsonl");
    plan(&sweep_file(&dir, 7, ""), &trials);
    let out = dir.join("results.jsonl");
    let stderr = ok(&rsm_hil(&[
        "sweep",
        "run",
        s(&trials),
        "--jobs",
        "1",
        "--out",
        s(&out),
    ]));
    assert!(
        stderr.contains("8 run (8 ok, 0 failed), 0 already"),
        "{stderr}"
    );
    let full = std::fs::read_to_string(&out)?;
    let full_lines: Vec<&str> = full.lines().collect();
    // Lose line 3 (trial 2) and tear the last line (trial 7) in the middle.
    let mut damaged: String = full_lines
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != 2 && *i != 7)
        .map(|(_, l)| format!("{l}\n"))
        .collect();
    damaged.push_str(&full_lines[7][..full_lines[7].len() / 2]);
    std::fs::write(&out, &damaged)?;
    let stderr = ok(&rsm_hil(&[
        "sweep",
        "run",
        s(&trials),
        "--jobs",
        "2",
        "--out",
        s(&out),
    ]));
    assert!(
        stderr.contains("2 run (2 ok, 0 failed), 6 already in the results"),
        "{stderr}"
    );
    let resumed = std::fs::read_to_string(&out)?;
    let resumed_lines: Vec<&str> = resumed.lines().collect();
    assert_eq!(resumed_lines.len(), 8);
    for (i, (a, b)) in full_lines.iter().zip(&resumed_lines).enumerate() {
        if i == 2 || i == 7 {
            let a: Value = serde_json::from_str(a)?;
            let b: Value = serde_json::from_str(b)?;
            assert_eq!(untimed(a), untimed(b), "line {i}");
        } else {
            assert_eq!(a, b, "line {i} kept as it was");
        }
    }
    let stderr = ok(&rsm_hil(&["sweep", "run", s(&trials), "--out", s(&out)]));
    assert!(
        stderr.contains("0 run (0 ok, 0 failed), 8 already"),
        "{stderr}"
    );
    let stderr = ok(&rsm_hil(&[
        "sweep",
        "run",
        s(&trials),
        "--index",
        "3",
        "--out",
        s(&out),
    ]));
    assert!(
        stderr.contains("0 run (0 ok, 0 failed), 1 already"),
        "{stderr}"
    );
    assert_eq!(std::fs::read_to_string(&out)?, resumed, "nothing appended");

    // `--index` appends to a file that ends torn without damaging its own line.
    let part = dir.join("part.jsonl");
    std::fs::write(&part, &full_lines[0][..10])?;
    ok(&rsm_hil(&[
        "sweep",
        "run",
        s(&trials),
        "--index",
        "4",
        "--out",
        s(&part),
    ]));
    let text = std::fs::read_to_string(&part)?;
    let last: Value = serde_json::from_str(text.lines().last().ok_or("a line")?)?;
    assert_eq!(untimed(last), untimed(serde_json::from_str(full_lines[4])?));
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// A trial file that is not a trial list exits 2 naming the line; so do repeated ids and an
/// `--index` of no trial.
#[test]
fn bad_trial_files_exit_2() -> TestResult {
    let dir = scratch("badtrials");
    let trials = dir.join("trials.jsonl");
    plan(&sweep_file(&dir, 7, ""), &trials);
    let text = std::fs::read_to_string(&trials)?;
    let first = text.lines().next().ok_or("a trial")?;
    let check = |content: String, extra: &[&str], needle: &str| {
        let path = dir.join("t.jsonl");
        std::fs::write(&path, content).expect("trial file");
        let mut args = vec!["sweep", "run", s(&path), "--out", "-"];
        args.extend_from_slice(extra);
        let output = rsm_hil(&args);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains(needle), "`{needle}` not in {stderr}");
        assert!(output.stdout.is_empty());
    };
    check(format!("{first}\nnot json\n"), &[], "line 2");
    check(
        format!("{first}\n{first}\n"),
        &[],
        "line 2: id `t00000` is repeated",
    );
    check(text.clone(), &["--index", "99"], "no trial has index 99");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
