//! MCAP recordings of the rsm-hil sample streams: one file per run, one channel per
//! stream, every sample at full rate, and the run's resolved configuration inside, so a
//! recording describes itself.
//!
//! - [`schema`]: the encoding (CDR with `ros2msg` schemas over the `#[repr(C)]` bytes, and
//!   why), the per-type schemas.
//! - [`writer`]: [`RecordingWriter`], zstd chunks compressed on the writing thread.
//! - [`reader`]: [`read_recording`] back into typed samples, tolerant of truncated files.
//!
//! A file holds, in this order: the metadata record `rsm_hil` (format, run id, writer,
//! creation time), the attachment `config.toml`, a chunked data section with one channel per
//! [`rsm_ipc::Stream`] (topic `/<stream>`, schema `rsm_hil/msg/<Type>`, channel metadata
//! `type_name = rsm_hil::<Type>.v<N>`), and the summary.

pub mod reader;
pub mod schema;
pub mod writer;

pub use reader::{Integrity, ReadError, Recorded, Recording, read_recording, read_recording_bytes};
pub use schema::RecordedSample;
pub use writer::{RecordingInfo, RecordingWriter, WriterOptions, WrittenCounts};

/// Name of the metadata record that describes the recording.
pub const METADATA_NAME: &str = "rsm_hil";
/// Value of the `format` key of that record: the layout of the file this crate writes.
pub const FORMAT: &str = "rsm-hil recording v1";
/// Name of the attachment holding the resolved configuration.
pub const CONFIG_ATTACHMENT: &str = "config.toml";
/// Media type of that attachment.
pub const CONFIG_MEDIA_TYPE: &str = "application/toml";
