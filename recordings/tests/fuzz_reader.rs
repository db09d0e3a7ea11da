//! Property-based fuzzing of the recording reader (`read_recording_bytes`, the parser behind
//! `read_recording`, which `rsm-hil replay` and `rsm-hil report` use), issue 15 point 4.
//! Fixed seeds and case counts:
//! - 3000 structure-aware mutations (1 to 4 each: flip, set or insert bytes, truncate,
//!   overwrite a record's length or any 4- or 8-byte field with an extreme value, drop,
//!   duplicate or swap whole records) of three small fixtures: a zstd recording of 40 cycles
//!   in several chunks as the writer makes it, the same recording uncompressed and without
//!   CRCs (so damage inside chunks reaches the record parser instead of the CRC check), and
//!   the stored previous-version recording `tests/data/v1-lockstep-80-cycles.mcap`;
//! - 1000 random byte strings behind the MCAP magic.
//!
//! Each proves: the reader never panics, returns within `CASE_TIME_LIMIT` (each case on its
//! own thread), and a file it rejects gets an error that names the file and the place: the
//! byte offset and the record for a damaged file, the channel for a type or schema problem.
//! A file it accepts holds only whole samples: each stream's count of decoded samples
//! equals its message count, and the counts add up to `messages_read`.
//! Failures are persisted to `tests/fuzz_reader.proptest-regressions` and replayed first.

mod common;

use std::borrow::Cow;
use std::io::Cursor;
use std::sync::mpsc;
use std::time::Duration;

use proptest::prelude::*;
use proptest::test_runner::{Config, FileFailurePersistence, RngSeed};
use rsm_ipc::{Actuation, ControllerState, CycleTiming, Measurement, PlantTruth, Setpoint, Stream};
use rsm_recordings::{ReadError, Recording, WriterOptions, read_recording_bytes};

const REGRESSIONS: &str = "tests/fuzz_reader.proptest-regressions";

/// Wall-clock bound of one read of a fixture of at most 64 kB (a few milliseconds).
const CASE_TIME_LIMIT: Duration = Duration::from_secs(10);

const PREVIOUS_VERSION: &[u8] = include_bytes!("../../tests/data/v1-lockstep-80-cycles.mcap");

fn fuzz_config(cases: u32, seed: u64) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(REGRESSIONS))),
        max_shrink_iters: 200,
        max_shrink_time: 60_000,
        ..Config::default()
    }
}

/// The recording of 40 cycles as the writer makes it (zstd chunks of about 2 kB).
fn zstd_fixture() -> Vec<u8> {
    common::recording(
        40,
        &WriterOptions {
            chunk_size_bytes: 2048,
        },
    )
    .expect("write the fixture")
}

/// The same records, rewritten uncompressed and without any CRC.
fn plain_fixture(original: &[u8]) -> Vec<u8> {
    let options = mcap::WriteOptions::new()
        .compression(None)
        .chunk_size(Some(2048))
        .calculate_chunk_crcs(false)
        .calculate_data_section_crc(false)
        .calculate_summary_section_crc(false)
        .calculate_attachment_crcs(false);
    let mut writer = mcap::Writer::with_options(Cursor::new(Vec::new()), options).expect("writer");
    let records = mcap::read::ChunkFlattener::new(original).expect("read the fixture");
    for record in records {
        match record.expect("a record of the fixture") {
            mcap::records::Record::Schema { header, data } => {
                writer
                    .add_schema_with_id(header.id, &header.name, &header.encoding, &data)
                    .expect("schema");
            }
            mcap::records::Record::Channel(c) => {
                writer
                    .add_channel_with_id(
                        c.id,
                        c.schema_id,
                        &c.topic,
                        &c.message_encoding,
                        &c.metadata,
                    )
                    .expect("channel");
            }
            mcap::records::Record::Message { header, data } => {
                writer
                    .write_to_known_channel(&header, &data)
                    .expect("message");
            }
            mcap::records::Record::Attachment { header, data, .. } => {
                writer
                    .attach(&mcap::Attachment {
                        log_time: header.log_time,
                        create_time: header.create_time,
                        name: header.name,
                        media_type: header.media_type,
                        data: Cow::Borrowed(&data),
                    })
                    .expect("attachment");
            }
            mcap::records::Record::Metadata(m) => writer.write_metadata(&m).expect("metadata"),
            _ => {}
        }
    }
    writer.finish().expect("finish");
    writer.into_inner().into_inner()
}

