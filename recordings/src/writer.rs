//! Writes the streams of a run into one MCAP file.
//!
//! Chunks are zstd-compressed on the writing thread (`compression_threads(0)`): closing a
//! chunk compresses and writes it inline and takes milliseconds, so a writer belongs in the
//! recorder process, never in a real-time loop.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Attachment, Compression, WriteOptions};
use rsm_ipc::Stream;

use crate::schema::{
    CDR_LE_HEADER, MESSAGE_ENCODING, RecordedSample, SCHEMA_ENCODING, StreamSchema, TYPE_NAME_KEY,
    encode_message, stream_schema, topic,
};
use crate::{CONFIG_ATTACHMENT, CONFIG_MEDIA_TYPE, FORMAT, METADATA_NAME};

/// Default target size of an uncompressed chunk: about 0.4 s of a 4 kHz run. A process
/// killed with `kill -9` loses at most the chunk being written (and what the OS had not
/// written yet); [`RecordingWriter::flush`] bounds that further.
pub const DEFAULT_CHUNK_SIZE_BYTES: u64 = 1024 * 1024;

/// What a recording says about itself.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordingInfo {
    /// The run id.
    pub run_id: String,
    /// The resolved configuration of the run, as TOML; stored as the attachment
    /// `config.toml`.
    pub config_toml: String,
}

/// Writer settings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriterOptions {
    /// Target size of an uncompressed chunk in bytes.
    pub chunk_size_bytes: u64,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            chunk_size_bytes: DEFAULT_CHUNK_SIZE_BYTES,
        }
    }
}

/// Failure to start a recording.
#[derive(Debug, thiserror::Error)]
pub enum CreateError {
    /// The file could not be created.
    #[error("cannot create recording {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The reason.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP header, schemas, channels, metadata or configuration could not be written.
    #[error("cannot start recording {}: {source}", path.display())]
    Mcap {
        /// The file (`<stream>` when writing to a caller's stream).
        path: PathBuf,
        /// The reason.
        #[source]
        source: mcap::McapError,
    },
}

/// Failure to write a message or to flush.
#[derive(Debug, thiserror::Error)]
#[error("cannot write to recording {}: {source}", path.display())]
pub struct WriteError {
    /// The file.
    pub path: PathBuf,
    /// The reason.
    #[source]
    pub source: mcap::McapError,
}

impl WriteError {
    /// The innermost reason: for an I/O failure the OS's message (e.g. `No space left on
    /// device (os error 28)`), otherwise the MCAP error's.
    pub fn reason(&self) -> String {
        mcap_reason(&self.source)
    }
}

/// The innermost reason of an MCAP error (the I/O error inside, if it is one).
fn mcap_reason(source: &mcap::McapError) -> String {
    match source {
        mcap::McapError::Io(e) => e.to_string(),
        other => other.to_string(),
    }
}

/// Failure to finish a recording.
#[derive(Debug, thiserror::Error)]
pub enum FinishError {
    /// The last chunk, the summary or the footer could not be written.
    #[error("cannot finish recording {}: {source}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The reason.
        #[source]
        source: mcap::McapError,
    },
    /// The file could not be flushed to the OS.
    #[error("cannot flush recording {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The reason.
        #[source]
        source: std::io::Error,
    },
}

impl FinishError {
    /// The innermost reason, as [`WriteError::reason`].
    pub fn reason(&self) -> String {
        match self {
            FinishError::Mcap { source, .. } => mcap_reason(source),
            FinishError::Io { source, .. } => source.to_string(),
        }
    }
}

/// Messages written per stream.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WrittenCounts(BTreeMap<Stream, u64>);

impl WrittenCounts {
    /// Messages written to `stream`.
    pub fn get(&self, stream: Stream) -> u64 {
        self.0.get(&stream).copied().unwrap_or(0)
    }

    /// Messages written to all streams.
    pub fn total(&self) -> u64 {
        self.0.values().sum()
    }
}

/// Writes one recording: a channel per [`Stream`], declared up front; the configuration
/// first, then the messages.
pub struct RecordingWriter<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    path: PathBuf,
    channel_ids: BTreeMap<Stream, u16>,
    counts: WrittenCounts,
    buffer: Vec<u8>,
}

impl<W: Write + Seek> core::fmt::Debug for RecordingWriter<W> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("path", &self.path)
            .field("counts", &self.counts)
            .finish_non_exhaustive()
    }
}

impl RecordingWriter<BufWriter<File>> {
    /// Creates the file `path` (replacing an existing one) and starts the recording.
    pub fn create(
        path: &Path,
        info: &RecordingInfo,
        options: &WriterOptions,
    ) -> Result<Self, CreateError> {
        let file = File::create(path).map_err(|source| CreateError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::start(BufWriter::new(file), path.to_owned(), info, options)
    }
}

impl<W: Write + Seek> RecordingWriter<W> {
    /// Starts a recording in a caller's stream (errors name it `<stream>`).
    pub fn new(out: W, info: &RecordingInfo, options: &WriterOptions) -> Result<Self, CreateError> {
        Self::start(out, PathBuf::from("<stream>"), info, options)
    }

