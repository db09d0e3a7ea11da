//! Reads a recording back into typed samples, tolerating a truncated file.
//!
//! The file is read front to back (no index needed): chunks are decompressed as a stream,
//! so a file cut anywhere (a recorder killed with `kill -9`) yields every message whose bytes
//! made it to disk, including those at the start of a cut chunk. A cut file has no summary;
//! [`Integrity`] says so. Anything else that is wrong (a bad CRC, a record that does not
//! parse before the end of the file, an unknown type or version) is an error that names the
//! file and the reason; nothing here panics on bad input.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::{MAGIC, McapError};
use rsm_ipc::Stream;

use crate::schema::{
    CDR_LE_HEADER, MESSAGE_ENCODING, RecordedSample, SCHEMA_ENCODING, TYPE_NAME_KEY, stream_schema,
};
use crate::{CONFIG_ATTACHMENT, FORMAT, METADATA_NAME};

/// Largest record (and uncompressed chunk) accepted, in bytes: far above what the writer
/// produces, far below what a damaged length field usually claims.
pub const RECORD_LENGTH_LIMIT: usize = 1 << 30;

/// Failure to read a recording.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("cannot read recording {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The reason.
        #[source]
        source: std::io::Error,
    },
    /// The file is empty.
    #[error("recording {} is empty (0 bytes)", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// The file does not start with the MCAP magic.
    #[error("{} is not an MCAP recording: {reason}", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The file is damaged before its end.
    #[error("recording {} is corrupt: {reason}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The recording was written in another format.
    #[error("recording {} has format `{found}`, this reader reads `{FORMAT}`", path.display())]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// The format the file declares.
        found: String,
    },
    /// A channel carries a type this reader does not know.
    #[error("recording {}: channel {topic} carries unknown type `{type_name}`", path.display())]
    UnknownSchema {
        /// The file.
        path: PathBuf,
        /// The channel's topic.
        topic: String,
        /// The type name it declares.
        type_name: String,
    },
    /// A channel carries a known type in a layout version this reader does not know.
    #[error(
        "recording {}: channel {topic} carries `{found}`, this reader knows version `{supported}`",
        path.display()
    )]
    UnknownSchemaVersion {
        /// The file.
        path: PathBuf,
        /// The channel's topic.
        topic: String,
        /// The versioned type name the channel declares.
        found: String,
        /// The version this reader knows.
        supported: &'static str,
    },
    /// A channel of a known type has a schema or encoding other than the one this reader
    /// writes.
    #[error("recording {}: channel {topic} ({type_name}): {reason}", path.display())]
    SchemaMismatch {
        /// The file.
        path: PathBuf,
        /// The channel's topic.
        topic: String,
        /// The type name.
        type_name: &'static str,
        /// What differs.
        reason: String,
    },
}

/// How complete a recording is.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Integrity {
    /// The file ends with its summary, footer and closing magic.
    pub complete: bool,
    /// The summary's statistics were read (a truncated file has none).
    pub summary_present: bool,
    /// Why reading stopped before the footer, if it did (a truncated file).
    pub truncated: Option<String>,
    /// Messages read.
    pub messages_read: u64,
    /// Messages the summary says the file holds, if the summary was read.
    pub messages_in_summary: Option<u64>,
    /// Messages in the summary that could not be read (0 for an intact file); unknown
    /// without a summary.
    pub messages_lost: Option<u64>,
    /// Sequence numbers missing inside each stream (samples never published, e.g. the
    /// answers a realtime controller skipped, or lost by the recorder).
    pub missing_seq: BTreeMap<Stream, u64>,
    /// Samples whose `seq` did not exceed the previous one's, per stream.
    pub out_of_order_seq: BTreeMap<Stream, u64>,
}

/// A sample and when the recorder logged it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recorded<T> {
    /// MCAP log time in ns.
    pub log_time_ns: u64,
    /// The sample.
    pub sample: T,
}

/// The messages of one stream: log times and the CDR bodies back to back.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
struct StreamData {
    log_times_ns: Vec<u64>,
    bodies: Vec<u8>,
}

/// A recording read back.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// The `rsm_hil` metadata record (format, run id, writer, creation time).
    pub metadata: BTreeMap<String, String>,
    /// The resolved configuration of the run (attachment `config.toml`).
    pub config_toml: Option<String>,
    /// How complete the file is.
    pub integrity: Integrity,
    streams: BTreeMap<Stream, StreamData>,
}

