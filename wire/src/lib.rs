//! Wire protocol v1 between the rsm-hil host (the bridge) and a power-electronics I/O board.
//!
//! The specification is `docs/wire-protocol.md`; the C99 header `wire/c/rsm_wire.h`
//! implements the same frames for the board side. This crate is the contract with a board:
//! it depends on nothing of the HIL process set.
//!
//! - One UDP datagram is one frame: a 40-byte [`Header`], a payload of one fixed size per
//!   [`Kind`], and a CRC-32 trailer (IEEE, over header and payload), packed little-endian.
//! - [`decode`] checks a datagram and returns a [`Frame`] or the first [`WireError`] in
//!   the documented order; it never panics and never allocates.
//! - [`Frame::encode`] (any kind, into a caller slice) and the per-kind `encode` methods
//!   (into a `[u8; N]` of the kind's size) never allocate either.
//! - [`RxTracker`] classifies the periodic stream (MEAS on the host, ACT on the board) by
//!   session and period index: in order, gap, duplicate, late, stale, wrong session.
//! - [`Timestamps`] derives the round trip and the wire time from the four instants
//!   carried by MEAS and ACT without synchronised clocks.

mod codec;
mod timing;
mod tracker;

pub use codec::{decode, decode_prefix};
pub use timing::Timestamps;
pub use tracker::{DecodeErrorCounts, InvalidDatagram, Received, Rx, RxCounters, RxTracker};

/// The four bytes every frame starts with.
pub const MAGIC: [u8; 4] = *b"RSMW";
/// The protocol version this crate speaks.
pub const VERSION: u16 = 1;
/// Header length in bytes (every frame kind).
pub const HEADER_LEN: usize = 40;
/// CRC-32 trailer length in bytes.
pub const CRC_LEN: usize = 4;
/// The identification prefix (magic, version, kind) that every protocol version keeps.
pub const PREFIX_LEN: usize = 8;
/// No frame of any protocol version is shorter than header plus trailer.
pub const MIN_DATAGRAM_LEN: usize = HEADER_LEN + CRC_LEN;
/// No frame of any protocol version is longer than one unfragmented Ethernet UDP datagram.
pub const MAX_DATAGRAM_LEN: usize = 1472;
/// "No period": the value of a period-index field that refers to nothing yet.
pub const NO_PERIOD: u64 = u64::MAX;

/// Payload lengths in bytes.
pub const HELLO_PAYLOAD_LEN: usize = 24;
/// See [`HELLO_PAYLOAD_LEN`].
pub const HELLO_ACK_PAYLOAD_LEN: usize = 72;
/// See [`HELLO_PAYLOAD_LEN`].
pub const MEAS_PAYLOAD_LEN: usize = 208;
/// See [`HELLO_PAYLOAD_LEN`].
pub const ACT_PAYLOAD_LEN: usize = 80;
/// See [`HELLO_PAYLOAD_LEN`].
pub const STATUS_PAYLOAD_LEN: usize = 32;
/// See [`HELLO_PAYLOAD_LEN`].
pub const BYE_PAYLOAD_LEN: usize = 8;

/// Frame (datagram) lengths in bytes: header + payload + CRC.
pub const HELLO_FRAME_LEN: usize = HEADER_LEN + HELLO_PAYLOAD_LEN + CRC_LEN;
/// See [`HELLO_FRAME_LEN`].
pub const HELLO_ACK_FRAME_LEN: usize = HEADER_LEN + HELLO_ACK_PAYLOAD_LEN + CRC_LEN;
/// See [`HELLO_FRAME_LEN`].
pub const MEAS_FRAME_LEN: usize = HEADER_LEN + MEAS_PAYLOAD_LEN + CRC_LEN;
/// See [`HELLO_FRAME_LEN`].
pub const ACT_FRAME_LEN: usize = HEADER_LEN + ACT_PAYLOAD_LEN + CRC_LEN;
/// See [`HELLO_FRAME_LEN`].
pub const STATUS_FRAME_LEN: usize = HEADER_LEN + STATUS_PAYLOAD_LEN + CRC_LEN;
/// See [`HELLO_FRAME_LEN`].
pub const BYE_FRAME_LEN: usize = HEADER_LEN + BYE_PAYLOAD_LEN + CRC_LEN;
/// The longest v1 frame (MEAS): a receive buffer of this size plus one byte tells an
/// oversized datagram from a fitting one.
pub const MAX_FRAME_LEN: usize = MEAS_FRAME_LEN;