fn fixtures() -> [Vec<u8>; 3] {
    let zstd = zstd_fixture();
    let plain = plain_fixture(&zstd);
    [zstd, plain, PREVIOUS_VERSION.to_vec()]
}

/// `(offset, length)` of each top-level record after the magic, as far as the lengths hold.
fn records(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut at = mcap::MAGIC.len();
    while let Some(len) = bytes.get(at + 1..at + 9) {
        let len = u64::from_le_bytes(len.try_into().unwrap_or_default());
        let Some(end) = usize::try_from(len)
            .ok()
            .and_then(|l| (at + 9).checked_add(l))
        else {
            break;
        };
        if end > bytes.len() {
            break;
        }
        out.push((at, end - at));
        at = end;
    }
    out
}

/// Values that length and size fields are tested with.
fn extreme() -> impl Strategy<Value = u64> {
    prop_oneof![
        Just(0),
        Just(1),
        Just(7),
        Just(8),
        Just(255),
        Just(1 << 16),
        Just(1 << 30),
        Just((1 << 30) + 1),
        Just(1 << 31),
        Just(u64::from(u32::MAX)),
        Just(1 << 32),
        Just(i64::MAX as u64),
        Just(u64::MAX),
        Just(u64::MAX - 8),
        any::<u64>(),
        0_u64..4096,
    ]
}

