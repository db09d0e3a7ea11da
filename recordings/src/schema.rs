//! How samples are encoded in a recording: CDR (`cdr` message encoding) described by ROS 2
//! message schemas (`ros2msg` schema encoding), one channel per stream.
//!
//! # Why CDR and not JSON
//!
//! Foxglove, the `mcap` CLI and the Python `mcap-ros2-support` decoder all read
//! `ros2msg`/`cdr` channels. For these samples the CDR body *is* the `#[repr(C)]` layout in
//! little-endian byte order, so encoding is a copy of 8-byte words: no text formatting in the
//! recorder (24k messages/s at 4 kHz), exact `f64` bits and full-range `u64` values (a JSON
//! decoder in JavaScript rounds integers above 2^53), and messages about a third the size
//! of their JSON text.
//!
//! # Why the raw layout is valid CDR
//!
//! A message is the 4-byte encapsulation header `00 01 00 00` (CDR, little-endian,
//! options 0) followed by the body. In (XCDR1) CDR a primitive of size n is aligned to n
//! bytes, counted from the first byte after the encapsulation header; a fixed-size array
//! (`float64[3]`) is its elements back to back, without a length prefix. Every field here
//! is a `uint64` or `float64` (or an array of them) and sits at an offset that is a multiple
//! of 8 (asserted at compile time for every type, field by field, with `offset_of!`, by
//! [`rsm_ipc::sample_type!`]), so
//! CDR needs no padding and the body equals the struct's bytes. `tests/python_validation.rs`
//! checks that an independent decoder (`mcap-ros2-support`) reads every field back.
//!
//! # Names
//!
//! ROS 2 schema names must be `package/msg/Name` with `Name` matching `[A-Z][A-Za-z0-9]*`
//! (decoders reject others), so the MCAP schema name is `rsm_hil/msg/Measurement`; the
//! versioned type name (`rsm_hil::Measurement.v1`, [`rsm_ipc::SampleType::TYPE_NAME`]) is
//! the channel's `type_name` metadata and the first line of the schema text.

use rsm_ipc::{
    Actuation, ControllerState, CycleTiming, FieldKind, Measurement, PlantTruth, SampleType,
    Setpoint, Stream, StreamSample,
};

/// MCAP message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";
/// MCAP schema encoding of every schema.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// CDR encapsulation header: CDR (XCDR1), little-endian, no options.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Channel metadata key holding the versioned type name.
pub const TYPE_NAME_KEY: &str = "type_name";

/// The ROS 2 type of a field, e.g. `float64[3]`.
pub fn ros_type(kind: FieldKind) -> String {
    match kind {
        FieldKind::U64 => "uint64".to_owned(),
        FieldKind::F64 => "float64".to_owned(),
        FieldKind::F64Array(n) => format!("float64[{n}]"),
    }
}

/// The `ros2msg` schema text of a sample type, from its field table: a comment line with
/// the versioned type name, then `<ros type> <field name>` per field in layout order.
pub fn sample_schema_text<T: SampleType>() -> String {
    let mut text = format!(
        "# {}: #[repr(C)] sample of rsm-hil, 8-byte fields, little-endian CDR.\n",
        T::TYPE_NAME
    );
    for field in T::FIELDS {
        text.push_str(&ros_type(field.kind));
        text.push(' ');
        text.push_str(field.name);
        text.push('\n');
    }
    text
}

/// Appends the CDR body (no header) of `sample`: its words in layout order, little-endian
/// (which is the struct's bytes on a little-endian machine).
pub fn encode_sample_body<T: SampleType>(sample: &T, out: &mut Vec<u8>) {
    out.reserve(8 * T::WORDS);
    sample.for_each_word(|word| out.extend_from_slice(&word.bits().to_le_bytes()));
}

/// Decodes a CDR body of exactly `8 * T::WORDS` bytes; `None` for any other length.
pub fn decode_sample_body<T: SampleType>(body: &[u8]) -> Option<T> {
    let (words, rest) = body.as_chunks::<8>();
    if words.len() != T::WORDS || !rest.is_empty() {
        return None;
    }
    T::from_words(words.iter().map(|word| u64::from_le_bytes(*word)))
}

/// A sample type that can be recorded: its schema and its CDR encoding, all derived from
/// the sample type's one definition ([`rsm_ipc::sample_type!`]) but the MCAP schema name.
pub trait RecordedSample: StreamSample + PartialEq {
    /// MCAP schema name, `rsm_hil/msg/<Type>`.
    const SCHEMA_NAME: &'static str;
    /// Length of the CDR body (without the encapsulation header) in bytes.
    const BODY_LEN: usize = size_of::<Self>();

