//! A recording reads back to exactly what was written, and describes itself.

mod common;

use std::error::Error;

use rsm_ipc::fixtures::Fixture;
use rsm_ipc::{Actuation, ControllerState, CycleTiming, Measurement, PlantTruth, Setpoint, Stream};
use rsm_recordings::{
    FORMAT, RecordedSample, Recording, RecordingWriter, WriterOptions, read_recording,
    read_recording_bytes,
};

fn assert_stream<T: RecordedSample + Fixture>(recording: &Recording, n: u64) {
    let samples: Vec<T> = recording.samples::<T>().collect();
    let expected: Vec<T> = (0..n).map(T::fixture).collect();
    assert!(samples == expected, "{} differs", T::TYPE_NAME);
    assert_eq!(recording.count(T::STREAM), n as usize);
}

fn assert_all_streams(recording: &Recording, n: u64) {
    assert_stream::<Measurement>(recording, n);
    assert_stream::<Setpoint>(recording, n);
    assert_stream::<Actuation>(recording, n);
    assert_stream::<ControllerState>(recording, n);
    assert_stream::<PlantTruth>(recording, n);
    assert_stream::<CycleTiming>(recording, n);
}

#[test]
fn every_stream_reads_back_equal() -> Result<(), Box<dyn Error>> {
    const N: u64 = 20_000;
    // Small chunks, so the file has many.
    let bytes = common::recording(
        N,
        &WriterOptions {
            chunk_size_bytes: 64 * 1024,
        },
    )?;
    let recording = read_recording_bytes(&bytes)?;
    assert_all_streams(&recording, N);

    let integrity = &recording.integrity;
    assert!(integrity.complete && integrity.summary_present);
    assert_eq!(integrity.truncated, None);
    assert_eq!(integrity.messages_read, 6 * N);
    assert_eq!(integrity.messages_in_summary, Some(6 * N));
    assert_eq!(integrity.messages_lost, Some(0));
    for stream in Stream::ALL {
        assert_eq!(integrity.missing_seq.get(&stream), Some(&0), "{stream:?}");
        assert_eq!(
            integrity.out_of_order_seq.get(&stream),
            Some(&0),
            "{stream:?}"
        );
    }

    // The log times come back too.
    let first = recording
        .recorded::<Actuation>()
        .nth(7)
        .map(|r| r.log_time_ns);
    assert_eq!(first, Some(7 * 250_000 + 3));
    Ok(())
}

#[test]
fn a_recording_describes_itself() -> Result<(), Box<dyn Error>> {
    let bytes = common::recording(3, &WriterOptions::default())?;
    let recording = read_recording_bytes(&bytes)?;
    assert_eq!(recording.config_toml.as_deref(), Some(common::CONFIG));
    assert_eq!(
        recording.metadata.get("run_id").map(String::as_str),
        Some(common::RUN_ID)
    );
    assert_eq!(
        recording.metadata.get("format").map(String::as_str),
        Some(FORMAT)
    );
    assert!(recording.metadata.contains_key("created_unix_ns"));
    Ok(())
}

/// An empty run still declares every stream, reads back with zero samples.
#[test]
fn a_recording_without_samples_reads_back_empty() -> Result<(), Box<dyn Error>> {
    let bytes = common::recording(0, &WriterOptions::default())?;
    let recording = read_recording_bytes(&bytes)?;
    assert_all_streams(&recording, 0);
    assert!(recording.integrity.complete);
    Ok(())
}

/// Gaps in `seq` (samples the recorder lost) are counted per stream.
#[test]
fn sequence_gaps_are_counted() -> Result<(), Box<dyn Error>> {
    let mut writer = RecordingWriter::new(
        std::io::Cursor::new(Vec::new()),
        &common::info(),
        &WriterOptions::default(),
    )?;
    for k in [0, 1, 2, 5, 6, 10, 9] {
        writer.write(&Measurement::fixture(k), k)?;
    }
    let (out, _) = writer.finish_into_inner()?;
    let recording = read_recording_bytes(out.get_ref())?;
    assert_eq!(
        recording.integrity.missing_seq.get(&Stream::Measurement),
        Some(&(2 + 3))
    );
    assert_eq!(
        recording
            .integrity
            .out_of_order_seq
            .get(&Stream::Measurement),
        Some(&1)
    );
    Ok(())
}

/// Through a file, with the default options.
#[test]
fn a_file_round_trips() -> Result<(), Box<dyn Error>> {
    let dir = std::env::temp_dir().join(format!("rsm-recordings-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("run.mcap");
    let mut writer = RecordingWriter::create(&path, &common::info(), &WriterOptions::default())?;
    common::write_cycles(&mut writer, 0..500)?;
    writer.flush()?;
    common::write_cycles(&mut writer, 500..1000)?;
    let counts = writer.finish()?;
    assert_eq!(counts.get(Stream::PlantTruth), 1000);
    let recording = read_recording(&path)?;
    assert_all_streams(&recording, 1000);
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