    fn start(
        out: W,
        path: PathBuf,
        info: &RecordingInfo,
        options: &WriterOptions,
    ) -> Result<Self, CreateError> {
        let mcap_error = |source| CreateError::Mcap {
            path: path.clone(),
            source,
        };
        let mut mcap = WriteOptions::new()
            .profile("ros2")
            .compression(Some(Compression::Zstd))
            .compression_threads(0)
            .chunk_size(Some(options.chunk_size_bytes))
            .create(out)
            .map_err(mcap_error)?;

        let created_unix_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        mcap.write_metadata(&Metadata {
            name: METADATA_NAME.to_owned(),
            metadata: BTreeMap::from([
                ("format".to_owned(), FORMAT.to_owned()),
                ("run_id".to_owned(), info.run_id.clone()),
                ("created_unix_ns".to_owned(), created_unix_ns.to_string()),
                (
                    "writer".to_owned(),
                    concat!("rsm-recordings ", env!("CARGO_PKG_VERSION")).to_owned(),
                ),
            ]),
        })
        .map_err(mcap_error)?;
        mcap.attach(&Attachment {
            log_time: 0,
            create_time: 0,
            name: CONFIG_ATTACHMENT.to_owned(),
            media_type: CONFIG_MEDIA_TYPE.to_owned(),
            data: info.config_toml.as_bytes().into(),
        })
        .map_err(mcap_error)?;

        let mut channel_ids = BTreeMap::new();
        for stream in Stream::ALL {
            let id = add_channel(&mut mcap, &stream_schema(stream)).map_err(mcap_error)?;
            channel_ids.insert(stream, id);
        }
        Ok(Self {
            mcap,
            path,
            channel_ids,
            counts: WrittenCounts::default(),
            buffer: Vec::with_capacity(CDR_LE_HEADER.len() + 256),
        })
    }

    /// Writes `sample` to its stream's channel. `log_time_ns` is when the recorder received
    /// it (CLOCK_MONOTONIC, or simulated time in lockstep); the MCAP sequence number is the
    /// sample's `seq` modulo 2^32.
    pub fn write<T: RecordedSample>(
        &mut self,
        sample: &T,
        log_time_ns: u64,
    ) -> Result<(), WriteError> {
        let channel_id = self
            .channel_ids
            .get(&T::STREAM)
            .copied()
            .unwrap_or_default();
        self.buffer.clear();
        encode_message(sample, &mut self.buffer);
        let body = self.buffer.get(CDR_LE_HEADER.len()..).unwrap_or_default();
        let sequence = first_word(body) as u32;
        self.mcap
            .write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence,
                    log_time: log_time_ns,
                    publish_time: log_time_ns,
                },
                &self.buffer,
            )
            .map_err(|source| WriteError {
                path: self.path.clone(),
                source,
            })?;
        *self.counts.0.entry(T::STREAM).or_insert(0) += 1;
        Ok(())
    }

    /// Ends the current chunk and hands everything written so far to the OS, so it survives
    /// a crash of this process.
    pub fn flush(&mut self) -> Result<(), WriteError> {
        self.mcap.flush().map_err(|source| WriteError {
            path: self.path.clone(),
            source,
        })
    }

    /// Messages written so far, per stream.
    pub fn counts(&self) -> &WrittenCounts {
        &self.counts
    }

    /// Writes the last chunk, the summary (statistics, indexes) and the footer, and flushes.
    pub fn finish(self) -> Result<WrittenCounts, FinishError> {
        self.finish_into_inner().map(|(_, counts)| counts)
    }

    /// [`RecordingWriter::finish`], handing back the output stream. If finishing fails, the
    /// MCAP writer writes nothing more (the file reads as truncated where the failure cut
    /// it).
    pub fn finish_into_inner(mut self) -> Result<(W, WrittenCounts), FinishError> {
        if let Err(source) = self.mcap.finish() {
            let path = self.path.clone();
            // The MCAP writer would try to finish again when dropped, writing the summary
            // once more after the part that failed: hand its output back untouched instead.
            drop(self.abandon());
            return Err(FinishError::Mcap { path, source });
        }
        let mut out = self.mcap.into_inner();
        out.flush().map_err(|source| FinishError::Io {
            path: self.path.clone(),
            source,
        })?;
        Ok((out, self.counts))
    }

    /// Gives up the recording (after a write error): hands back the output stream without
    /// writing anything more to it (no last chunk, no summary, no footer), so the output
    /// holds exactly what was written before, which [`crate::read_recording`] reads as a
    /// truncated recording. Of a [`std::io::BufWriter`], take the file with `into_parts`
    /// to keep its unwritten bytes out too.
    pub fn abandon(self) -> W {
        self.mcap.into_inner()
    }
}

/// The first 8-byte word of a body (every sample's `seq`).
fn first_word(body: &[u8]) -> u64 {
    body.first_chunk::<8>()
        .map_or(0, |w| u64::from_le_bytes(*w))
}