/// One mutation of a file; offsets are taken modulo the length, record indices modulo the
/// record count.
#[derive(Debug, Clone)]
enum Mutation {
    Flip(usize, u8),
    Set(usize, u8),
    Insert(usize, Vec<u8>),
    Truncate(usize),
    /// Overwrite the length field of record `r`.
    RecordLength(usize, u64),
    /// Overwrite 8 bytes at an offset inside record `r` (its fields: sizes, lengths, CRCs).
    Field64(usize, usize, u64),
    /// Overwrite 4 bytes at an offset inside record `r` (string and map lengths, CRCs).
    Field32(usize, usize, u32),
    DropRecord(usize),
    DuplicateRecord(usize),
    SwapRecords(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        3 => (any::<usize>(), 1_u8..=255).prop_map(|(i, m)| Mutation::Flip(i, m)),
        1 => (any::<usize>(), any::<u8>()).prop_map(|(i, v)| Mutation::Set(i, v)),
        1 => (any::<usize>(), proptest::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(i, b)| Mutation::Insert(i, b)),
        1 => any::<usize>().prop_map(Mutation::Truncate),
        2 => (any::<usize>(), extreme()).prop_map(|(r, v)| Mutation::RecordLength(r, v)),
        2 => (any::<usize>(), any::<usize>(), extreme()).prop_map(|(r, o, v)| Mutation::Field64(r, o, v)),
        2 => (any::<usize>(), any::<usize>(), extreme())
            .prop_map(|(r, o, v)| Mutation::Field32(r, o, v as u32)),
        1 => any::<usize>().prop_map(Mutation::DropRecord),
        1 => any::<usize>().prop_map(Mutation::DuplicateRecord),
        1 => (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::SwapRecords(a, b)),
    ]
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    let n = bytes.len();
    let recs = records(bytes);
    let rec = |r: usize| recs.get(r % recs.len().max(1)).copied();
    match *m {
        Mutation::Flip(i, mask) if n > 0 => bytes[i % n] ^= mask,
        Mutation::Set(i, v) if n > 0 => bytes[i % n] = v,
        Mutation::Insert(i, ref more) => {
            let at = i % (n + 1);
            bytes.splice(at..at, more.iter().copied());
        }
        Mutation::Truncate(i) => bytes.truncate(i % (n + 1)),
        Mutation::RecordLength(r, v) => {
            if let Some((at, _)) = rec(r) {
                bytes[at + 1..at + 9].copy_from_slice(&v.to_le_bytes());
            }
        }
        Mutation::Field64(r, o, v) => {
            if let Some((at, len)) = rec(r)
                && len >= 17
            {
                let off = at + 9 + o % (len - 16);
                bytes[off..off + 8].copy_from_slice(&v.to_le_bytes());
            }
        }
        Mutation::Field32(r, o, v) => {
            if let Some((at, len)) = rec(r)
                && len >= 13
            {
                let off = at + 9 + o % (len - 12);
                bytes[off..off + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        Mutation::DropRecord(r) => {
            if let Some((at, len)) = rec(r) {
                bytes.drain(at..at + len);
            }
        }
        Mutation::DuplicateRecord(r) => {
            if let Some((at, len)) = rec(r) {
                let copy = bytes[at..at + len].to_vec();
                bytes.splice(at..at, copy);
            }
        }
        Mutation::SwapRecords(a, b) => {
            if let (Some(x), Some(y)) = (rec(a), rec(b))
                && x.0 < y.0
            {
                let (first, second) = (
                    bytes[x.0..x.0 + x.1].to_vec(),
                    bytes[y.0..y.0 + y.1].to_vec(),
                );
                let mut out = bytes[..x.0].to_vec();
                out.extend_from_slice(&second);
                out.extend_from_slice(&bytes[x.0 + x.1..y.0]);
                out.extend_from_slice(&first);
                out.extend_from_slice(&bytes[y.0 + y.1..]);
                *bytes = out;
            }
        }
        _ => {}
    }
}

/// Reads `bytes` on its own thread under the time bound.
fn bounded_read(bytes: Vec<u8>) -> Result<Result<Recording, ReadError>, TestCaseError> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(read_recording_bytes(&bytes));
    });
    match rx.recv_timeout(CASE_TIME_LIMIT) {
        Ok(result) => Ok(result),
        Err(mpsc::RecvTimeoutError::Disconnected) => {
            Err(TestCaseError::fail("the reader panicked"))
        }
        Err(mpsc::RecvTimeoutError::Timeout) => Err(TestCaseError::fail(format!(
            "the reader did not return within {CASE_TIME_LIMIT:?}"
        ))),
    }
}

fn decoded(recording: &Recording, stream: Stream) -> usize {
    match stream {
        Stream::Setpoint => recording.samples::<Setpoint>().count(),
        Stream::Measurement => recording.samples::<Measurement>().count(),
        Stream::ControllerState => recording.samples::<ControllerState>().count(),
        Stream::Actuation => recording.samples::<Actuation>().count(),
        Stream::PlantTruth => recording.samples::<PlantTruth>().count(),
        Stream::CycleTiming => recording.samples::<CycleTiming>().count(),
    }
}

/// The properties of one read (see the file's doc comment).
fn check(bytes: Vec<u8>) -> Result<(), TestCaseError> {
    match bounded_read(bytes)? {
        Ok(recording) => {
            let mut total = 0;
            for stream in Stream::ALL {
                let count = recording.count(stream);
                prop_assert_eq!(decoded(&recording, stream), count, "{:?}", stream);
                total += count as u64;
            }
            prop_assert_eq!(total, recording.integrity.messages_read);
        }
        Err(err) => check_error_names_place(&err)?,
    }
    Ok(())
}

