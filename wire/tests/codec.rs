//! The codec: sizes, exact byte layout against golden vectors written independently of the
//! encoder (Python `struct` + `zlib.crc32`, frozen here as literals with their offsets),
//! round trips of every kind with the bits of every `f64` preserved, and every class of
//! malformed input with the documented error.

mod common;

use common::{encode, golden_frames, reseal};
use rsm_wire::{
    ACT_FRAME_LEN, Act, BYE_FRAME_LEN, Frame, HELLO_ACK_FRAME_LEN, HELLO_FRAME_LEN, Header,
    HelloAck, Kind, MEAS_FRAME_LEN, Meas, MissPolicy, Payload, Prefix, STATUS_FRAME_LEN,
    Timestamps, Truth, WireError, decode, decode_prefix,
};

/// GOLDEN_MEAS, 252 bytes.
const GOLDEN_MEAS: [u8; 252] = [
    0x52, 0x53, 0x4d, 0x57, //   0 magic
    0x01, 0x00, //   4 version
    0x03, 0x00, //   6 kind
    0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11, //   8 session_id
    0x2a, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, //  16 period
    0x07, 0xca, 0x9a, 0x3b, 0x00, 0x00, 0x00, 0x00, //  24 send_ns
    0xd0, 0x00, 0x00, 0x00, //  32 payload_len
    0x01, 0x00, 0x00, 0x00, //  36 flags
    0x18, 0xc6, 0x9a, 0x3b, 0x00, 0x00, 0x00, 0x00, //  40 t_sample_ns
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xf0, 0x3f, //  48 i_a
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x04, 0xc0, //  56 i_b
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xf8, 0x3f, //  64 i_c
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xe0, 0x3f, //  72 theta_m_rad
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x59, 0x40, //  80 omega_m_rad_s
    0x00, 0x00, 0x00, 0x00, 0x00, 0x80, 0x81, 0x40, //  88 u_dc_v
    0x11, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, //  96 board_status
    0x28, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // 104 applied_period
    0x19, 0xc6, 0x9a, 0x3b, 0x00, 0x00, 0x00, 0x00, // 112 update_ns
    0x29, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, // 120 last_act_period
    0xf0, 0xa2, 0x9a, 0x3b, 0x00, 0x00, 0x00, 0x00, // 128 last_act_rx_ns
    0x01, 0x00, 0x00, 0x00, // 136 acts_late
    0x02, 0x00, 0x00, 0x00, // 140 acts_missing
    0x03, 0x00, 0x00, 0x00, // 144 consecutive_misses
    0x04, 0x00, 0x00, 0x00, // 148 frames_bad
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xd0, 0x3f, // 152 truth.t_s
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x08, 0x40, // 160 truth.i_d
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x10, 0xc0, // 168 truth.i_q
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xc0, 0x3f, // 176 truth.psi_d
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xb0, 0xbf, // 184 truth.psi_q
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x40, // 192 truth.torque_rsm_nm
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xf0, 0xbf, // 200 truth.torque_load_nm
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x59, 0x40, // 208 truth.omega_m_rad_s
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xe0, 0x3f, // 216 truth.theta_m_rad
    0x00, 0x00, 0x00, 0x00, 0x00, 0x80, 0x81, 0x40, // 224 truth.u_dc_v
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x24, 0x40, // 232 truth.u_applied_d
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x34, 0xc0, // 240 truth.u_applied_q
    0xdf, 0x1e, 0xe8, 0x3c, // 248 crc32 = 0x3ce81edf
];

/// GOLDEN_ACT, 124 bytes.
const GOLDEN_ACT: [u8; 124] = [
    0x52, 0x53, 0x4d, 0x57, //   0 magic
    0x01, 0x00, //   4 version
    0x04, 0x00, //   6 kind
    0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11, //   8 session_id
    0x2a, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, //  16 period
    0x50, 0x8d, 0x9b, 0x3b, 0x00, 0x00, 0x00, 0x00, //  24 send_ns
    0x50, 0x00, 0x00, 0x00, //  32 payload_len
    0x00, 0x00, 0x00, 0x00, //  36 flags
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xe0, 0x3f, //  40 duty_a
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xd0, 0x3f, //  48 duty_b
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xe8, 0x3f, //  56 duty_c
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x29, 0x40, //  64 u_alpha
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x29, 0xc0, //  72 u_beta
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x59, 0x40, //  80 speed_ref_rad_s
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x08, 0x40, //  88 torque_ref_nm
    0x02, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, //  96 controller_status
    0x07, 0xca, 0x9a, 0x3b, 0x00, 0x00, 0x00, 0x00, // 104 meas_send_ns
    0x00, 0xc2, 0x8e, 0xed, 0x11, 0x00, 0x00, 0x00, // 112 host_rx_ns
    0x5e, 0x2d, 0xfc, 0xd1, // 120 crc32 = 0xd1fc2d5e
];

