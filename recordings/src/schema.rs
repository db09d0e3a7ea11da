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
//! of 8 (asserted at compile time for every type, field by field, with `offset_of!`), so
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
    Actuation, ControllerState, CycleTiming, Measurement, PlantTruth, SampleType, Setpoint, Stream,
    StreamSample,
};

/// MCAP message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";
/// MCAP schema encoding of every schema.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// CDR encapsulation header: CDR (XCDR1), little-endian, no options.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Channel metadata key holding the versioned type name.
pub const TYPE_NAME_KEY: &str = "type_name";

/// A field type of a recorded sample: 8-byte words, little-endian.
pub trait CdrField: Sized {
    /// The ROS 2 type, e.g. `float64[3]`.
    fn ros_type() -> String;
    /// Appends the little-endian bytes.
    fn put(&self, out: &mut Vec<u8>);
    /// Takes the field from the front of `bytes`, advancing it; `None` if too short.
    fn take(bytes: &mut &[u8]) -> Option<Self>;
}

fn take_word(bytes: &mut &[u8]) -> Option<[u8; 8]> {
    let (word, rest) = bytes.split_first_chunk::<8>()?;
    *bytes = rest;
    Some(*word)
}

impl CdrField for u64 {
    fn ros_type() -> String {
        "uint64".to_owned()
    }
    fn put(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
    fn take(bytes: &mut &[u8]) -> Option<Self> {
        take_word(bytes).map(u64::from_le_bytes)
    }
}

impl CdrField for f64 {
    fn ros_type() -> String {
        "float64".to_owned()
    }
    fn put(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
    fn take(bytes: &mut &[u8]) -> Option<Self> {
        take_word(bytes).map(f64::from_le_bytes)
    }
}

impl<const N: usize> CdrField for [f64; N] {
    fn ros_type() -> String {
        format!("float64[{N}]")
    }
    fn put(&self, out: &mut Vec<u8>) {
        for x in self {
            x.put(out);
        }
    }
    fn take(bytes: &mut &[u8]) -> Option<Self> {
        let mut values = [0.0; N];
        for x in &mut values {
            *x = f64::take(bytes)?;
        }
        Some(values)
    }
}

/// A sample type that can be recorded: its schema and its CDR encoding.
pub trait RecordedSample: StreamSample + PartialEq {
    /// MCAP schema name, `rsm_hil/msg/<Type>`.
    const SCHEMA_NAME: &'static str;
    /// Length of the CDR body (without the encapsulation header) in bytes.
    const BODY_LEN: usize = size_of::<Self>();

    /// The `ros2msg` schema text.
    fn schema_text() -> String;
    /// Appends the CDR body (no header).
    fn encode_body(&self, out: &mut Vec<u8>);
    /// Decodes a CDR body of exactly [`RecordedSample::BODY_LEN`] bytes.
    fn decode_body(body: &[u8]) -> Option<Self>;
}

/// Implements [`RecordedSample`] from the field list of a sample type and asserts at compile
/// time that the list is the struct's exact layout: every field at the offset of the sum of
/// the sizes before it, and the sizes adding up to the struct's size. Decoding builds the
/// struct from every listed field, so a missing field or a wrong type does not compile.
macro_rules! recorded_sample {
    ($ty:ident as $schema:literal { $($field:ident : $fty:ty),+ $(,)? }) => {
        const _: () = {
            let mut offset = 0;
            $(
                assert!(
                    core::mem::offset_of!($ty, $field) == offset,
                    concat!(stringify!($ty), "::", stringify!($field), " is not where the schema puts it")
                );
                assert!(core::mem::size_of::<$fty>() % 8 == 0);
                offset += core::mem::size_of::<$fty>();
            )+
            assert!(offset == core::mem::size_of::<$ty>(), concat!(stringify!($ty), " has fields the schema does not list"));
        };

        impl RecordedSample for $ty {
            const SCHEMA_NAME: &'static str = $schema;

            fn schema_text() -> String {
                let mut text = format!(
                    "# {}: #[repr(C)] sample of rsm-hil, 8-byte fields, little-endian CDR.\n",
                    <$ty as SampleType>::TYPE_NAME
                );
                $(
                    text.push_str(&<$fty as CdrField>::ros_type());
                    text.push(' ');
                    text.push_str(stringify!($field));
                    text.push('\n');
                )+
                text
            }

            fn encode_body(&self, out: &mut Vec<u8>) {
                $( CdrField::put(&self.$field, out); )+
            }

            fn decode_body(body: &[u8]) -> Option<Self> {
                if body.len() != Self::BODY_LEN {
                    return None;
                }
                let mut rest = body;
                Some(Self {
                    $( $field: <$fty as CdrField>::take(&mut rest)?, )+
                })
            }
        }
    };
}

recorded_sample!(Measurement as "rsm_hil/msg/Measurement" {
    seq: u64,
    t_sample_ns: u64,
    i_abc_a: [f64; 3],
    theta_m_rad: f64,
    omega_m_rad_s: f64,
    u_dc_v: f64,
});

recorded_sample!(Setpoint as "rsm_hil/msg/Setpoint" {
    seq: u64,
    torque_ref_nm: f64,
    speed_ref_rad_s: f64,
});

recorded_sample!(Actuation as "rsm_hil/msg/Actuation" {
    seq: u64,
    u_alpha_beta_v: [f64; 2],
    duty_abc: [f64; 3],
    t_ctrl_rx_ns: u64,
    t_ctrl_tx_ns: u64,
    ekf_ns: u64,
    feedback_ns: u64,
    preparation_ns: u64,
    qp_iterations: u64,
    status: u64,
});

recorded_sample!(ControllerState as "rsm_hil/msg/ControllerState" {
    seq: u64,
    i_meas_dq_a: [f64; 2],
    psi_est_dq_wb: [f64; 2],
    v_est_dq_v: [f64; 2],
    i_ref_dq_a: [f64; 2],
    psi_ref_dq_wb: [f64; 2],
    u_ref_dq_v: [f64; 2],
    u_cmd_dq_v: [f64; 2],
    omega_el_rad_s: f64,
    u_dc_v: f64,
    qp_status: u64,
    qp_iterations: u64,
});

recorded_sample!(PlantTruth as "rsm_hil/msg/PlantTruth" {
    seq: u64,
    t_s: f64,
    i_dq_a: [f64; 2],
    psi_dq_wb: [f64; 2],
    torque_rsm_nm: f64,
    torque_load_nm: f64,
    omega_m_rad_s: f64,
    theta_m_rad: f64,
    u_dc_v: f64,
    u_applied_dq_v: [f64; 2],
});

recorded_sample!(CycleTiming as "rsm_hil/msg/CycleTiming" {
    seq: u64,
    t_sample_ns: u64,
    t_ctrl_rx_ns: u64,
    t_ctrl_tx_ns: u64,
    t_act_rx_ns: u64,
    turnaround_ns: u64,
    transport_in_ns: u64,
    ekf_ns: u64,
    feedback_ns: u64,
    transport_out_ns: u64,
    flags: u64,
    wire_in_ns: u64,
    wire_out_ns: u64,
    board_status: u64,
    frames_lost: u64,
    frames_duplicated: u64,
    frames_reordered: u64,
    frames_bad_crc: u64,
    frames_malformed: u64,
    frames_wrong_session: u64,
    acts_late: u64,
    acts_missing: u64,
});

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
}