/// Header flag bits ([`Header`] offset 36). Bits not defined here must be zero.
pub mod header_flags {
    /// MEAS only: the payload's truth block is valid (an emulated board).
    pub const HAS_TRUTH: u32 = 1 << 0;
}

/// Board status bits of MEAS and STATUS (`board_status`). Undefined bits are reserved
/// (sent as zero, carried unchanged by the decoder).
pub mod board_status {
    /// Over the period that starts at this sample the board applies an older actuation:
    /// the ACT it needed (period k-1 for MEAS k) had not arrived by the update instant.
    pub const ACTUATION_HELD: u64 = 1 << 0;
    /// Since the previous MEAS an ACT arrived after its update instant (it was discarded).
    pub const ACTUATION_LATE: u64 = 1 << 1;
    /// The board's protection tripped (gates off); latched until a new session.
    pub const TRIP: u64 = 1 << 2;
    /// The board is in its safe state (zero vector, load-machine torque off) by its
    /// watchdog; latched until a new session.
    pub const WATCHDOG_SAFE_STATE: u64 = 1 << 3;
    /// Over the period that starts at this sample the board applies the zero vector by
    /// its miss policy (the needed ACT was missing).
    pub const ACTUATION_ZEROED: u64 = 1 << 4;
}

/// Option bits a HELLO requests and the HELLO_ACK grants (`options`).
pub mod hello_options {
    /// Send the truth block in every MEAS (an emulated board only).
    pub const WANT_TRUTH: u32 = 1 << 0;
    /// Lockstep: the board waits for ACT k before it samples k+1 (an emulated board only).
    pub const LOCKSTEP: u32 = 1 << 1;
}

/// Capability bits of HELLO_ACK (`capabilities`).
pub mod capabilities {
    /// The board can send truth (an emulated board).
    pub const HAS_TRUTH: u64 = 1 << 0;
    /// The board can run in lockstep (an emulated board).
    pub const LOCKSTEP: u64 = 1 << 1;
}

/// STATUS reason codes (`reason`); boards may define codes from 0x1000 on.
pub mod status_reason {
    /// `max_consecutive_misses` consecutive periods without a valid ACT: safe state.
    pub const MISS_LIMIT: u32 = 1;
    /// Nothing valid from the host for `watchdog_periods` periods: safe state.
    pub const HOST_SILENT: u32 = 2;
    /// Over-current trip (detail: board-specific).
    pub const TRIP_OVERCURRENT: u32 = 3;
    /// DC-link over- or under-voltage trip (detail: board-specific).
    pub const TRIP_DC_LINK: u32 = 4;
    /// Any other trip (detail: board-specific).
    pub const TRIP_OTHER: u32 = 5;
}

/// BYE reason codes (`reason`).
pub mod bye_reason {
    /// The run ended normally.
    pub const END_OF_RUN: u32 = 1;
    /// The peer's protocol version is not supported; detail: the version the sender speaks.
    pub const VERSION_UNSUPPORTED: u32 = 2;
    /// The HELLO's parameters cannot be met; detail: the HELLO payload offset of the field.
    pub const HELLO_REJECTED: u32 = 3;
    /// The operator or a signal stopped the sender.
    pub const SHUTDOWN: u32 = 4;
    /// The peer fell silent.
    pub const PEER_SILENT: u32 = 5;
    /// Any other error of the sender (detail: sender-specific).
    pub const ERROR: u32 = 6;
}

/// The frame kinds of v1 (header offset 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum Kind {
    /// Host -> board: open a session.
    Hello = 1,
    /// Board -> host: the session is open.
    HelloAck = 2,
    /// Board -> host, once per period: the measurement of sample k.
    Meas = 3,
    /// Host -> board, once per period: the actuation answering MEAS k.
    Act = 4,
    /// Board -> host: a state change (safe state, trip).
    Status = 5,
    /// Either side: the session ends.
    Bye = 6,
}

impl Kind {
    /// Every kind, in code order.
    pub const ALL: [Kind; 6] = [
        Kind::Hello,
        Kind::HelloAck,
        Kind::Meas,
        Kind::Act,
        Kind::Status,
        Kind::Bye,
    ];