/// The frame sizes of the spec (docs/wire-protocol.md, "Frame sizes").
#[test]
fn frame_sizes_are_the_documented_ones() {
    let sizes: Vec<(Kind, usize, usize)> = Kind::ALL
        .iter()
        .map(|&k| (k, k.payload_len(), k.frame_len()))
        .collect();
    assert_eq!(
        sizes,
        vec![
            (Kind::Hello, 24, 68),
            (Kind::HelloAck, 72, 116),
            (Kind::Meas, 208, 252),
            (Kind::Act, 80, 124),
            (Kind::Status, 32, 76),
            (Kind::Bye, 8, 52),
        ]
    );
    assert_eq!(
        [
            HELLO_FRAME_LEN,
            HELLO_ACK_FRAME_LEN,
            MEAS_FRAME_LEN,
            ACT_FRAME_LEN,
            STATUS_FRAME_LEN,
            BYE_FRAME_LEN
        ],
        [68, 116, 252, 124, 76, 52]
    );
    for frame in golden_frames() {
        assert_eq!(encode(&frame).len(), frame.kind().frame_len());
    }
}

fn golden_meas() -> Frame {
    Frame {
        header: Header {
            session_id: 0x1122_3344_5566_7788,
            period: 42,
            send_ns: 1_000_000_007,
        },
        payload: Payload::Meas(Meas {
            t_sample_ns: 999_999_000,
            i_abc_a: [1.0, -2.5, 1.5],
            theta_m_rad: 0.5,
            omega_m_rad_s: 100.0,
            u_dc_v: 560.0,
            board_status: 0x11,
            applied_period: 40,
            update_ns: 999_999_001,
            last_act_period: 41,
            last_act_rx_ns: 999_990_000,
            acts_late: 1,
            acts_missing: 2,
            consecutive_misses: 3,
            frames_bad: 4,
            truth: Some(Truth {
                t_s: 0.25,
                i_dq_a: [3.0, -4.0],
                psi_dq_wb: [0.125, -0.0625],
                torque_rsm_nm: 2.0,
                torque_load_nm: -1.0,
                omega_m_rad_s: 100.0,
                theta_m_rad: 0.5,
                u_dc_v: 560.0,
                u_applied_dq_v: [10.0, -20.0],
            }),
        }),
    }
}

fn golden_act() -> Frame {
    Frame {
        header: Header {
            session_id: 0x1122_3344_5566_7788,
            period: 42,
            send_ns: 1_000_050_000,
        },
        payload: Payload::Act(Act {
            duty_abc: [0.5, 0.25, 0.75],
            u_alpha_beta_v: [12.5, -12.5],
            speed_ref_rad_s: 100.0,
            torque_ref_nm: 3.0,
            controller_status: 2,
            meas_send_ns: 1_000_000_007,
            host_rx_ns: 77_000_000_000,
        }),
    }
}

/// MEAS encodes to the golden bytes exactly, through both encoders, and decodes back.
#[test]
fn meas_matches_the_golden_bytes() -> Result<(), WireError> {
    let frame = golden_meas();
    assert_eq!(encode(&frame), GOLDEN_MEAS);
    let Payload::Meas(meas) = frame.payload else {
        unreachable!("golden_meas is a MEAS")
    };
    let mut fixed = [0_u8; MEAS_FRAME_LEN];
    meas.encode(&frame.header, &mut fixed);
    assert_eq!(fixed, GOLDEN_MEAS);
    assert_eq!(decode(&GOLDEN_MEAS)?, frame);
    Ok(())
}

/// ACT encodes to the golden bytes exactly, through both encoders, and decodes back.
#[test]
fn act_matches_the_golden_bytes() -> Result<(), WireError> {
    let frame = golden_act();
    assert_eq!(encode(&frame), GOLDEN_ACT);
    let Payload::Act(act) = frame.payload else {
        unreachable!("golden_act is an ACT")
    };
    let mut fixed = [0_u8; ACT_FRAME_LEN];
    act.encode(&frame.header, &mut fixed);
    assert_eq!(fixed, GOLDEN_ACT);
    assert_eq!(decode(&GOLDEN_ACT)?, frame);
    Ok(())
}