impl Recording {
    /// The samples of `T`'s stream, in file order.
    pub fn samples<T: RecordedSample>(&self) -> impl Iterator<Item = T> + '_ {
        self.recorded::<T>().map(|r| r.sample)
    }

    /// The samples of `T`'s stream with their log times, in file order.
    pub fn recorded<T: RecordedSample>(&self) -> impl Iterator<Item = Recorded<T>> + '_ {
        let data = self.streams.get(&T::STREAM);
        let bodies = data.map_or(&[][..], |d| &d.bodies[..]);
        let times = data.map_or(&[][..], |d| &d.log_times_ns[..]);
        bodies
            .chunks_exact(T::BODY_LEN)
            .zip(times)
            .filter_map(|(body, &log_time_ns)| {
                T::decode_body(body).map(|sample| Recorded {
                    log_time_ns,
                    sample,
                })
            })
    }

    /// Messages read from `stream`.
    pub fn count(&self, stream: Stream) -> usize {
        self.streams
            .get(&stream)
            .map_or(0, |d| d.log_times_ns.len())
    }
}

/// Reads the recording `path`.
pub fn read_recording(path: &Path) -> Result<Recording, ReadError> {
    let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse(&bytes, path)
}

/// Reads a recording held in memory (errors name it `<memory>`).
pub fn read_recording_bytes(bytes: &[u8]) -> Result<Recording, ReadError> {
    parse(bytes, Path::new("<memory>"))
}

/// A channel of the file, resolved to its stream.
struct ChannelOf {
    stream: Stream,
    topic: String,
    message_len: usize,
    /// Zero bytes appended to each body: a channel of a previous layout that is a prefix of
    /// the current one (`CycleTiming.v1`).
    pad: usize,
}

struct Parser<'p> {
    path: &'p Path,
    schemas: HashMap<u16, (String, String, Vec<u8>)>,
    channels: HashMap<u16, ChannelOf>,
    recording: Recording,
}

fn parse(bytes: &[u8], path: &Path) -> Result<Recording, ReadError> {
    if bytes.is_empty() {
        return Err(ReadError::Empty {
            path: path.to_owned(),
        });
    }
    if !bytes.starts_with(MAGIC) {
        let reason = if MAGIC.starts_with(bytes) {
            format!("{} bytes, shorter than the MCAP magic", bytes.len())
        } else {
            "it does not start with the MCAP magic".to_owned()
        };
        return Err(ReadError::NotMcap {
            path: path.to_owned(),
            reason,
        });
    }
    let mut parser = Parser {
        path,
        schemas: HashMap::new(),
        channels: HashMap::new(),
        recording: Recording::default(),
    };
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_record_length_limit(RECORD_LENGTH_LIMIT),
    );
    let unfinished = unfinished_chunk(bytes);
    // The zstd decoder decodes a block only once it also holds the next block's header, so the
    // last complete block of an unfinished frame is read only if the frame is closed after it.
    let fed: std::borrow::Cow<'_, [u8]> = match unfinished.as_ref().and_then(|u| u.frame_end) {
        Some(end) => {
            let mut fed = bytes[..end].to_vec();
            fed.extend_from_slice(&ZSTD_EMPTY_LAST_BLOCK);
            fed.into()
        }
        None => bytes.into(),
    };
    let mut remaining = &fed[..];
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let offset = fed.len() - remaining.len();
                let n = need.min(remaining.len());
                let (now, later) = remaining.split_at(n);
                let buffer = reader.insert(n);
                buffer.copy_from_slice(now);
                if let Some(unfinished) = &unfinished {
                    unfinished.patch(offset, buffer);
                }
                reader.notify_read(n);
                remaining = later;
            }
            Ok(LinearReadEvent::Record { opcode, data }) => {
                let read = fed.len() - remaining.len();
                let record = mcap::parse_record(opcode, data).map_err(|e| {
                    parser.corrupt(format!(
                        "{}: the {} does not parse: {e}",
                        locate(bytes, read),
                        record_name(opcode)
                    ))
                })?;
                parser.record(record).map_err(|e| located(e, bytes, read))?;
            }
            Err(McapError::UnexpectedEof) if remaining.is_empty() => {
                let mut reason = McapError::UnexpectedEof.to_string();
                if let Some(unfinished) = &unfinished {
                    reason.push_str(&format!(
                        "; the chunk at offset {} was never finished by its writer, its complete \
                         records were read",
                        unfinished.chunk_offset
                    ));
                }
                parser.recording.integrity.truncated = Some(reason);
                break;
            }
            Err(e) => {
                let read = fed.len() - remaining.len();
                return Err(parser.corrupt(format!("{}: {e}", locate(bytes, read))));
            }
        }
    }
    Ok(parser.finish())
}