    /// The kind of a code, if v1 defines it.
    pub const fn from_code(code: u16) -> Option<Kind> {
        match code {
            1 => Some(Kind::Hello),
            2 => Some(Kind::HelloAck),
            3 => Some(Kind::Meas),
            4 => Some(Kind::Act),
            5 => Some(Kind::Status),
            6 => Some(Kind::Bye),
            _ => None,
        }
    }

    /// The code on the wire.
    pub const fn code(self) -> u16 {
        self as u16
    }

    /// Payload length in bytes.
    pub const fn payload_len(self) -> usize {
        match self {
            Kind::Hello => HELLO_PAYLOAD_LEN,
            Kind::HelloAck => HELLO_ACK_PAYLOAD_LEN,
            Kind::Meas => MEAS_PAYLOAD_LEN,
            Kind::Act => ACT_PAYLOAD_LEN,
            Kind::Status => STATUS_PAYLOAD_LEN,
            Kind::Bye => BYE_PAYLOAD_LEN,
        }
    }

    /// Frame (datagram) length in bytes.
    pub const fn frame_len(self) -> usize {
        HEADER_LEN + self.payload_len() + CRC_LEN
    }
}

/// The header fields a sender chooses (magic, version, kind, payload length and flags
/// follow from the frame).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct Header {
    /// Session id: chosen by the board when it accepts a HELLO (never 0); in a HELLO, a
    /// host nonce that the HELLO_ACK echoes.
    pub session_id: u64,
    /// Period index k (MEAS k, ACT k answering it); see the spec for the other kinds.
    pub period: u64,
    /// The sender's send instant in ns of its own monotonic clock.
    pub send_ns: u64,
}

/// The board's behaviour when the ACT for a period has not arrived by its update instant.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum MissPolicy {
    /// Keep applying the last actuation.
    #[default]
    Hold = 0,
    /// Apply the zero vector.
    Zero = 1,
}

impl MissPolicy {
    /// The policy of a code, if v1 defines it.
    pub const fn from_code(code: u32) -> Option<MissPolicy> {
        match code {
            0 => Some(MissPolicy::Hold),
            1 => Some(MissPolicy::Zero),
            _ => None,
        }
    }
}

/// HELLO payload (host -> board). The header's version is the host's protocol version.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct Hello {
    /// Requested PWM/sampling period in ns.
    pub period_ns: u64,
    /// Consecutive periods without a valid ACT after which the board enters its safe state.
    pub max_consecutive_misses: u32,
    /// Periods without any valid frame from the host after which the board enters its safe
    /// state (the host is gone).
    pub watchdog_periods: u32,
    /// What the board applies over a period whose ACT is missing.
    pub miss_policy: MissPolicy,
    /// Requested options, see [`hello_options`].
    pub options: u32,
}

/// Length of the board name in HELLO_ACK.
pub const BOARD_NAME_LEN: usize = 32;

/// HELLO_ACK payload (board -> host). The header's session id is the new session.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct HelloAck {
    /// Accepted period in ns (the board may round the request to its timer).
    pub period_ns: u64,
    /// What the board can do, see [`capabilities`].
    pub capabilities: u64,
    /// The session id field of the HELLO this answers.
    pub host_nonce: u64,
    /// Accepted miss limit.
    pub max_consecutive_misses: u32,
    /// Accepted watchdog in periods.
    pub watchdog_periods: u32,
    /// Accepted miss policy.
    pub miss_policy: MissPolicy,
    /// Granted options (a subset of the HELLO's), see [`hello_options`].
    pub options: u32,
    /// Board name, UTF-8, NUL-padded.
    pub board_name: [u8; BOARD_NAME_LEN],
}

impl HelloAck {
    /// A board name field from a string: truncated to 32 bytes (at a character boundary),
    /// NUL-padded.
    pub fn name_field(name: &str) -> [u8; BOARD_NAME_LEN] {
        let mut out = [0_u8; BOARD_NAME_LEN];
        let mut end = name.len().min(BOARD_NAME_LEN);
        while !name.is_char_boundary(end) {
            end -= 1;
        }
        out[..end].copy_from_slice(&name.as_bytes()[..end]);
        out
    }

