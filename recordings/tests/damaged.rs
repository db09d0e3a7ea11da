//! Truncated, corrupt, empty and foreign files: a truncated file yields the prefix that made
//! it to disk, everything else is a clear error, and nothing panics.

mod common;

use std::collections::BTreeMap;
use std::error::Error;

use rsm_ipc::fixtures::Fixture;
use rsm_ipc::{Actuation, ControllerState, CycleTiming, Measurement, PlantTruth, Setpoint};
use rsm_recordings::schema::{CDR_LE_HEADER, TYPE_NAME_KEY};
use rsm_recordings::{
    METADATA_NAME, ReadError, RecordedSample, Recording, WriterOptions, read_recording_bytes,
};

/// The samples of `T` are `fixture(0..m)` for some m; returns m.
fn prefix_len<T: RecordedSample + Fixture>(recording: &Recording) -> usize {
    let samples: Vec<T> = recording.samples::<T>().collect();
    for (k, sample) in samples.iter().enumerate() {
        assert!(
            *sample == T::fixture(k as u64),
            "{} sample {k} differs",
            T::TYPE_NAME
        );
    }
    samples.len()
}

/// Every stream holds a prefix of what was written; returns the total.
fn assert_prefixes(recording: &Recording) -> usize {
    prefix_len::<Measurement>(recording)
        + prefix_len::<Setpoint>(recording)
        + prefix_len::<Actuation>(recording)
        + prefix_len::<ControllerState>(recording)
        + prefix_len::<PlantTruth>(recording)
        + prefix_len::<CycleTiming>(recording)
}

/// Cut at 100 offsets through an 8000-cycle recording (48k messages, 2.2 MB, 6 chunks):
/// each read succeeds, says the file is truncated, holds a prefix of every stream, and grows
/// with the cut. Recovery reaches into the cut chunk: no step between neighbouring cuts
/// (22 kB apart) loses more than half a chunk (a 1 MiB chunk holds about 8450 of these
/// messages).
#[test]
fn a_truncated_file_yields_a_prefix() -> Result<(), Box<dyn Error>> {
    const CUTS: usize = 100;
    let bytes = common::recording(8_000, &WriterOptions::default())?;
    let mut previous = 0;
    let mut largest_step = 0;
    for i in 1..CUTS {
        let cut = bytes.len() * i / CUTS;
        let recording = read_recording_bytes(&bytes[..cut])?;
        let integrity = &recording.integrity;
        assert!(!integrity.complete, "cut {cut}");
        assert!(integrity.truncated.is_some(), "cut {cut}");
        assert_eq!(integrity.messages_lost, None, "no summary, unknown loss");
        assert_eq!(recording.config_toml.as_deref(), Some(common::CONFIG));
        let read = assert_prefixes(&recording);
        assert_eq!(read as u64, integrity.messages_read);
        assert!(read >= previous, "cut {cut}: {read} < {previous}");
        largest_step = largest_step.max(read - previous);
        previous = read;
    }
    eprintln!("largest loss step between neighbouring cuts: {largest_step} messages");
    assert!(
        largest_step < 4_000,
        "only whole chunks recovered? step {largest_step}"
    );
    assert!(
        previous > 44_000,
        "a cut 1% before the end keeps most: {previous}"
    );
    Ok(())
}

/// A small file cut at every byte offset: never a panic; below the magic an error, above it
/// a prefix.
#[test]
fn every_cut_of_a_small_file_is_handled() -> Result<(), Box<dyn Error>> {
    let bytes = common::recording(40, &WriterOptions::default())?;
    for cut in 0..bytes.len() {
        match read_recording_bytes(&bytes[..cut]) {
            Ok(recording) => {
                assert!(cut >= 8);
                assert!(!recording.integrity.complete);
                assert_prefixes(&recording);
            }
            Err(ReadError::Empty { .. }) => assert_eq!(cut, 0),
            Err(ReadError::NotMcap { reason, .. }) => {
                assert!(
                    cut < 8 && reason.contains("shorter than the MCAP magic"),
                    "{cut}"
                );
            }
            Err(e) => return Err(format!("cut {cut}: unexpected error {e}").into()),
        }
    }
    Ok(())
}