    /// The `ros2msg` schema text ([`sample_schema_text`]).
    fn schema_text() -> String {
        sample_schema_text::<Self>()
    }
    /// Appends the CDR body (no header) ([`encode_sample_body`]).
    fn encode_body(&self, out: &mut Vec<u8>) {
        encode_sample_body(self, out);
    }
    /// Decodes a CDR body of exactly [`RecordedSample::BODY_LEN`] bytes
    /// ([`decode_sample_body`]).
    fn decode_body(body: &[u8]) -> Option<Self> {
        decode_sample_body(body)
    }
}

/// The MCAP schema name of each recorded type: the ROS form of its versioned type name
/// (`rsm_hil::Measurement.v1` -> `rsm_hil/msg/Measurement`, a test checks it).
macro_rules! recorded_samples {
    ($($ty:ident => $schema:literal),+ $(,)?) => {
        $(impl RecordedSample for $ty {
            const SCHEMA_NAME: &'static str = $schema;
        })+
    };
}

recorded_samples!(
    Measurement => "rsm_hil/msg/Measurement",
    Setpoint => "rsm_hil/msg/Setpoint",
    Actuation => "rsm_hil/msg/Actuation",
    ControllerState => "rsm_hil/msg/ControllerState",
    PlantTruth => "rsm_hil/msg/PlantTruth",
    CycleTiming => "rsm_hil/msg/CycleTiming",
);

/// The schema of the previous `CycleTiming` layout (`rsm_hil::CycleTiming.v1`: the first
/// [`rsm_ipc::CYCLE_TIMING_V1_WORDS`] fields of version 2, all `uint64`), as recordings of
/// earlier versions declare it. The reader accepts it and pads each message with zeros to
/// the current layout, so old recordings read, replay and report.
pub fn cycle_timing_v1_schema() -> StreamSchema {
    let text = CycleTiming::schema_text();
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default().replace(
        <CycleTiming as SampleType>::TYPE_NAME,
        rsm_ipc::CYCLE_TIMING_V1_TYPE_NAME,
    );
    let mut v1 = format!("{header}\n");
    for line in lines.take(rsm_ipc::CYCLE_TIMING_V1_WORDS) {
        v1.push_str(line);
        v1.push('\n');
    }
    StreamSchema {
        stream: Stream::CycleTiming,
        type_name: rsm_ipc::CYCLE_TIMING_V1_TYPE_NAME,
        schema_name: <CycleTiming as RecordedSample>::SCHEMA_NAME,
        schema_text: v1,
        message_len: CDR_LE_HEADER.len() + 8 * rsm_ipc::CYCLE_TIMING_V1_WORDS,
    }
}

/// Appends the message of `sample` to `out`: the CDR encapsulation header, then the body.
/// The one encoding of a message, shared by the recording writer and the live view
/// (`rsm-hil run --live`), so both carry the same bytes.
pub fn encode_message<T: RecordedSample>(sample: &T, out: &mut Vec<u8>) {
    out.extend_from_slice(&CDR_LE_HEADER);
    sample.encode_body(out);
}

/// The MCAP topic of a stream, `/<stream name>`.
pub fn topic(stream: Stream) -> String {
    format!("/{}", stream.name())
}

/// What a recording declares about a stream's channel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StreamSchema {
    /// The stream.
    pub stream: Stream,
    /// The versioned type name (channel metadata `type_name`).
    pub type_name: &'static str,
    /// The MCAP schema name.
    pub schema_name: &'static str,
    /// The `ros2msg` schema text.
    pub schema_text: String,
    /// Length of a message: encapsulation header and body, in bytes.
    pub message_len: usize,
}

fn schema_of<T: RecordedSample>() -> StreamSchema {
    StreamSchema {
        stream: T::STREAM,
        type_name: T::TYPE_NAME,
        schema_name: T::SCHEMA_NAME,
        schema_text: T::schema_text(),
        message_len: CDR_LE_HEADER.len() + T::BODY_LEN,
    }
}