/// A [`ReadError::Corrupt`] raised while the reader had read `read` bytes, with the place.
fn located(err: ReadError, bytes: &[u8], read: usize) -> ReadError {
    match err {
        ReadError::Corrupt { path, reason } => ReadError::Corrupt {
            path,
            reason: format!("{}: {reason}", locate(bytes, read)),
        },
        other => other,
    }
}

/// Where the streaming reader stopped, for an error message: the byte it had read up to
/// (the damage is before it) and the top-level record that byte belongs to, found by
/// following the records' length fields from the start (a record whose length field is
/// itself damaged is named as the last one that could be followed).
fn locate(bytes: &[u8], read: usize) -> String {
    const OPCODE_LEN: usize = 1 + 8;
    let last = read.saturating_sub(1);
    let mut at = MAGIC.len();
    let record = loop {
        let Some(&opcode) = bytes.get(at) else {
            break None;
        };
        let end = bytes
            .get(at + 1..)
            .and_then(|b| b.first_chunk::<8>())
            .and_then(|len| usize::try_from(u64::from_le_bytes(*len)).ok())
            .and_then(|len| (at + OPCODE_LEN).checked_add(len));
        match end {
            Some(end) if end <= last => at = end,
            _ => break Some((opcode, at)),
        }
    };
    match record {
        Some((opcode, at)) if last >= at => format!(
            "at byte {read} of {}, in the {} at offset {at}",
            bytes.len(),
            record_name(opcode)
        ),
        _ => format!(
            "at byte {read} of {}, in the record after offset {at}",
            bytes.len()
        ),
    }
}

/// The MCAP name of record `opcode`, e.g. `chunk record (opcode 0x06)`.
fn record_name(opcode: u8) -> String {
    use mcap::records::op;
    let name = match opcode {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        op::MESSAGE_INDEX => "message index",
        op::CHUNK_INDEX => "chunk index",
        op::ATTACHMENT => "attachment",
        op::ATTACHMENT_INDEX => "attachment index",
        op::STATISTICS => "statistics",
        op::METADATA => "metadata",
        op::METADATA_INDEX => "metadata index",
        op::SUMMARY_OFFSET => "summary offset",
        op::DATA_END => "data end",
        _ => "unknown",
    };
    format!("{name} record (opcode {opcode:#04x})")
}

/// A chunk the writer started but never finished: the file ends inside it, and its header
/// still holds the writer's placeholders (record length, sizes and CRC all ones), which the
/// writer overwrites only once the chunk is complete.
struct UnfinishedChunk {
    /// Offset of the chunk record (its opcode) in the file.
    chunk_offset: usize,
    /// Offset of the header's `compressed_size` field.
    compressed_size_at: usize,
    /// What the reader is shown instead: all of the record after the header, so the chunk
    /// runs to (beyond) the end of the file like any chunk cut by a truncation.
    compressed_size: [u8; 8],
    /// For a zstd chunk: where its last complete block ends, if the file goes on past it.
    frame_end: Option<usize>,
}

/// A raw zstd block of no bytes that ends its frame.
const ZSTD_EMPTY_LAST_BLOCK: [u8; 3] = [0x01, 0x00, 0x00];

/// The end of the last complete block of the (single, unfinished) zstd frame starting at
/// `start`, if bytes of an incomplete block follow it or the file ends right after it.
fn zstd_complete_blocks_end(bytes: &[u8], start: usize) -> Option<usize> {
    const MAGIC_ZSTD: [u8; 4] = [0x28, 0xb5, 0x2f, 0xfd];
    let frame = bytes.get(start..)?;
    if frame.get(..4)? != MAGIC_ZSTD {
        return None;
    }
    let descriptor = *frame.get(4)?;
    let single_segment = descriptor & 0x20 != 0;
    let dict_id_len = [0, 1, 2, 4][usize::from(descriptor & 0x03)];
    let content_size_len = match descriptor >> 6 {
        0 => usize::from(single_segment),
        1 => 2,
        2 => 4,
        _ => 8,
    };
    let mut at = 5 + usize::from(!single_segment) + dict_id_len + content_size_len;
    let mut complete = None;
    loop {
        let Some(header) = frame.get(at..at + 3) else {
            return complete.map(|end| start + end);
        };
        let header = u32::from(header[0]) | u32::from(header[1]) << 8 | u32::from(header[2]) << 16;
        if header & 1 != 0 {
            return None; // the frame is finished
        }
        let size = match (header >> 1) & 0x03 {
            1 => 1,
            _ => (header >> 3) as usize,
        };
        let end = at + 3 + size;
        if end > frame.len() {
            return Some(start + at);
        }
        complete = Some(end);
        at = end;
    }
}