/// The bytes of `T`'s samples as read, and as written (`fixture(0..n)`): equal means every
/// sample came back bit for bit (padding and NaN payloads included, which `==` would not see).
fn stream_bytes<T: RecordedSample + Fixture>(recording: &Recording, n: u64) -> (Vec<u8>, Vec<u8>) {
    let mut read = Vec::new();
    for sample in recording.samples::<T>() {
        sample.encode_body(&mut read);
    }
    let mut written = Vec::new();
    for k in 0..n {
        T::fixture(k).encode_body(&mut written);
    }
    (read, written)
}

/// Whether every stream holds exactly the `n` samples written, bit for bit, and no message
/// was read that did not decode.
fn all_samples_intact(recording: &Recording, n: u64) -> bool {
    let streams = [
        stream_bytes::<Measurement>(recording, n),
        stream_bytes::<Setpoint>(recording, n),
        stream_bytes::<Actuation>(recording, n),
        stream_bytes::<ControllerState>(recording, n),
        stream_bytes::<PlantTruth>(recording, n),
        stream_bytes::<CycleTiming>(recording, n),
    ];
    streams.iter().all(|(read, written)| read == written)
        && rsm_ipc::Stream::ALL
            .iter()
            .all(|&s| recording.count(s) as u64 == n)
}

/// The reader reports damage: the file is not complete, or the summary counts messages the
/// reader did not return.
fn damage_reported(recording: &Recording) -> bool {
    let integrity = &recording.integrity;
    !integrity.complete || integrity.truncated.is_some() || integrity.messages_lost != Some(0)
}

/// Every single-byte change of a small file: never a panic, and every read that succeeds
/// either returns everything that was written (exactly what the intact file reads as: all
/// samples of every stream bit for bit with their log times, the configuration, the
/// metadata) and says the file is complete, or reports the damage (not complete / messages
/// lost) and returns a prefix of every stream. No change is accepted
/// silently: CRCs cover chunks, the data section and the summary.
#[test]
fn every_flipped_byte_is_caught_or_harmless() -> Result<(), Box<dyn Error>> {
    const CYCLES: u64 = 40;
    let bytes = common::recording(CYCLES, &WriterOptions::default())?;
    let intact = read_recording_bytes(&bytes)?;
    assert!(all_samples_intact(&intact, CYCLES) && !damage_reported(&intact));
    let (mut errors, mut reported, mut harmless) = (0, 0, 0);
    let mut silent = Vec::new();
    for i in 0..bytes.len() {
        let mut damaged = bytes.clone();
        damaged[i] ^= 0x5a;
        match read_recording_bytes(&damaged) {
            Ok(recording) => {
                assert_prefixes(&recording);
                if damage_reported(&recording) {
                    reported += 1;
                } else if recording == intact {
                    harmless += 1;
                } else {
                    silent.push(i);
                }
            }
            Err(e) => {
                assert!(!e.to_string().is_empty());
                errors += 1;
            }
        }
    }
    eprintln!(
        "{} bytes flipped: {errors} errors, {reported} reads reporting the damage, \
         {harmless} harmless, {} silently accepted",
        bytes.len(),
        silent.len()
    );
    assert!(
        silent.is_empty(),
        "{} flipped bytes were read as a complete file with altered or missing content \
         (offsets {:?}...)",
        silent.len(),
        &silent[..silent.len().min(20)]
    );
    assert!(
        errors > bytes.len() / 2,
        "most changes must be detected: {errors}/{}",
        bytes.len()
    );
    Ok(())
}

#[test]
fn a_damaged_chunk_is_a_corrupt_file() -> Result<(), Box<dyn Error>> {
    let mut bytes = common::recording(20_000, &WriterOptions::default())?;
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0xff;
    match read_recording_bytes(&bytes) {
        Err(ReadError::Corrupt { reason, .. }) => {
            eprintln!("detected: {reason}");
            Ok(())
        }
        other => Err(format!("expected a corrupt-file error, got {other:?}").into()),
    }
}

