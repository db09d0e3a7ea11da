//! Encoding and decoding, allocation-free: fields are written and read in wire order, so
//! the packed layout of the spec is the order of the `put`/`get` calls below.

use crate::{
    ACT_FRAME_LEN, Act, BOARD_NAME_LEN, BYE_FRAME_LEN, Bye, CRC_LEN, Frame, HELLO_ACK_FRAME_LEN,
    HELLO_FRAME_LEN, Header, Hello, HelloAck, Kind, MAGIC, MAX_DATAGRAM_LEN, MEAS_FRAME_LEN,
    MIN_DATAGRAM_LEN, Meas, MissPolicy, PREFIX_LEN, Payload, Prefix, STATUS_FRAME_LEN, Status,
    Truth, VERSION, WireError, header_flags,
};

/// Sequential little-endian writer over a frame buffer of the kind's exact size (the size
/// in the type lets the compiler drop every bounds check once the calls are inlined).
struct Put<'a, const N: usize> {
    buf: &'a mut [u8; N],
    at: usize,
}

impl<const N: usize> Put<'_, N> {
    #[inline(always)]
    fn bytes(&mut self, b: &[u8]) {
        self.buf[self.at..self.at + b.len()].copy_from_slice(b);
        self.at += b.len();
    }
    #[inline(always)]
    fn u16(&mut self, v: u16) {
        self.bytes(&v.to_le_bytes());
    }
    #[inline(always)]
    fn u32(&mut self, v: u32) {
        self.bytes(&v.to_le_bytes());
    }
    #[inline(always)]
    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    #[inline(always)]
    fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    #[inline(always)]
    fn f64s(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }
}

/// Sequential little-endian reader over a frame of the kind's exact size.
struct Get<'a, const N: usize> {
    buf: &'a [u8; N],
    at: usize,
}

impl<const N: usize> Get<'_, N> {
    #[inline(always)]
    fn array<const M: usize>(&mut self) -> [u8; M] {
        let mut out = [0_u8; M];
        out.copy_from_slice(&self.buf[self.at..self.at + M]);
        self.at += M;
        out
    }
    #[inline(always)]
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.array())
    }
    #[inline(always)]
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.array())
    }
    #[inline(always)]
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.array())
    }
    #[inline(always)]
    fn f64(&mut self) -> f64 {
        f64::from_bits(self.u64())
    }
    #[inline(always)]
    fn f64s<const M: usize>(&mut self) -> [f64; M] {
        let mut out = [0.0; M];
        for x in &mut out {
            *x = self.f64();
        }
        out
    }
}

/// Writes the header into `buf` (exactly the kind's frame length) and returns the writer
/// positioned at the payload. With [`end_frame`] it brackets the payload's `put_*` calls in
/// one function, so that every offset is a constant after inlining and no bounds check is
/// left (a closure in between kept the offsets at run time: 10 % of the MEAS codec time).
#[inline(always)]
fn begin_frame<'a, const N: usize>(
    buf: &'a mut [u8; N],
    kind: Kind,
    flags: u32,
    h: &Header,
) -> Put<'a, N> {
    debug_assert_eq!(N, kind.frame_len());
    let mut p = Put { buf, at: 0 };
    p.bytes(&MAGIC);
    p.u16(VERSION);
    p.u16(kind.code());
    p.u64(h.session_id);
    p.u64(h.period);
    p.u64(h.send_ns);
    p.u32(kind.payload_len() as u32);
    p.u32(flags);
    p
}

/// Appends the CRC-32 of everything before it (the payload must be complete).
#[inline(always)]
fn end_frame<const N: usize>(mut p: Put<'_, N>) {
    debug_assert_eq!(p.at, N - CRC_LEN);
    let crc = crate::crc32(&p.buf[..N - CRC_LEN]);
    p.u32(crc);
}

/// Encodes one frame kind: header, the payload's `put_*` calls, CRC.
macro_rules! encode_frame {
    ($out:expr, $kind:expr, $flags:expr, $header:expr, $put:ident($body:expr)) => {{
        let mut p = begin_frame($out, $kind, $flags, $header);
        $put(&mut p, $body);
        end_frame(p);
    }};
}

#[inline(always)]
fn put_hello<const N: usize>(p: &mut Put<N>, b: &Hello) {
    p.u64(b.period_ns);
    p.u32(b.max_consecutive_misses);
    p.u32(b.watchdog_periods);
    p.u32(b.miss_policy as u32);
    p.u32(b.options);
}