impl UnfinishedChunk {
    /// Overwrites the part of the `compressed_size` field that falls into `buffer`, which holds
    /// the file's bytes from `offset` on.
    fn patch(&self, offset: usize, buffer: &mut [u8]) {
        for (k, &byte) in self.compressed_size.iter().enumerate() {
            let at = self.compressed_size_at + k;
            if let Some(slot) = at.checked_sub(offset).and_then(|i| buffer.get_mut(i)) {
                *slot = byte;
            }
        }
    }
}

/// Finds a chunk that the file ends inside and whose header claims more compressed data than
/// its record can hold: the placeholder header of a chunk whose writer was killed while
/// writing it. The streaming reader rejects such a header ("Chunk ended in the middle of a
/// record") before reading any of its records; showing it the record's remaining length as
/// the compressed size instead lets it decompress the chunk until the file ends, as for any
/// cut chunk. A chunk that ends inside the file is never touched, so a damaged complete chunk
/// is still an error.
fn unfinished_chunk(bytes: &[u8]) -> Option<UnfinishedChunk> {
    const OPCODE_LEN: usize = 1 + 8;
    // Start and end time, uncompressed size and CRC, compression string length.
    const BEFORE_COMPRESSION: usize = 8 + 8 + 8 + 4 + 4;
    let mut at = MAGIC.len();
    loop {
        let opcode = *bytes.get(at)?;
        let len = u64::from_le_bytes(*bytes.get(at + 1..)?.first_chunk::<8>()?);
        let body = at + OPCODE_LEN;
        let end = usize::try_from(len).ok().and_then(|l| body.checked_add(l));
        match end {
            Some(end) if end <= bytes.len() => {
                if opcode == mcap::records::op::FOOTER {
                    return None;
                }
                at = end;
            }
            _ if opcode == mcap::records::op::CHUNK => {
                let header = bytes.get(body..)?;
                let compression_len =
                    u32::from_le_bytes(*header.get(BEFORE_COMPRESSION - 4..)?.first_chunk::<4>()?);
                let compressed_size_at =
                    BEFORE_COMPRESSION.checked_add(compression_len as usize)?;
                let compressed_size =
                    u64::from_le_bytes(*header.get(compressed_size_at..)?.first_chunk::<8>()?);
                let header_len = compressed_size_at as u64 + 8;
                let available = len.checked_sub(header_len)?;
                let data_start = body + compressed_size_at + 8;
                let zstd = header.get(BEFORE_COMPRESSION..compressed_size_at) == Some(b"zstd");
                return (compressed_size > available).then(|| UnfinishedChunk {
                    chunk_offset: at,
                    compressed_size_at: body + compressed_size_at,
                    compressed_size: available.to_le_bytes(),
                    frame_end: zstd
                        .then(|| zstd_complete_blocks_end(bytes, data_start))
                        .flatten(),
                });
            }
            _ => return None,
        }
    }
}