/// The schema of each stream.
pub fn stream_schema(stream: Stream) -> StreamSchema {
    match stream {
        Stream::Measurement => schema_of::<Measurement>(),
        Stream::Actuation => schema_of::<Actuation>(),
        Stream::Setpoint => schema_of::<Setpoint>(),
        Stream::ControllerState => schema_of::<ControllerState>(),
        Stream::PlantTruth => schema_of::<PlantTruth>(),
        Stream::CycleTiming => schema_of::<CycleTiming>(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rsm_ipc::fixtures::Fixture;

    fn round_trip<T: RecordedSample + Fixture>() {
        for k in [0, 1, 17, u64::from(u32::MAX) + 5] {
            let sample = T::fixture(k);
            let mut body = Vec::new();
            sample.encode_body(&mut body);
            assert_eq!(body.len(), T::BODY_LEN);
            assert_eq!(T::decode_body(&body), Some(sample), "{}", T::TYPE_NAME);
            // seq is the first word.
            assert_eq!(
                body.first_chunk::<8>().map(|w| u64::from_le_bytes(*w)),
                Some(k)
            );
        }
        assert_eq!(T::decode_body(&[0; 7]), None);
        assert_eq!(T::decode_body(&vec![0; T::BODY_LEN + 8]), None);
    }

    #[test]
    fn every_type_round_trips_through_cdr() {
        round_trip::<Measurement>();
        round_trip::<Setpoint>();
        round_trip::<Actuation>();
        round_trip::<ControllerState>();
        round_trip::<PlantTruth>();
        round_trip::<CycleTiming>();
    }

    /// The schema name is the ROS form of the versioned type name (`pkg::Name.vN` ->
    /// `pkg/msg/Name`), and the schema text lists one field per 8-byte word group.
    fn names_agree<T: RecordedSample>() {
        let (package, rest) = T::TYPE_NAME.split_once("::").unwrap_or_default();
        let (name, version) = rest.split_once(".v").unwrap_or_default();
        assert_eq!(T::SCHEMA_NAME, format!("{package}/msg/{name}"));
        assert!(version.parse::<u32>().is_ok(), "{}", T::TYPE_NAME);
        let text = T::schema_text();
        assert!(text.starts_with(&format!("# {}:", T::TYPE_NAME)));
        let words: usize = text
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| {
                let ty = l.split_whitespace().next().unwrap_or_default();
                ty.strip_prefix("float64[")
                    .and_then(|n| n.strip_suffix(']'))
                    .map_or(1, |n| n.parse().unwrap_or(0))
            })
            .sum();
        assert_eq!(words * 8, T::BODY_LEN, "{}", T::TYPE_NAME);
    }

    #[test]
    fn every_stream_has_its_types_schema() {
        for stream in Stream::ALL {
            assert_eq!(stream_schema(stream).stream, stream);
        }
        assert_eq!(stream_schema(Stream::Setpoint).message_len, 4 + 24);
    }

    #[test]
    fn schema_names_and_texts_match_the_types() {
        names_agree::<Measurement>();
        names_agree::<Setpoint>();
        names_agree::<Actuation>();
        names_agree::<ControllerState>();
        names_agree::<PlantTruth>();
        names_agree::<CycleTiming>();
        assert_eq!(
            Measurement::schema_text(),
            "# rsm_hil::Measurement.v1: #[repr(C)] sample of rsm-hil, 8-byte fields, little-endian CDR.\n\
             uint64 seq\nuint64 t_sample_ns\nfloat64[3] i_abc_a\nfloat64 theta_m_rad\n\
             float64 omega_m_rad_s\nfloat64 u_dc_v\n"
        );
    }

    rsm_ipc::sample_type! {
        /// A sample made for this test.
        pub struct Probe as "rsm_hil::Probe.v1" {
            /// Sequence number.
            seq: u64 [""],
            /// A pair in V.
            pair_v: [f64; 2] ["V"],
        }
    }

    rsm_ipc::sample_type! {
        /// [`Probe`] with one field added to its definition, and nothing else.
        pub struct ProbeWithCount as "rsm_hil::ProbeWithCount.v1" {
            /// Sequence number.
            seq: u64 [""],
            /// A pair in V.
            pair_v: [f64; 2] ["V"],
            /// The added field, a count.
            count: u64 [""],
        }
    }

    /// A field added to a sample's definition is in its schema and its CDR body without any
    /// change here: the schema gains exactly its line, the body its word, at its place.
    #[test]
    fn an_added_field_is_recorded() {
        let header = "#[repr(C)] sample of rsm-hil, 8-byte fields, little-endian CDR.\n";
        assert_eq!(
            sample_schema_text::<Probe>(),
            format!("# rsm_hil::Probe.v1: {header}uint64 seq\nfloat64[2] pair_v\n")
        );
        assert_eq!(
            sample_schema_text::<ProbeWithCount>(),
            format!(
                "# rsm_hil::ProbeWithCount.v1: {header}uint64 seq\nfloat64[2] pair_v\nuint64 count\n"
            )
        );
        let sample = ProbeWithCount {
            seq: 3,
            pair_v: [0.5, -1.0],
            count: 0x0102_0304_0506_0708,
        };
        let mut body = Vec::new();
        encode_sample_body(&sample, &mut body);
        let mut expected = Vec::new();
        expected.extend_from_slice(&3u64.to_le_bytes());
        expected.extend_from_slice(&0.5f64.to_le_bytes());
        expected.extend_from_slice(&(-1.0f64).to_le_bytes());
        expected.extend_from_slice(&[8, 7, 6, 5, 4, 3, 2, 1]);
        assert_eq!(body, expected);
        assert_eq!(decode_sample_body::<ProbeWithCount>(&body), Some(sample));
        assert_eq!(decode_sample_body::<ProbeWithCount>(&body[..24]), None);
        assert_eq!(decode_sample_body::<Probe>(&body), None);
        assert_eq!(
            decode_sample_body::<Probe>(&body[..24]),
            Some(Probe {
                seq: 3,
                pair_v: [0.5, -1.0]
            })
        );
    }
}