/// Every `f64` bit pattern of a frame, as the test compares them (NaN != NaN otherwise).
fn f64_bits(frame: &Frame) -> Vec<u64> {
    let mut v: Vec<f64> = Vec::new();
    match &frame.payload {
        Payload::Meas(m) => {
            v.extend(m.i_abc_a);
            v.extend([m.theta_m_rad, m.omega_m_rad_s, m.u_dc_v]);
            if let Some(t) = m.truth {
                v.extend([t.t_s]);
                v.extend(t.i_dq_a);
                v.extend(t.psi_dq_wb);
                v.extend([
                    t.torque_rsm_nm,
                    t.torque_load_nm,
                    t.omega_m_rad_s,
                    t.theta_m_rad,
                    t.u_dc_v,
                ]);
                v.extend(t.u_applied_dq_v);
            }
        }
        Payload::Act(a) => {
            v.extend(a.duty_abc);
            v.extend(a.u_alpha_beta_v);
            v.extend([a.speed_ref_rad_s, a.torque_ref_nm]);
        }
        _ => {}
    }
    v.into_iter().map(f64::to_bits).collect()
}

/// Every kind survives encode -> decode -> encode with the same bytes, the same integer
/// fields and the same bits of every `f64` (NaN payloads, signalling NaN, -0.0,
/// subnormal, -inf).
#[test]
fn every_kind_round_trips_bit_exactly() -> Result<(), WireError> {
    let frames = golden_frames();
    let kinds: Vec<Kind> = frames.iter().map(Frame::kind).collect();
    for kind in Kind::ALL {
        assert!(kinds.contains(&kind), "{kind:?} is not covered");
    }
    for frame in &frames {
        let bytes = encode(frame);
        let back = decode(&bytes)?;
        assert_eq!(back.header, frame.header);
        assert_eq!(back.kind(), frame.kind());
        assert_eq!(f64_bits(&back), f64_bits(frame));
        assert_eq!(encode(&back), bytes, "{:?}", frame.kind());
        // Integer-only kinds compare whole.
        if !matches!(frame.payload, Payload::Meas(_) | Payload::Act(_)) {
            assert_eq!(&back, frame);
        }
    }
    // The special values really are in the samples.
    let bits = f64_bits(&frames[3]);
    assert!(bits.contains(&0x8000_0000_0000_0000));
    assert!(bits.contains(&0x7FF8_0000_0000_BEEF));
    assert!(bits.contains(&1));
    assert!(f64_bits(&frames[4]).contains(&0x7FF4_0000_0000_0001));
    Ok(())
}

/// The per-kind `[u8; N]` encoders write the same bytes as `Frame::encode`.
#[test]
fn fixed_size_encoders_agree_with_frame_encode() {
    for frame in golden_frames() {
        let h = &frame.header;
        let fixed: Vec<u8> = match &frame.payload {
            Payload::Hello(b) => {
                let mut o = [0; HELLO_FRAME_LEN];
                b.encode(h, &mut o);
                o.to_vec()
            }
            Payload::HelloAck(b) => {
                let mut o = [0; HELLO_ACK_FRAME_LEN];
                b.encode(h, &mut o);
                o.to_vec()
            }
            Payload::Meas(b) => {
                let mut o = [0; MEAS_FRAME_LEN];
                b.encode(h, &mut o);
                o.to_vec()
            }
            Payload::Act(b) => {
                let mut o = [0; ACT_FRAME_LEN];
                b.encode(h, &mut o);
                o.to_vec()
            }
            Payload::Status(b) => {
                let mut o = [0; STATUS_FRAME_LEN];
                b.encode(h, &mut o);
                o.to_vec()
            }
            Payload::Bye(b) => {
                let mut o = [0; BYE_FRAME_LEN];
                b.encode(h, &mut o);
                o.to_vec()
            }
        };
        assert_eq!(fixed, encode(&frame), "{:?}", frame.kind());
    }
}

/// A buffer shorter than the frame is refused and left untouched; a longer one is written
/// at its start only.
#[test]
fn encoding_into_a_short_buffer_fails() {
    let frame = golden_act();
    let mut short = [0xAA_u8; ACT_FRAME_LEN - 1];
    assert_eq!(
        frame.encode(&mut short),
        Err(WireError::BufferTooSmall {
            len: ACT_FRAME_LEN - 1,
            needed: ACT_FRAME_LEN
        })
    );
    assert!(short.iter().all(|&b| b == 0xAA));
    let mut long = [0xAA_u8; 300];
    assert_eq!(frame.encode(&mut long), Ok(ACT_FRAME_LEN));
    assert_eq!(long[..ACT_FRAME_LEN], GOLDEN_ACT);
    assert!(long[ACT_FRAME_LEN..].iter().all(|&b| b == 0xAA));
}