    /// The board name up to the first NUL, if it is UTF-8.
    pub fn name(&self) -> Option<&str> {
        let end = self
            .board_name
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(BOARD_NAME_LEN);
        std::str::from_utf8(&self.board_name[..end]).ok()
    }
}

/// The plant emulator's truth at sample k (an emulated board only). Its sequence number is
/// the header's period index.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Truth {
    /// Simulated time of the sampling instant in s.
    pub t_s: f64,
    /// True stator current (d, q) in A.
    pub i_dq_a: [f64; 2],
    /// True stator flux linkage (d, q) in Wb.
    pub psi_dq_wb: [f64; 2],
    /// RSM electromagnetic torque in N*m.
    pub torque_rsm_nm: f64,
    /// Load-machine torque in N*m.
    pub torque_load_nm: f64,
    /// Mechanical speed in rad/s.
    pub omega_m_rad_s: f64,
    /// Mechanical rotor angle in rad.
    pub theta_m_rad: f64,
    /// DC-link voltage in V.
    pub u_dc_v: f64,
    /// Voltage applied over the period ending at this sample, averaged, (d, q) in V.
    pub u_applied_dq_v: [f64; 2],
}

/// MEAS payload (board -> host): sample k, the header's period index.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Meas {
    /// Sampling instant in ns (board clock).
    pub t_sample_ns: u64,
    /// Phase currents (a, b, c) in A.
    pub i_abc_a: [f64; 3],
    /// Mechanical rotor angle in rad, wrapped to [0, 2*pi).
    pub theta_m_rad: f64,
    /// Mechanical speed in rad/s.
    pub omega_m_rad_s: f64,
    /// DC-link voltage in V.
    pub u_dc_v: f64,
    /// Status bits, see [`board_status`].
    pub board_status: u64,
    /// Period index of the ACT applied over the period that starts at this sample
    /// ([`NO_PERIOD`] when the zero vector or the safe state applies, or none arrived yet).
    pub applied_period: u64,
    /// The update instant (board clock, ns) at which that decision was taken: the instant
    /// ACT k-1 had to beat.
    pub update_ns: u64,
    /// Period index of the most recent valid ACT received ([`NO_PERIOD`] if none).
    pub last_act_period: u64,
    /// Board receive instant of that ACT (board clock, ns; 0 if none).
    pub last_act_rx_ns: u64,
    /// ACTs of this session that arrived after their update instant (cumulative).
    pub acts_late: u32,
    /// Periods of this session applied without their ACT, held or zeroed (cumulative).
    pub acts_missing: u32,
    /// Current run of consecutive periods without their ACT.
    pub consecutive_misses: u32,
    /// Datagrams the board dropped as malformed, wrong session, duplicate or stale
    /// (cumulative).
    pub frames_bad: u32,
    /// The emulator's truth (header flag `HAS_TRUTH`); `None` on a real board.
    pub truth: Option<Truth>,
}

/// ACT payload (host -> board): the actuation answering MEAS k, the header's period index.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Act {
    /// Duty cycles of the legs (a, b, c) in [0, 1], centre-aligned PWM.
    pub duty_abc: [f64; 3],
    /// Stator voltage reference (alpha, beta) in V.
    pub u_alpha_beta_v: [f64; 2],
    /// Load-machine speed reference in rad/s.
    pub speed_ref_rad_s: f64,
    /// RSM torque reference in N*m (informational).
    pub torque_ref_nm: f64,
    /// Controller status bits (the Actuation status of rsm-hil).
    pub controller_status: u64,
    /// Echo of MEAS k's header send instant (board clock, ns).
    pub meas_send_ns: u64,
    /// Host receive instant of MEAS k (host clock, ns).
    pub host_rx_ns: u64,
}

/// STATUS payload (board -> host).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct Status {
    /// Reason code, see [`status_reason`].
    pub reason: u32,
    /// Reason-specific detail.
    pub detail: u32,
    /// Status bits, see [`board_status`].
    pub board_status: u64,
    /// Period index of the most recent valid ACT received ([`NO_PERIOD`] if none).
    pub last_act_period: u64,
    /// Board receive instant of that ACT (board clock, ns).
    pub last_act_rx_ns: u64,
}

/// BYE payload (either side).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct Bye {
    /// Reason code, see [`bye_reason`].
    pub reason: u32,
    /// Reason-specific detail.
    pub detail: u32,
}