#[test]
fn empty_and_foreign_files_are_errors() {
    assert!(matches!(
        read_recording_bytes(&[]),
        Err(ReadError::Empty { .. })
    ));
    let err = read_recording_bytes(b"[plant]\nrate_hz = 4000\n").err();
    assert!(
        matches!(&err, Some(ReadError::NotMcap { reason, .. }) if reason.contains("does not start with the MCAP magic")),
        "{err:?}"
    );
    let text = err.map(|e| e.to_string()).unwrap_or_default();
    assert!(
        text.starts_with("<memory> is not an MCAP recording"),
        "{text}"
    );
}

#[test]
fn a_missing_file_is_an_error_naming_it() {
    let err = rsm_recordings::read_recording(std::path::Path::new("/nonexistent/run.mcap")).err();
    let text = err.map(|e| e.to_string()).unwrap_or_default();
    assert!(
        text.starts_with("cannot read recording /nonexistent/run.mcap"),
        "{text}"
    );
}

/// A file with one channel declared by hand.
fn one_channel_file(
    type_name: &str,
    schema_name: &str,
    schema_text: &str,
    format: &str,
) -> Result<Vec<u8>, Box<dyn Error>> {
    let mut writer = mcap::Writer::new(std::io::Cursor::new(Vec::new()))?;
    writer.write_metadata(&mcap::records::Metadata {
        name: METADATA_NAME.to_owned(),
        metadata: BTreeMap::from([("format".to_owned(), format.to_owned())]),
    })?;
    let schema = writer.add_schema(schema_name, "ros2msg", schema_text.as_bytes())?;
    let channel = writer.add_channel(
        schema,
        "/measurement",
        "cdr",
        &BTreeMap::from([(TYPE_NAME_KEY.to_owned(), type_name.to_owned())]),
    )?;
    let mut data = CDR_LE_HEADER.to_vec();
    data.extend_from_slice(&[0; 64]);
    writer.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
        },
        &data,
    )?;
    writer.finish()?;
    Ok(writer.into_inner().into_inner())
}

#[test]
fn unknown_types_versions_schemas_and_formats_are_errors() -> Result<(), Box<dyn Error>> {
    let text = Measurement::schema_text();
    let format = rsm_recordings::FORMAT;
    let ok = one_channel_file(
        "rsm_hil::Measurement.v1",
        "rsm_hil/msg/Measurement",
        &text,
        format,
    )?;
    assert_eq!(
        read_recording_bytes(&ok)?.count(rsm_ipc::Stream::Measurement),
        1
    );

    let v2 = one_channel_file(
        "rsm_hil::Measurement.v2",
        "rsm_hil/msg/Measurement",
        &text,
        format,
    )?;
    let err = read_recording_bytes(&v2).err();
    assert!(
        matches!(&err, Some(ReadError::UnknownSchemaVersion { found, supported, .. })
            if found == "rsm_hil::Measurement.v2" && *supported == "rsm_hil::Measurement.v1"),
        "{err:?}"
    );
    let message = err.map(|e| e.to_string()).unwrap_or_default();
    assert!(
        message.contains("channel /measurement carries `rsm_hil::Measurement.v2`"),
        "{message}"
    );

    let foreign = one_channel_file("other::Thing.v1", "other/msg/Thing", "uint64 x\n", format)?;
    assert!(matches!(
        read_recording_bytes(&foreign),
        Err(ReadError::UnknownSchema { type_name, .. }) if type_name == "other::Thing.v1"
    ));

    let edited = text.replace("float64 u_dc_v", "float64 u_dc_kv");
    let mismatch = one_channel_file(
        "rsm_hil::Measurement.v1",
        "rsm_hil/msg/Measurement",
        &edited,
        format,
    )?;
    assert!(matches!(
        read_recording_bytes(&mismatch),
        Err(ReadError::SchemaMismatch { .. })
    ));

    let future = one_channel_file(
        "rsm_hil::Measurement.v1",
        "rsm_hil/msg/Measurement",
        &text,
        "rsm-hil recording v9",
    )?;
    assert!(matches!(
        read_recording_bytes(&future),
        Err(ReadError::UnknownFormat { found, .. }) if found == "rsm-hil recording v9"
    ));
    Ok(())
}