fn add_channel<W: Write + Seek>(
    mcap: &mut mcap::Writer<W>,
    schema: &StreamSchema,
) -> Result<u16, mcap::McapError> {
    let schema_id = mcap.add_schema(
        schema.schema_name,
        SCHEMA_ENCODING,
        schema.schema_text.as_bytes(),
    )?;
    mcap.add_channel(
        schema_id,
        &topic(schema.stream),
        MESSAGE_ENCODING,
        &BTreeMap::from([(TYPE_NAME_KEY.to_owned(), schema.type_name.to_owned())]),
    )
}

#[cfg(test)]
mod tests {
    use std::io::{Cursor, Seek, SeekFrom, Write};

    use rsm_ipc::{Measurement, Setpoint};

    use super::*;
    use crate::read_recording_bytes;

    /// A disk of `capacity` bytes: a write is cut at the capacity, and the next one fails
    /// with `ENOSPC`, as a full filesystem does.
    struct SmallDisk {
        bytes: Cursor<Vec<u8>>,
        capacity: u64,
    }

    impl Write for SmallDisk {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            let room = self.capacity.saturating_sub(self.bytes.position());
            if room == 0 && !buf.is_empty() {
                return Err(std::io::Error::from_raw_os_error(ENOSPC));
            }
            let n = buf.len().min(usize::try_from(room).unwrap_or(usize::MAX));
            self.bytes.write(&buf[..n])
        }

        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl Seek for SmallDisk {
        fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
            self.bytes.seek(pos)
        }
    }

    /// `ENOSPC` on Linux.
    const ENOSPC: i32 = 28;

    fn info() -> RecordingInfo {
        RecordingInfo {
            run_id: "full-disk".to_owned(),
            config_toml: "# test\n".to_owned(),
        }
    }

    /// A disk that fills in the middle of a chunk: the write fails with the OS's reason,
    /// and the bytes that reached the disk, abandoned as they are, read back as a truncated
    /// recording holding every sample of every chunk completed before the failure (all
    /// that was flushed) without a gap in `seq`, and nothing after the failure.
    #[test]
    fn a_disk_full_mid_chunk_leaves_every_flushed_sample_readable() {
        // Two samples a cycle take about 40 bytes compressed: a 100 kB disk fills after
        // about 2400 cycles, inside a chunk (flushed every 500 cycles).
        let disk = SmallDisk {
            bytes: Cursor::new(Vec::new()),
            capacity: 100_000,
        };
        let options = WriterOptions {
            chunk_size_bytes: 64 * 1024,
        };
        let mut writer = RecordingWriter::new(disk, &info(), &options).expect("header fits");
        let mut flushed = 0u64;
        let mut failure = None;
        for seq in 0..4000u64 {
            let m = Measurement {
                seq,
                t_sample_ns: seq * 250_000,
                ..Measurement::default()
            };
            let s = Setpoint {
                seq,
                ..Setpoint::default()
            };
            let written = writer
                .write(&s, seq)
                .and_then(|()| writer.write(&m, seq))
                .and_then(|()| {
                    if seq % 500 == 499 {
                        writer.flush()
                    } else {
                        Ok(())
                    }
                });
            match written {
                Ok(()) if seq % 500 == 499 => flushed = seq + 1,
                Ok(()) => {}
                Err(e) => {
                    failure = Some((seq, e.reason()));
                    break;
                }
            }
        }
        let (failed_at, reason) = failure.expect("the disk fills before the end");
        assert!(
            reason.contains("No space left on device"),
            "the OS's reason: {reason}"
        );
        assert!(
            (1000..4000).contains(&failed_at),
            "the disk fills mid-run: at cycle {failed_at}"
        );
        let bytes = writer.abandon().bytes.into_inner();
        assert_eq!(bytes.len(), 100_000, "the disk is full, nothing after it");
        let recording = read_recording_bytes(&bytes).expect("a truncated recording reads");
        assert!(!recording.integrity.complete);
        for seqs in [
            recording
                .samples::<Measurement>()
                .map(|m| m.seq)
                .collect::<Vec<_>>(),
            recording.samples::<Setpoint>().map(|s| s.seq).collect(),
        ] {
            let n = seqs.len() as u64;
            assert!(
                (flushed..=failed_at).contains(&n),
                "{n} samples read: at least the {flushed} flushed, none after cycle {failed_at}"
            );
            assert!(seqs.iter().zip(0..).all(|(&s, i)| s == i), "no gap in seq");
        }
    }

    /// Finishing on a full disk fails (never panics) with the OS's reason.
    #[test]
    fn a_finish_on_a_full_disk_fails_with_the_reason() {
        let disk = SmallDisk {
            bytes: Cursor::new(Vec::new()),
            capacity: 6_000,
        };
        let mut writer =
            RecordingWriter::new(disk, &info(), &WriterOptions::default()).expect("header fits");
        for seq in 0..200u64 {
            writer
                .write(
                    &Measurement {
                        seq,
                        ..Measurement::default()
                    },
                    seq,
                )
                .expect("in the open chunk");
        }
        let err = writer.finish().expect_err("the last chunk does not fit");
        assert!(err.reason().contains("No space left on device"), "{err}");
    }
}