/// The payload of a frame, by kind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Payload {
    /// See [`Hello`].
    Hello(Hello),
    /// See [`HelloAck`].
    HelloAck(HelloAck),
    /// See [`Meas`].
    Meas(Meas),
    /// See [`Act`].
    Act(Act),
    /// See [`Status`].
    Status(Status),
    /// See [`Bye`].
    Bye(Bye),
}

impl Payload {
    /// The frame kind of this payload.
    pub const fn kind(&self) -> Kind {
        match self {
            Payload::Hello(_) => Kind::Hello,
            Payload::HelloAck(_) => Kind::HelloAck,
            Payload::Meas(_) => Kind::Meas,
            Payload::Act(_) => Kind::Act,
            Payload::Status(_) => Kind::Status,
            Payload::Bye(_) => Kind::Bye,
        }
    }
}

/// One decoded or to-be-encoded frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// The sender-chosen header fields.
    pub header: Header,
    /// The payload.
    pub payload: Payload,
}

impl Frame {
    /// The frame kind.
    pub const fn kind(&self) -> Kind {
        self.payload.kind()
    }

    /// The encoded length in bytes (the kind's fixed frame length).
    pub const fn encoded_len(&self) -> usize {
        self.kind().frame_len()
    }
}

/// The prefix of a datagram as far as it could be read: enough to name a peer's version.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Prefix {
    /// The protocol version field.
    pub version: u16,
    /// The kind code field.
    pub kind: u16,
}

/// Why a datagram is not a valid v1 frame (or a buffer too small to encode into).
/// Decoding checks in the order of the variants below (see the spec's table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// Shorter than any frame can be (or than the kind's length, with a valid CRC).
    #[error("datagram of {len} bytes is too short (expected {expected})")]
    TooShort {
        /// The datagram's length.
        len: usize,
        /// The length needed.
        expected: usize,
    },
    /// Longer than any frame can be (or than the kind's length, with a valid CRC).
    #[error("datagram of {len} bytes is too long (expected {expected})")]
    TooLong {
        /// The datagram's length.
        len: usize,
        /// The largest length allowed.
        expected: usize,
    },
    /// The CRC-32 trailer does not match the bytes before it.
    #[error("bad CRC-32: trailer {got:#010x}, computed {computed:#010x}")]
    BadCrc {
        /// The trailer's value.
        got: u32,
        /// The CRC-32 of the bytes before it.
        computed: u32,
    },
    /// Not an rsm-wire frame.
    #[error("bad magic {got:02x?} (expected \"RSMW\")")]
    BadMagic {
        /// The first four bytes.
        got: [u8; 4],
    },
    /// Another protocol version.
    #[error("protocol version {got} is not supported (this side speaks version {supported})")]
    Version {
        /// The frame's version.
        got: u16,
        /// The version this side speaks.
        supported: u16,
    },
    /// A kind code v1 does not define.
    #[error("unknown frame kind {kind}")]
    UnknownKind {
        /// The kind code.
        kind: u16,
    },
    /// The header's payload length disagrees with the kind.
    #[error("{kind:?} frame declares a payload of {got} bytes (expected {expected})")]
    LengthMismatch {
        /// The frame kind.
        kind: Kind,
        /// The header's payload length.
        got: u32,
        /// The kind's payload length.
        expected: u32,
    },
    /// Header flag bits that are undefined, or defined only for another kind.
    #[error("{kind:?} frame has reserved header flags {flags:#010x}")]
    ReservedFlags {
        /// The frame kind.
        kind: Kind,
        /// The offending bits.
        flags: u32,
    },
    /// A payload field with a value v1 does not define.
    #[error("{kind:?} frame has an invalid {field}")]
    BadField {
        /// The frame kind.
        kind: Kind,
        /// Which field.
        field: &'static str,
    },
    /// Encoding: the output buffer is shorter than the frame.
    #[error("output buffer of {len} bytes is too small for a {needed}-byte frame")]
    BufferTooSmall {
        /// The buffer's length.
        len: usize,
        /// The frame's length.
        needed: usize,
    },
}

/// The CRC-32 (IEEE 802.3, reflected, init and final XOR 0xFFFFFFFF) of `bytes`.
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}