/// A stream shared with the test, so it can look at the file while the writer still holds it.
#[derive(Clone, Default)]
struct SharedFile(std::rc::Rc<std::cell::RefCell<std::io::Cursor<Vec<u8>>>>);

impl std::io::Write for SharedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.borrow_mut().write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl std::io::Seek for SharedFile {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.0.borrow_mut().seek(pos)
    }
}

/// The recorder killed while it writes a chunk: the file ends in a chunk whose header still
/// holds the writer's placeholders (length, sizes and CRC all ones; the writer fills them in
/// once the chunk is done). That file, and every cut of it inside the unfinished chunk,
/// yields the complete chunks and the complete records of the unfinished one, and says it
/// is truncated.
#[test]
fn a_chunk_the_writer_never_finished_yields_its_complete_records() -> Result<(), Box<dyn Error>> {
    let file = SharedFile::default();
    let mut writer = rsm_recordings::RecordingWriter::new(
        file.clone(),
        &common::info(),
        &WriterOptions::default(),
    )?;
    // Past the first 1 MiB chunk, stop once the open chunk's compressed data reached the file
    // (the encoder emits a block at a time), as the recorder's file looked when it was killed.
    let mut killed = None;
    for cycles in (100u64..40_000).step_by(100) {
        common::write_cycles(&mut writer, cycles - 100..cycles)?;
        let shared = file.0.borrow();
        let bytes = shared.get_ref();
        if let Some(start) = last_chunk(bytes)
            && cycles > 10_000
            && bytes[start + 1..start + 9] == [0xff; 8]
            && bytes.len() > start + 4_000
        {
            killed = Some(bytes.clone());
            break;
        }
    }
    drop(writer);
    let killed = killed.ok_or("the open chunk's data never reached the file")?;
    let start = last_chunk(&killed).ok_or("no chunk")?;
    let complete = read_recording_bytes(&killed[..start])?
        .integrity
        .messages_read;

    let recording = read_recording_bytes(&killed)?;
    let integrity = &recording.integrity;
    assert!(!integrity.complete);
    assert!(integrity.truncated.is_some());
    assert_eq!(integrity.messages_lost, None);
    assert_eq!(recording.config_toml.as_deref(), Some(common::CONFIG));
    let read = assert_prefixes(&recording);
    assert_eq!(read as u64, integrity.messages_read);
    assert!(
        integrity.messages_read > complete,
        "records of the unfinished chunk recovered: {} read, {complete} in complete chunks",
        integrity.messages_read
    );

    let mut previous = 0;
    for cut in (start..=killed.len()).step_by(97) {
        let recording = read_recording_bytes(&killed[..cut])
            .map_err(|e| format!("cut {cut} of {}: {e}", killed.len()))?;
        assert!(recording.integrity.truncated.is_some(), "cut {cut}");
        let read = assert_prefixes(&recording);
        assert!(read >= previous, "cut {cut}: {read} < {previous}");
        previous = read;
    }
    Ok(())
}

/// Offset of the last chunk record among the file's top-level records.
fn last_chunk(bytes: &[u8]) -> Option<usize> {
    let mut at = 8;
    let mut last = None;
    while let Some(&opcode) = bytes.get(at) {
        if opcode == mcap::records::op::CHUNK {
            last = Some(at);
        }
        let len = bytes
            .get(at + 1..)
            .and_then(|b| b.first_chunk::<8>())
            .map(|len| u64::from_le_bytes(*len));
        match len.and_then(|len| (at + 9).checked_add(usize::try_from(len).ok()?)) {
            Some(next) => at = next,
            None => break,
        }
    }
    last
}