#[inline(always)]
fn put_hello_ack<const N: usize>(p: &mut Put<N>, b: &HelloAck) {
    p.u64(b.period_ns);
    p.u64(b.capabilities);
    p.u64(b.host_nonce);
    p.u32(b.max_consecutive_misses);
    p.u32(b.watchdog_periods);
    p.u32(b.miss_policy as u32);
    p.u32(b.options);
    p.bytes(&b.board_name);
}

#[inline(always)]
fn put_meas<const N: usize>(p: &mut Put<N>, b: &Meas) {
    p.u64(b.t_sample_ns);
    p.f64s(&b.i_abc_a);
    p.f64(b.theta_m_rad);
    p.f64(b.omega_m_rad_s);
    p.f64(b.u_dc_v);
    p.u64(b.board_status);
    p.u64(b.applied_period);
    p.u64(b.update_ns);
    p.u64(b.last_act_period);
    p.u64(b.last_act_rx_ns);
    p.u32(b.acts_late);
    p.u32(b.acts_missing);
    p.u32(b.consecutive_misses);
    p.u32(b.frames_bad);
    let t = b.truth.unwrap_or_default();
    p.f64(t.t_s);
    p.f64s(&t.i_dq_a);
    p.f64s(&t.psi_dq_wb);
    p.f64(t.torque_rsm_nm);
    p.f64(t.torque_load_nm);
    p.f64(t.omega_m_rad_s);
    p.f64(t.theta_m_rad);
    p.f64(t.u_dc_v);
    p.f64s(&t.u_applied_dq_v);
}

#[inline(always)]
fn put_act<const N: usize>(p: &mut Put<N>, b: &Act) {
    p.f64s(&b.duty_abc);
    p.f64s(&b.u_alpha_beta_v);
    p.f64(b.speed_ref_rad_s);
    p.f64(b.torque_ref_nm);
    p.u64(b.controller_status);
    p.u64(b.meas_send_ns);
    p.u64(b.host_rx_ns);
}

#[inline(always)]
fn put_status<const N: usize>(p: &mut Put<N>, b: &Status) {
    p.u32(b.reason);
    p.u32(b.detail);
    p.u64(b.board_status);
    p.u64(b.last_act_period);
    p.u64(b.last_act_rx_ns);
}

#[inline(always)]
fn put_bye<const N: usize>(p: &mut Put<N>, b: &Bye) {
    p.u32(b.reason);
    p.u32(b.detail);
}

const fn meas_flags(m: &Meas) -> u32 {
    if m.truth.is_some() {
        header_flags::HAS_TRUTH
    } else {
        0
    }
}

impl Hello {
    /// Encodes a HELLO frame.
    pub fn encode(&self, header: &Header, out: &mut [u8; HELLO_FRAME_LEN]) {
        encode_frame!(out, Kind::Hello, 0, header, put_hello(self));
    }
}

impl HelloAck {
    /// Encodes a HELLO_ACK frame.
    pub fn encode(&self, header: &Header, out: &mut [u8; HELLO_ACK_FRAME_LEN]) {
        encode_frame!(out, Kind::HelloAck, 0, header, put_hello_ack(self));
    }
}

impl Meas {
    /// Encodes a MEAS frame (header flag `HAS_TRUTH` set iff `truth` is `Some`).
    pub fn encode(&self, header: &Header, out: &mut [u8; MEAS_FRAME_LEN]) {
        encode_frame!(out, Kind::Meas, meas_flags(self), header, put_meas(self));
    }
}

impl Act {
    /// Encodes an ACT frame.
    pub fn encode(&self, header: &Header, out: &mut [u8; ACT_FRAME_LEN]) {
        encode_frame!(out, Kind::Act, 0, header, put_act(self));
    }
}

impl Status {
    /// Encodes a STATUS frame.
    pub fn encode(&self, header: &Header, out: &mut [u8; STATUS_FRAME_LEN]) {
        encode_frame!(out, Kind::Status, 0, header, put_status(self));
    }
}

impl Bye {
    /// Encodes a BYE frame.
    pub fn encode(&self, header: &Header, out: &mut [u8; BYE_FRAME_LEN]) {
        encode_frame!(out, Kind::Bye, 0, header, put_bye(self));
    }
}

impl Frame {
    /// Encodes the frame into the start of `out`; returns the frame length. Fails only if
    /// `out` is shorter than [`Frame::encoded_len`].
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, WireError> {
        let needed = self.encoded_len();
        let out_len = out.len();
        let Some(buf) = out.get_mut(..needed) else {
            return Err(WireError::BufferTooSmall {
                len: out.len(),
                needed,
            });
        };
        let h = &self.header;
        let too_small = WireError::BufferTooSmall {
            len: out_len,
            needed,
        };
        match &self.payload {
            Payload::Hello(b) => b.encode(h, buf.try_into().map_err(|_| too_small)?),
            Payload::HelloAck(b) => b.encode(h, buf.try_into().map_err(|_| too_small)?),
            Payload::Meas(b) => b.encode(h, buf.try_into().map_err(|_| too_small)?),
            Payload::Act(b) => b.encode(h, buf.try_into().map_err(|_| too_small)?),
            Payload::Status(b) => b.encode(h, buf.try_into().map_err(|_| too_small)?),
            Payload::Bye(b) => b.encode(h, buf.try_into().map_err(|_| too_small)?),
        }
        Ok(needed)
    }
}