impl Parser<'_> {
    fn corrupt(&self, reason: String) -> ReadError {
        ReadError::Corrupt {
            path: self.path.to_owned(),
            reason,
        }
    }

    fn record(&mut self, record: Record<'_>) -> Result<(), ReadError> {
        match record {
            Record::Schema { header, data } => {
                self.schemas
                    .insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            Record::Channel(channel) if !self.channels.contains_key(&channel.id) => {
                let resolved = self.resolve_channel(&channel)?;
                self.channels.insert(channel.id, resolved);
            }
            Record::Message { header, data } => {
                let Some(channel) = self.channels.get(&header.channel_id) else {
                    return Err(self.corrupt(format!(
                        "a message on channel {}, which was never declared",
                        header.channel_id
                    )));
                };
                let body = data
                    .strip_prefix(&CDR_LE_HEADER[..])
                    .filter(|_| data.len() == channel.message_len);
                let Some(body) = body else {
                    return Err(self.corrupt(format!(
                        "a message on {} is {} bytes long or lacks the CDR little-endian header; {} bytes with header 00 01 00 00 expected",
                        channel.topic,
                        data.len(),
                        channel.message_len
                    )));
                };
                let stream = self.recording.streams.entry(channel.stream).or_default();
                stream.log_times_ns.push(header.log_time);
                stream.bodies.extend_from_slice(body);
                stream.bodies.extend(std::iter::repeat_n(0_u8, channel.pad));
                self.recording.integrity.messages_read += 1;
            }
            Record::Attachment { header, data, .. } if header.name == CONFIG_ATTACHMENT => {
                let text = String::from_utf8(data.into_owned())
                    .map_err(|e| self.corrupt(format!("attachment {CONFIG_ATTACHMENT}: {e}")))?;
                self.recording.config_toml = Some(text);
            }
            Record::Metadata(metadata) if metadata.name == METADATA_NAME => {
                if let Some(found) = metadata.metadata.get("format")
                    && found != FORMAT
                {
                    return Err(ReadError::UnknownFormat {
                        path: self.path.to_owned(),
                        found: found.clone(),
                    });
                }
                self.recording.metadata = metadata.metadata;
            }
            Record::Statistics(statistics) => {
                self.recording.integrity.summary_present = true;
                self.recording.integrity.messages_in_summary = Some(statistics.message_count);
            }
            _ => {}
        }
        Ok(())
    }

    /// Maps a channel to its stream by the versioned type name, and checks its encoding and
    /// schema against this reader's.
    fn resolve_channel(&self, channel: &mcap::records::Channel) -> Result<ChannelOf, ReadError> {
        let topic = channel.topic.clone();
        let type_name = channel
            .metadata
            .get(TYPE_NAME_KEY)
            .cloned()
            .unwrap_or_default();
        let base = |name: &str| {
            name.split_once(".v")
                .map_or(name.to_owned(), |(b, _)| b.to_owned())
        };
        let schemas = Stream::ALL.map(stream_schema);
        let legacy = crate::schema::cycle_timing_v1_schema();
        let schema = if type_name == legacy.type_name {
            Some(&legacy)
        } else {
            schemas.iter().find(|s| s.type_name == type_name)
        };
        let Some(schema) = schema else {
            return Err(
                match schemas
                    .iter()
                    .find(|s| base(s.type_name) == base(&type_name))
                {
                    Some(known) => ReadError::UnknownSchemaVersion {
                        path: self.path.to_owned(),
                        topic,
                        found: type_name,
                        supported: known.type_name,
                    },
                    None => ReadError::UnknownSchema {
                        path: self.path.to_owned(),
                        topic,
                        type_name,
                    },
                },
            );
        };
        let mismatch = |reason: String| ReadError::SchemaMismatch {
            path: self.path.to_owned(),
            topic: topic.clone(),
            type_name: schema.type_name,
            reason,
        };
        if channel.message_encoding != MESSAGE_ENCODING {
            return Err(mismatch(format!(
                "message encoding `{}`, expected `{MESSAGE_ENCODING}`",
                channel.message_encoding
            )));
        }
        let Some((name, encoding, text)) = self.schemas.get(&channel.schema_id) else {
            return Err(mismatch(format!(
                "its schema {} was never declared",
                channel.schema_id
            )));
        };
        if name != schema.schema_name
            || encoding != SCHEMA_ENCODING
            || text.as_slice() != schema.schema_text.as_bytes()
        {
            return Err(mismatch(format!(
                "schema `{name}` ({encoding}) differs from `{}` ({SCHEMA_ENCODING}) of this reader",
                schema.schema_name
            )));
        }
        Ok(ChannelOf {
            stream: schema.stream,
            topic,
            message_len: schema.message_len,
            pad: stream_schema(schema.stream)
                .message_len
                .saturating_sub(schema.message_len),
        })
    }

    fn finish(mut self) -> Recording {
        let integrity = &mut self.recording.integrity;
        // The reader ends without an error only after the footer and the closing magic.
        integrity.complete = integrity.truncated.is_none();
        integrity.messages_lost = integrity
            .messages_in_summary
            .map(|n| n.saturating_sub(integrity.messages_read));
        for (&stream, data) in &self.recording.streams {
            let (missing, disorder) = seq_defects(
                &data.bodies,
                stream_schema(stream).message_len - CDR_LE_HEADER.len(),
            );
            integrity.missing_seq.insert(stream, missing);
            integrity.out_of_order_seq.insert(stream, disorder);
        }
        self.recording
    }
}

/// Missing and out-of-order sequence numbers in bodies of `body_len` bytes whose first word
/// is `seq`.
fn seq_defects(bodies: &[u8], body_len: usize) -> (u64, u64) {
    let mut missing = 0;
    let mut disorder = 0;
    let mut previous: Option<u64> = None;
    for body in bodies.chunks_exact(body_len) {
        let seq = body
            .first_chunk::<8>()
            .map_or(0, |w| u64::from_le_bytes(*w));
        match previous {
            Some(p) if seq > p => missing += seq - p - 1,
            Some(_) => disorder += 1,
            None => {}
        }
        previous = Some(seq);
    }
    (missing, disorder)
}
