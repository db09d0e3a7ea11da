//! Bad input files for `replay` and `report`: a truncated recording (recorder killed), a
//! corrupt chunk, an unknown schema version, an empty file, a missing file, a recording
//! without its configuration and one whose configuration does not load. Each is either
//! recovered (every complete message, with a warning saying how many were lost or that the
//! count is unknown) or a clear error naming the file with exit code 2; never a panic.

mod replay_support;

use std::collections::BTreeMap;
use std::error::Error;
use std::path::Path;

use replay_support::{
    config, paper_157_compressed, rsm_hil, short_recording, simulate_cycles, temp_dir, texts,
    write_recording_chunked,
};
use rsm_config::ControllerKind;
use rsm_hil::replay::open_recording;
use rsm_ipc::{Measurement, Stream};
use rsm_recordings::WriterOptions;

const CYCLES: u64 = 80;

/// `replay --rerun FILE` and `report FILE --out DIR`: (exit code, stderr) of each.
fn both_commands(path: &Path, out: &Path) -> [(Option<i32>, String); 2] {
    let file = path.display().to_string();
    let rerun = rsm_hil(&["replay", &file, "--rerun"]);
    let report = rsm_hil(&["report", &file, "--out", &out.display().to_string()]);
    [rerun, report].map(|o| (o.status.code(), texts(&o).1))
}

/// Both commands fail with exit code 2 and a message naming the file and containing `what`.
fn assert_bad_input(path: &Path, out: &Path, what: &str) {
    for (code, stderr) in both_commands(path, out) {
        assert_eq!(code, Some(2), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(stderr.contains(&path.display().to_string()), "{stderr}");
        assert!(stderr.contains(what), "expected `{what}` in: {stderr}");
    }
}

#[test]
fn a_truncated_recording_recovers_its_complete_messages() -> Result<(), Box<dyn Error>> {
    let dir = temp_dir("bad-truncated");
    let config = config(ControllerKind::Nmpc);
    let records = simulate_cycles(&config, paper_157_compressed(&config, 0.01), CYCLES);
    let path = dir.join("run.mcap");
    // Chunks of 8 kB, as a recorder that flushes often: a cut keeps the chunks before it.
    let options = WriterOptions {
        chunk_size_bytes: 8 * 1024,
    };
    write_recording_chunked(&path, &config, &records, &options);
    let bytes = std::fs::read(&path)?;
    let cut = dir.join("cut.mcap");
    // Cut inside the data section: the summary and part of the last chunk are gone.
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10])?;

    let loaded = open_recording(&cut)?;
    let integrity = &loaded.recording.integrity;
    assert!(!integrity.complete);
    assert_eq!(integrity.messages_lost, None);
    let measurements = loaded.recording.count(Stream::Measurement) as u64;
    assert!(measurements > 0 && measurements < CYCLES, "{measurements}");
    // A prefix: sequence numbers 0, 1, ... without gaps.
    let seqs: Vec<u64> = loaded
        .recording
        .samples::<Measurement>()
        .map(|m| m.seq)
        .collect();
    assert_eq!(seqs, (0..measurements).collect::<Vec<_>>());
    assert_eq!(loaded.warnings.len(), 1, "{:?}", loaded.warnings);
    let warning = &loaded.warnings[0];
    assert!(warning.contains(&cut.display().to_string()), "{warning}");
    assert!(warning.contains("truncated"), "{warning}");
    assert!(
        warning.contains("how many were lost is unknown"),
        "{warning}"
    );

    // The re-run compares what was recovered, and says so.
    let output = rsm_hil(&["replay", &cut.display().to_string(), "--rerun", "--json"]);
    let (stdout, stderr) = texts(&output);
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    assert!(
        stderr.contains("warning: recording") && stderr.contains("truncated"),
        "{stderr}"
    );
    let json: serde_json::Value = serde_json::from_str(&stdout)?;
    assert_eq!(json["identical"], true);
    let cycles = json["cycles"].as_u64().ok_or("cycles")?;
    assert!(cycles > 0 && cycles <= measurements, "{cycles}");

    // The report draws what was recovered and carries the warning into summary.json.
    let out = dir.join("report");
    let output = rsm_hil(&[
        "report",
        &cut.display().to_string(),
        "--out",
        &out.display().to_string(),
    ]);
    let (_, stderr) = texts(&output);
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("how many were lost is unknown"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json"))?)?;
    assert_eq!(summary["warnings"][0].as_str(), Some(warning.as_str()));
    // Cycles closed by the deadline monitor: the cut may fall inside the last cycle.
    let cycles = summary["cycles"].as_u64().ok_or("cycles")?;
    assert!(
        cycles <= measurements && cycles + 1 >= measurements,
        "{cycles}"
    );
    Ok(())
}

#[test]
fn a_recording_missing_messages_of_its_summary_says_how_many() {
    // The count of lost messages is known only with the summary; a file whose summary
    // survives but lacks messages is reported with the number.
    let integrity = rsm_recordings::Integrity {
        complete: true,
        summary_present: true,
        truncated: None,
        messages_read: 90,
        messages_in_summary: Some(100),
        messages_lost: Some(10),
        missing_seq: BTreeMap::from([(Stream::Actuation, 3)]),
        out_of_order_seq: BTreeMap::new(),
    };
    let warnings = rsm_hil::replay::damage_warnings(Path::new("x.mcap"), &integrity);
    assert_eq!(warnings.len(), 2, "{warnings:?}");
    assert!(
        warnings[0].contains("100 messages, 90 were read: 10 lost"),
        "{warnings:?}"
    );
    assert!(
        warnings[1].contains("actuation: 3 sequence numbers missing"),
        "{warnings:?}"
    );

    let cut = rsm_recordings::Integrity {
        truncated: Some("unexpected end of file".to_owned()),
        messages_lost: Some(4),
        ..integrity
    };
    let warnings = rsm_hil::replay::damage_warnings(Path::new("x.mcap"), &cut);
    assert!(
        warnings[0].contains("recovered 90 complete messages, 4 lost"),
        "{warnings:?}"
    );
}