/// Reads the identification prefix (version and kind code) of a datagram that starts with
/// the magic, without checking anything else: enough to name a peer's version in a
/// message. Errors: `TooShort` (fewer than 8 bytes) or `BadMagic`.
pub fn decode_prefix(bytes: &[u8]) -> Result<Prefix, WireError> {
    let Some(prefix) = bytes.first_chunk::<PREFIX_LEN>() else {
        return Err(WireError::TooShort {
            len: bytes.len(),
            expected: PREFIX_LEN,
        });
    };
    let mut g = Get { buf: prefix, at: 0 };
    let magic: [u8; 4] = g.array();
    if magic != MAGIC {
        return Err(WireError::BadMagic { got: magic });
    }
    Ok(Prefix {
        version: g.u16(),
        kind: g.u16(),
    })
}

/// Decodes one datagram. Checks, in this order (the first failing check is the error):
///
/// 1. length in [44, 1472] bytes (`TooShort`/`TooLong` with those bounds);
/// 2. the CRC-32 of all bytes but the last four equals the last four (`BadCrc`): so any
///    corruption in flight, also of the magic, version or kind, is a `BadCrc`;
/// 3. magic (`BadMagic`), 4. version (`Version`), 5. kind (`UnknownKind`);
/// 6. length equals the kind's frame length (`TooShort`/`TooLong` with that length);
/// 7. header payload length equals the kind's (`LengthMismatch`);
/// 8. no undefined header flag bits (`ReservedFlags`), 9. field values (`BadField`).
///
/// Never panics, never allocates.
pub fn decode(bytes: &[u8]) -> Result<Frame, WireError> {
    let len = bytes.len();
    if len < MIN_DATAGRAM_LEN {
        return Err(WireError::TooShort {
            len,
            expected: MIN_DATAGRAM_LEN,
        });
    }
    if len > MAX_DATAGRAM_LEN {
        return Err(WireError::TooLong {
            len,
            expected: MAX_DATAGRAM_LEN,
        });
    }
    let (body, trailer) = bytes.split_at(len - CRC_LEN);
    let got = u32::from_le_bytes([trailer[0], trailer[1], trailer[2], trailer[3]]);
    let computed = crate::crc32(body);
    if got != computed {
        return Err(WireError::BadCrc { got, computed });
    }
    let magic = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if magic != MAGIC {
        return Err(WireError::BadMagic { got: magic });
    }
    let version = u16::from_le_bytes([bytes[4], bytes[5]]);
    if version != VERSION {
        return Err(WireError::Version {
            got: version,
            supported: VERSION,
        });
    }
    let code = u16::from_le_bytes([bytes[6], bytes[7]]);
    let Some(kind) = Kind::from_code(code) else {
        return Err(WireError::UnknownKind { kind: code });
    };
    let expected = kind.frame_len();
    if len < expected {
        return Err(WireError::TooShort { len, expected });
    }
    if len > expected {
        return Err(WireError::TooLong { len, expected });
    }
    let wrong = WireError::TooShort { len, expected };
    // Each arm reads header and payload in one function (see `begin_frame`).
    macro_rules! parse_kind {
        ($n:expr, $get:ident) => {{
            let (header, flags, mut g) =
                parse_header::<{ $n }>(bytes.try_into().map_err(|_| wrong)?, kind)?;
            Ok(Frame {
                header,
                payload: $get(&mut g, flags)?,
            })
        }};
    }
    match kind {
        Kind::Hello => parse_kind!(HELLO_FRAME_LEN, get_hello),
        Kind::HelloAck => parse_kind!(HELLO_ACK_FRAME_LEN, get_hello_ack),
        Kind::Meas => parse_kind!(MEAS_FRAME_LEN, get_meas),
        Kind::Act => parse_kind!(ACT_FRAME_LEN, get_act),
        Kind::Status => parse_kind!(STATUS_FRAME_LEN, get_status),
        Kind::Bye => parse_kind!(BYE_FRAME_LEN, get_bye),
    }
}