/// Datagrams shorter than header + CRC (44) or longer than 1472 bytes.
#[test]
fn short_and_oversized_datagrams() {
    for len in [0, 1, 7, 8, 43] {
        assert_eq!(
            decode(&GOLDEN_MEAS[..len.min(GOLDEN_MEAS.len())]),
            Err(WireError::TooShort { len, expected: 44 })
        );
    }
    let big = vec![0_u8; 1473];
    assert_eq!(
        decode(&big),
        Err(WireError::TooLong {
            len: 1473,
            expected: 1472
        })
    );
}

/// Any single flipped bit anywhere (magic, version, kind, payload, trailer) and any
/// truncation is a `BadCrc`: corruption in flight is never mistaken for another class.
#[test]
fn every_corruption_and_truncation_is_a_bad_crc() {
    for golden in [&GOLDEN_MEAS[..], &GOLDEN_ACT[..]] {
        for byte in 0..golden.len() {
            for bit in 0..8 {
                let mut b = golden.to_vec();
                b[byte] ^= 1 << bit;
                assert!(
                    matches!(decode(&b), Err(WireError::BadCrc { .. })),
                    "byte {byte} bit {bit}: {:?}",
                    decode(&b)
                );
            }
        }
        for len in 44..golden.len() {
            assert!(matches!(
                decode(&golden[..len]),
                Err(WireError::BadCrc { .. })
            ));
        }
    }
    let mut b = GOLDEN_ACT.to_vec();
    b[100] ^= 0x01;
    let computed = rsm_wire::crc32(&b[..120]);
    assert_eq!(
        decode(&b),
        Err(WireError::BadCrc {
            got: u32::from_le_bytes([b[120], b[121], b[122], b[123]]),
            computed
        })
    );
}

/// A CRC-valid datagram with another magic is `BadMagic`.
#[test]
fn wrong_magic() {
    let mut b = GOLDEN_ACT.to_vec();
    b[..4].copy_from_slice(b"RSMX");
    reseal(&mut b);
    assert_eq!(decode(&b), Err(WireError::BadMagic { got: *b"RSMX" }));
    assert_eq!(
        decode_prefix(&b),
        Err(WireError::BadMagic { got: *b"RSMX" })
    );
}

/// A CRC-valid frame of another version names both versions, whatever its length (a
/// future version's frames may have other sizes); the prefix reader names it too.
#[test]
fn other_version_names_both_versions() {
    for (version, len) in [(0_u16, 124_usize), (2, 124), (2, 300), (0xFFFF, 44)] {
        let mut b = vec![0_u8; len];
        b[..124.min(len)].copy_from_slice(&GOLDEN_ACT[..124.min(len)]);
        b[4..6].copy_from_slice(&version.to_le_bytes());
        reseal(&mut b);
        assert_eq!(
            decode(&b),
            Err(WireError::Version {
                got: version,
                supported: 1
            })
        );
        assert_eq!(
            decode_prefix(&b),
            Ok(Prefix {
                version,
                kind: Kind::Act.code()
            })
        );
    }
    let msg = WireError::Version {
        got: 2,
        supported: 1,
    }
    .to_string();
    assert!(msg.contains('2') && msg.contains('1'), "{msg}");
}

/// Kind codes 0 and 7.. are `UnknownKind`.
#[test]
fn unknown_kinds() {
    for kind in [0_u16, 7, 0x0300, 0xFFFF] {
        let mut b = GOLDEN_ACT.to_vec();
        b[6..8].copy_from_slice(&kind.to_le_bytes());
        reseal(&mut b);
        assert_eq!(decode(&b), Err(WireError::UnknownKind { kind }));
    }
}

/// A CRC-valid frame one byte short or long of its kind's size (a sender's bug).
#[test]
fn wrong_length_for_the_kind() {
    let mut short = GOLDEN_MEAS[..251].to_vec();
    reseal(&mut short);
    assert_eq!(
        decode(&short),
        Err(WireError::TooShort {
            len: 251,
            expected: 252
        })
    );
    let mut long = GOLDEN_ACT.to_vec();
    long.push(0);
    reseal(&mut long);
    assert_eq!(
        decode(&long),
        Err(WireError::TooLong {
            len: 125,
            expected: 124
        })
    );
    // An ACT-sized datagram that says MEAS.
    let mut b = GOLDEN_ACT.to_vec();
    b[6] = 3;
    reseal(&mut b);
    assert_eq!(
        decode(&b),
        Err(WireError::TooShort {
            len: 124,
            expected: 252
        })
    );
}

