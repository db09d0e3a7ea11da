//! An independent reader validates a recording: the Python `mcap` package and the
//! `mcap-ros2-support` CDR decoder, through `scripts/validate_mcap.py`. Needs the virtual
//! environment of `scripts/setup-python.sh`; without it the test fails and says so.

mod common;

use std::error::Error;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rsm_ipc::Measurement;
use rsm_ipc::fixtures::Fixture;
use rsm_recordings::{RecordingWriter, WriterOptions};

fn repository() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn validate(file: &Path, args: &[&str]) -> Result<Output, Box<dyn Error>> {
    let root = repository();
    let python = root.join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run scripts/setup-python.sh (it creates the virtual environment with \
         the `mcap` and `mcap-ros2-support` packages that this test needs)",
        python.display()
    );
    Ok(Command::new(python)
        .arg(root.join("scripts/validate_mcap.py"))
        .arg(file)
        .args(args)
        .output()?)
}

fn temp_file(name: &str) -> Result<PathBuf, Box<dyn Error>> {
    let dir = std::env::temp_dir().join(format!("rsm-recordings-py-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir.join(name))
}

#[test]
fn python_mcap_validates_a_recording() -> Result<(), Box<dyn Error>> {
    const N: u64 = 3_000;
    let path = temp_file("valid.mcap")?;
    let options = WriterOptions {
        chunk_size_bytes: 64 * 1024,
    };
    std::fs::write(&path, common::recording(N, &options)?)?;

    let output = validate(
        &path,
        &["--expect-count", &N.to_string(), "--expect-config"],
    )?;
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "validation failed:\n{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&output.stdout)?;
    let channels = report["channels"]
        .as_object()
        .ok_or("no channels in the report")?;
    assert_eq!(channels.len(), 6);
    for (topic, info) in channels {
        assert_eq!(info["count"], N, "{topic}");
        assert_eq!(info["first_seq"], 0, "{topic}");
        assert_eq!(info["last_seq"], N - 1, "{topic}");
        assert_eq!(info["bad_bodies"], 0, "{topic}");
        let type_name = info["type_name"].as_str().unwrap_or_default();
        let expected = rsm_ipc::Stream::ALL
            .into_iter()
            .find(|s| rsm_recordings::schema::topic(*s) == *topic)
            .map(|s| rsm_recordings::schema::stream_schema(s).type_name);
        assert_eq!(Some(type_name), expected, "{topic}");
    }
    assert_eq!(report["config_toml"], common::CONFIG);
    assert_eq!(report["metadata"]["rsm_hil"]["run_id"], common::RUN_ID);
    std::fs::remove_file(&path)?;
    Ok(())
}

/// The validator can fail: a gap in `seq` and a short stream are reported.
#[test]
fn python_validation_reports_gaps_and_missing_messages() -> Result<(), Box<dyn Error>> {
    let path = temp_file("gap.mcap")?;
    let mut writer = RecordingWriter::create(&path, &common::info(), &WriterOptions::default())?;
    common::write_cycles(&mut writer, 0..10)?;
    writer.write(&Measurement::fixture(12), 0)?;
    writer.finish()?;
    let output = validate(&path, &["--expect-count", "10"])?;
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "a gap must fail the validation");
    assert!(stderr.contains("/measurement: 1 gaps"), "{stderr}");
    assert!(
        stderr.contains("/measurement: 11 messages, expected 10"),
        "{stderr}"
    );
    std::fs::remove_file(&path)?;
    Ok(())
}