#[test]
fn a_corrupt_chunk_is_an_error_naming_the_file() -> Result<(), Box<dyn Error>> {
    let dir = temp_dir("bad-corrupt");
    let path = short_recording(&dir, "run.mcap", CYCLES);
    let mut bytes = std::fs::read(&path)?;
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0xff;
    let corrupt = dir.join("corrupt.mcap");
    std::fs::write(&corrupt, &bytes)?;
    assert_bad_input(&corrupt, &dir.join("out"), "is corrupt");
    Ok(())
}

#[test]
fn an_unknown_schema_version_is_an_error_naming_the_file() -> Result<(), Box<dyn Error>> {
    let dir = temp_dir("bad-version");
    let path = dir.join("v9.mcap");
    let mut writer = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&path)?))?;
    writer.write_metadata(&mcap::records::Metadata {
        name: rsm_recordings::METADATA_NAME.to_owned(),
        metadata: BTreeMap::from([("format".to_owned(), rsm_recordings::FORMAT.to_owned())]),
    })?;
    let schema = writer.add_schema("rsm_hil/msg/Measurement", "ros2msg", b"uint64 seq\n")?;
    writer.add_channel(
        schema,
        "/measurement",
        "cdr",
        &BTreeMap::from([("type_name".to_owned(), "rsm_hil::Measurement.v9".to_owned())]),
    )?;
    writer.finish()?;
    drop(writer);
    assert_bad_input(&path, &dir.join("out"), "rsm_hil::Measurement.v9");
    Ok(())
}

#[test]
fn an_empty_file_is_an_error_naming_it() -> Result<(), Box<dyn Error>> {
    let dir = temp_dir("bad-empty");
    let path = dir.join("empty.mcap");
    std::fs::write(&path, b"")?;
    assert_bad_input(&path, &dir.join("out"), "is empty");
    Ok(())
}

#[test]
fn a_missing_file_is_an_error_naming_it() {
    let dir = temp_dir("bad-missing");
    let path = dir.join("no-such-run.mcap");
    assert_bad_input(&path, &dir.join("out"), "cannot read recording");
}

/// A recording like the recorder writes it, but without its `config.toml` attachment (every
/// other record copied): `replay --rerun` says it holds no configuration, naming the file.
#[test]
fn a_recording_without_configuration_cannot_be_rerun() -> Result<(), Box<dyn Error>> {
    let dir = temp_dir("bad-no-config");
    let complete = short_recording(&dir, "complete.mcap", CYCLES);
    let bytes = std::fs::read(&complete)?;
    let path = dir.join("no-config.mcap");
    let mut writer = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&path)?))?;
    let mut attachments = 0;
    for record in mcap::read::LinearReader::new(&bytes)? {
        match record? {
            mcap::records::Record::Metadata(metadata) => writer.write_metadata(&metadata)?,
            mcap::records::Record::Attachment { .. } => attachments += 1,
            _ => {}
        }
    }
    assert_eq!(attachments, 1, "the recorder's layout has one attachment");
    let mut messages = 0;
    for message in mcap::MessageStream::new(&bytes)? {
        writer.write(&message?)?;
        messages += 1;
    }
    writer.finish()?;
    drop(writer);
    let loaded = open_recording(&path)?;
    assert_eq!(loaded.recording.config_toml, None);
    assert_eq!(loaded.recording.integrity.messages_read, messages);
    assert_eq!(loaded.recording.count(Stream::Measurement), CYCLES as usize);

    let output = rsm_hil(&["replay", &path.display().to_string(), "--rerun"]);
    let (_, stderr) = texts(&output);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        stderr.contains("it holds no configuration (attachment `config.toml`)"),
        "{stderr}"
    );
    assert!(stderr.contains(&path.display().to_string()), "{stderr}");
    Ok(())
}

/// A recording whose stored configuration names a machine data file that is gone:
/// `replay --rerun` says the configuration does not load, naming the missing file.
#[test]
fn a_recording_whose_configuration_does_not_load_cannot_be_rerun() -> Result<(), Box<dyn Error>> {
    let dir = temp_dir("bad-config");
    let path = dir.join("bad-config.mcap");
    let info = rsm_recordings::RecordingInfo {
        run_id: "x".to_owned(),
        config_toml: "[machine]\ndata_file = \"/nonexistent/rsm_fem.json\"\n".to_owned(),
    };
    let mut writer = rsm_recordings::RecordingWriter::create(&path, &info, &Default::default())?;
    writer.write(&Measurement::default(), 0)?;
    writer.write(&rsm_ipc::Actuation::default(), 0)?;
    writer.finish()?;
    let output = rsm_hil(&["replay", &path.display().to_string(), "--rerun"]);
    let (_, stderr) = texts(&output);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("its stored configuration does not load"),
        "{stderr}"
    );
    assert!(stderr.contains("/nonexistent/rsm_fem.json"), "{stderr}");
    Ok(())
}