/// The header's payload length disagrees with the kind.
#[test]
fn payload_length_mismatch() {
    let mut b = GOLDEN_ACT.to_vec();
    b[32..36].copy_from_slice(&81_u32.to_le_bytes());
    reseal(&mut b);
    assert_eq!(
        decode(&b),
        Err(WireError::LengthMismatch {
            kind: Kind::Act,
            got: 81,
            expected: 80
        })
    );
}

/// Undefined header flags, and HAS_TRUTH on a kind other than MEAS.
#[test]
fn reserved_flags() {
    let mut b = GOLDEN_MEAS.to_vec();
    b[36..40].copy_from_slice(&0x8000_0001_u32.to_le_bytes());
    reseal(&mut b);
    assert_eq!(
        decode(&b),
        Err(WireError::ReservedFlags {
            kind: Kind::Meas,
            flags: 0x8000_0000
        })
    );
    let mut b = GOLDEN_ACT.to_vec();
    b[36] = 1;
    reseal(&mut b);
    assert_eq!(
        decode(&b),
        Err(WireError::ReservedFlags {
            kind: Kind::Act,
            flags: 1
        })
    );
}

/// Miss policies other than 0/1 and a nonzero truth block without HAS_TRUTH.
#[test]
fn bad_fields() {
    let frames = golden_frames();
    let mut hello = encode(&frames[0]);
    hello[56..60].copy_from_slice(&2_u32.to_le_bytes());
    reseal(&mut hello);
    assert_eq!(
        decode(&hello),
        Err(WireError::BadField {
            kind: Kind::Hello,
            field: "miss_policy"
        })
    );
    let mut ack = encode(&frames[1]);
    ack[72..76].copy_from_slice(&7_u32.to_le_bytes());
    reseal(&mut ack);
    assert!(matches!(
        decode(&ack),
        Err(WireError::BadField {
            kind: Kind::HelloAck,
            ..
        })
    ));
    let mut meas = GOLDEN_MEAS.to_vec();
    meas[36] = 0; // truth block stays, flag cleared
    reseal(&mut meas);
    assert!(matches!(
        decode(&meas),
        Err(WireError::BadField {
            kind: Kind::Meas,
            ..
        })
    ));
    // Cleared flag and zeroed block: a valid MEAS without truth.
    meas[152..248].fill(0);
    reseal(&mut meas);
    let Ok(Frame {
        payload: Payload::Meas(m),
        ..
    }) = decode(&meas)
    else {
        panic!("{:?}", decode(&meas))
    };
    assert_eq!(m.truth, None);
}

/// Board names: truncated at 32 bytes on a character boundary, read back up to the NUL.
#[test]
fn board_name_field() {
    let ack = HelloAck {
        board_name: HelloAck::name_field("zynq-7020 rig #2"),
        ..HelloAck::default()
    };
    assert_eq!(ack.name(), Some("zynq-7020 rig #2"));
    let long = "ä".repeat(20); // 40 bytes
    let field = HelloAck::name_field(&long);
    let ack = HelloAck {
        board_name: field,
        ..HelloAck::default()
    };
    assert_eq!(ack.name(), Some("ä".repeat(16).as_str()));
    assert_eq!(MissPolicy::from_code(1), Some(MissPolicy::Zero));
    assert_eq!(MissPolicy::from_code(2), None);
}

/// The four timestamps: the round trip is exact whatever the clock offset; each way is
/// half of it; the NTP offset estimate is exact for equal ways.
#[test]
fn timestamps_give_round_trip_without_synchronised_clocks() {
    // Board clock = host clock - 1_000_000 (offset), wire 30 us in, 50 us out, host 20 us.
    let offset: u64 = 1_000_000;
    let t1 = 10_000_000_u64; // board
    let t2 = t1 + offset + 30_000; // host
    let t3 = t2 + 20_000; // host
    let t4 = t3 - offset + 50_000; // board
    let ts = Timestamps {
        board_meas_tx_ns: t1,
        host_meas_rx_ns: t2,
        host_act_tx_ns: t3,
        board_act_rx_ns: t4,
    };
    assert_eq!(ts.host_residence_ns(), Some(20_000));
    assert_eq!(ts.board_span_ns(), Some(100_000));
    assert_eq!(ts.round_trip_ns(), Some(80_000));
    assert_eq!(ts.one_way_estimate_ns(), Some(40_000));
    // Unequal ways: the estimate is off by half their difference (10 us).
    assert_eq!(ts.clock_offset_estimate_ns(), offset as i128 - 10_000);
    let bad = Timestamps {
        host_act_tx_ns: t2 - 1,
        ..ts
    };
    assert_eq!(bad.round_trip_ns(), None);
}