/// Reads the header of a frame of the kind's exact size and checks its payload length and
/// flags; returns the header, the flags and the reader positioned at the payload.
#[inline(always)]
fn parse_header<const N: usize>(
    bytes: &[u8; N],
    kind: Kind,
) -> Result<(Header, u32, Get<'_, N>), WireError> {
    let mut g = Get { buf: bytes, at: 8 };
    let header = Header {
        session_id: g.u64(),
        period: g.u64(),
        send_ns: g.u64(),
    };
    let payload_len = g.u32();
    if payload_len as usize != kind.payload_len() {
        return Err(WireError::LengthMismatch {
            kind,
            got: payload_len,
            expected: kind.payload_len() as u32,
        });
    }
    let flags = g.u32();
    let allowed = if matches!(kind, Kind::Meas) {
        header_flags::HAS_TRUTH
    } else {
        0
    };
    if flags & !allowed != 0 {
        return Err(WireError::ReservedFlags {
            kind,
            flags: flags & !allowed,
        });
    }
    Ok((header, flags, g))
}

fn policy(kind: Kind, code: u32) -> Result<MissPolicy, WireError> {
    MissPolicy::from_code(code).ok_or(WireError::BadField {
        kind,
        field: "miss_policy",
    })
}

#[inline(always)]
fn get_hello<const N: usize>(g: &mut Get<N>, _flags: u32) -> Result<Payload, WireError> {
    Ok(Payload::Hello(Hello {
        period_ns: g.u64(),
        max_consecutive_misses: g.u32(),
        watchdog_periods: g.u32(),
        miss_policy: policy(Kind::Hello, g.u32())?,
        options: g.u32(),
    }))
}

#[inline(always)]
fn get_hello_ack<const N: usize>(g: &mut Get<N>, _flags: u32) -> Result<Payload, WireError> {
    Ok(Payload::HelloAck(HelloAck {
        period_ns: g.u64(),
        capabilities: g.u64(),
        host_nonce: g.u64(),
        max_consecutive_misses: g.u32(),
        watchdog_periods: g.u32(),
        miss_policy: policy(Kind::HelloAck, g.u32())?,
        options: g.u32(),
        board_name: g.array::<BOARD_NAME_LEN>(),
    }))
}

#[inline(always)]
fn get_meas<const N: usize>(g: &mut Get<N>, flags: u32) -> Result<Payload, WireError> {
    let mut m = Meas {
        t_sample_ns: g.u64(),
        i_abc_a: g.f64s(),
        theta_m_rad: g.f64(),
        omega_m_rad_s: g.f64(),
        u_dc_v: g.f64(),
        board_status: g.u64(),
        applied_period: g.u64(),
        update_ns: g.u64(),
        last_act_period: g.u64(),
        last_act_rx_ns: g.u64(),
        acts_late: g.u32(),
        acts_missing: g.u32(),
        consecutive_misses: g.u32(),
        frames_bad: g.u32(),
        truth: None,
    };
    if flags & header_flags::HAS_TRUTH != 0 {
        m.truth = Some(Truth {
            t_s: g.f64(),
            i_dq_a: g.f64s(),
            psi_dq_wb: g.f64s(),
            torque_rsm_nm: g.f64(),
            torque_load_nm: g.f64(),
            omega_m_rad_s: g.f64(),
            theta_m_rad: g.f64(),
            u_dc_v: g.f64(),
            u_applied_dq_v: g.f64s(),
        });
    } else if g.buf[g.at..N - CRC_LEN].iter().any(|&b| b != 0) {
        return Err(WireError::BadField {
            kind: Kind::Meas,
            field: "truth block (nonzero without HAS_TRUTH)",
        });
    }
    Ok(Payload::Meas(m))
}

#[inline(always)]
fn get_act<const N: usize>(g: &mut Get<N>, _flags: u32) -> Result<Payload, WireError> {
    Ok(Payload::Act(Act {
        duty_abc: g.f64s(),
        u_alpha_beta_v: g.f64s(),
        speed_ref_rad_s: g.f64(),
        torque_ref_nm: g.f64(),
        controller_status: g.u64(),
        meas_send_ns: g.u64(),
        host_rx_ns: g.u64(),
    }))
}

#[inline(always)]
fn get_status<const N: usize>(g: &mut Get<N>, _flags: u32) -> Result<Payload, WireError> {
    Ok(Payload::Status(Status {
        reason: g.u32(),
        detail: g.u32(),
        board_status: g.u64(),
        last_act_period: g.u64(),
        last_act_rx_ns: g.u64(),
    }))
}

#[inline(always)]
fn get_bye<const N: usize>(g: &mut Get<N>, _flags: u32) -> Result<Payload, WireError> {
    Ok(Payload::Bye(Bye {
        reason: g.u32(),
        detail: g.u32(),
    }))
}