fn check_error_names_place(err: &ReadError) -> Result<(), TestCaseError> {
    let message = err.to_string();
    prop_assert!(
        message.contains("<memory>"),
        "the error does not name the file: {message}"
    );
    match err {
        ReadError::Corrupt { .. } => prop_assert!(
            message.contains("at byte ") && message.contains(" record"),
            "a corrupt file without the offset and the record: {message}"
        ),
        ReadError::UnknownSchema { topic, .. }
        | ReadError::UnknownSchemaVersion { topic, .. }
        | ReadError::SchemaMismatch { topic, .. } => prop_assert!(
            message.contains(&format!("channel {topic}")),
            "a channel problem without the channel: {message}"
        ),
        // The whole file: its start (magic), its length, or its declared format.
        ReadError::Empty { .. } | ReadError::NotMcap { .. } | ReadError::UnknownFormat { .. } => {}
        ReadError::Io { .. } => {
            return Err(TestCaseError::fail(format!(
                "an I/O error from memory: {message}"
            )));
        }
        #[allow(unreachable_patterns)]
        _ => {}
    }
    Ok(())
}

/// The fixtures are read back whole.
#[test]
fn the_fixtures_are_intact() {
    for (k, bytes) in fixtures().into_iter().enumerate() {
        let recording = read_recording_bytes(&bytes).expect("an intact fixture");
        assert!(recording.integrity.complete, "fixture {k}");
        assert_eq!(recording.integrity.messages_lost, Some(0), "fixture {k}");
        assert!(recording.integrity.messages_read >= 240, "fixture {k}");
        assert!(records(&bytes).len() > 10, "fixture {k}");
    }
}

proptest! {
    #![proptest_config(fuzz_config(3000, 0x5253_4D4D_0001))]
    /// Mutated fixtures.
    #[test]
    fn mutated_recordings(
        index in 0_usize..3,
        mutations in proptest::collection::vec(mutation(), 1..5),
    ) {
        thread_local! {
            static FIXTURES: [Vec<u8>; 3] = fixtures();
        }
        let mut bytes = FIXTURES.with(|f| f[index].clone());
        for m in &mutations {
            apply(&mut bytes, m);
        }
        check(bytes)?;
    }
}

proptest! {
    #![proptest_config(fuzz_config(1000, 0x5253_4D4D_0002))]
    /// Random bytes behind the MCAP magic (and, half of the time, a header record).
    #[test]
    fn random_recordings(
        tail in proptest::collection::vec(any::<u8>(), 0..4096),
        with_header in any::<bool>(),
    ) {
        let mut bytes = mcap::MAGIC.to_vec();
        if with_header {
            bytes.push(mcap::records::op::HEADER);
            bytes.extend_from_slice(&8_u64.to_le_bytes());
            bytes.extend_from_slice(&[0; 8]);
        }
        bytes.extend_from_slice(&tail);
        check(bytes)?;
    }
}

/// Regression (found by `mutated_recordings`, case `Flip(8, 1)` of the previous-version
/// file, and by `random_recordings`, a record whose length field exceeds the limit): a
/// corrupt file's error named the file and the reason but not where (`Data section CRC
/// failed`, `record with opcode 52 length exceeds limit`). It now names the byte offset the
/// reader had reached and the record there.
#[test]
fn regression_corrupt_errors_name_the_offset_and_the_record() {
    let mut flipped = PREVIOUS_VERSION.to_vec();
    flipped[8] ^= 1;
    let message = read_recording_bytes(&flipped).err().map(|e| e.to_string());
    let message = message.unwrap_or_default();
    assert!(
        message.contains("<memory> is corrupt: at byte "),
        "{message}"
    );
    assert!(message.contains("record (opcode 0x"), "{message}");

    let mut oversized = mcap::MAGIC.to_vec();
    oversized.push(0x34);
    oversized.extend_from_slice(&u64::MAX.to_le_bytes());
    let message = read_recording_bytes(&oversized)
        .err()
        .map(|e| e.to_string());
    let message = message.unwrap_or_default();
    assert!(
        message.contains("at byte 17 of 17, in the unknown record (opcode 0x34) at offset 8"),
        "{message}"
    );
}
