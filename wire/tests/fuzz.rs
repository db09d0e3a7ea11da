//! Property tests (fixed seed, 2000 cases each): the decoder never panics on any input,
//! and whatever it accepts re-encodes to exactly the same bytes (so an accepted frame is
//! the frame that was sent, bit for bit). Valid frames with arbitrary field bits (any
//! `f64` pattern: NaN payloads, -0.0, infinities, subnormals) round-trip exactly.

mod common;

use common::{encode, golden_frames, reseal};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use rsm_wire::{
    Act, Bye, Frame, Header, Hello, HelloAck, Meas, MissPolicy, Payload, Status, Truth, decode,
};

fn config() -> Config {
    Config {
        cases: 2000,
        rng_seed: RngSeed::Fixed(0x5253_4D57_0001),
        failure_persistence: None,
        ..Config::default()
    }
}

/// If `bytes` decode, they are exactly the encoding of the decoded frame.
fn decodes_to_itself_or_errs(bytes: &[u8]) -> Result<(), TestCaseError> {
    if let Ok(frame) = decode(bytes) {
        prop_assert_eq!(encode(&frame), bytes.to_vec());
    }
    Ok(())
}

fn any_f64() -> impl Strategy<Value = f64> {
    any::<u64>().prop_map(f64::from_bits)
}

fn f64s<const N: usize>() -> impl Strategy<Value = [f64; N]> {
    proptest::collection::vec(any_f64(), N).prop_map(|v| {
        let mut out = [0.0; N];
        out.copy_from_slice(&v);
        out
    })
}

fn any_header() -> impl Strategy<Value = Header> {
    (any::<u64>(), any::<u64>(), any::<u64>()).prop_map(|(session_id, period, send_ns)| Header {
        session_id,
        period,
        send_ns,
    })
}

fn any_policy() -> impl Strategy<Value = MissPolicy> {
    prop_oneof![Just(MissPolicy::Hold), Just(MissPolicy::Zero)]
}

fn any_truth() -> impl Strategy<Value = Option<Truth>> {
    proptest::option::of((f64s::<8>(), f64s::<4>()).prop_map(|(a, b)| Truth {
        t_s: a[0],
        i_dq_a: [a[1], a[2]],
        psi_dq_wb: [a[3], a[4]],
        torque_rsm_nm: a[5],
        torque_load_nm: a[6],
        omega_m_rad_s: a[7],
        theta_m_rad: b[0],
        u_dc_v: b[1],
        u_applied_dq_v: [b[2], b[3]],
    }))
}

fn any_payload() -> impl Strategy<Value = Payload> {
    prop_oneof![
        (
            any::<u64>(),
            any::<u32>(),
            any::<u32>(),
            any_policy(),
            any::<u32>()
        )
            .prop_map(
                |(period_ns, m, w, miss_policy, options)| Payload::Hello(Hello {
                    period_ns,
                    max_consecutive_misses: m,
                    watchdog_periods: w,
                    miss_policy,
                    options,
                })
            ),
        (
            any::<[u64; 3]>(),
            any::<[u32; 3]>(),
            any_policy(),
            any::<[u8; 32]>()
        )
            .prop_map(
                |(a, b, miss_policy, board_name)| Payload::HelloAck(HelloAck {
                    period_ns: a[0],
                    capabilities: a[1],
                    host_nonce: a[2],
                    max_consecutive_misses: b[0],
                    watchdog_periods: b[1],
                    miss_policy,
                    options: b[2],
                    board_name,
                })
            ),
        (
            f64s::<6>(),
            any::<[u64; 6]>(),
            any::<[u32; 4]>(),
            any_truth()
        )
            .prop_map(|(f, u, c, truth)| Payload::Meas(Meas {
                t_sample_ns: u[0],
                i_abc_a: [f[0], f[1], f[2]],
                theta_m_rad: f[3],
                omega_m_rad_s: f[4],
                u_dc_v: f[5],
                board_status: u[1],
                applied_period: u[2],
                update_ns: u[3],
                last_act_period: u[4],
                last_act_rx_ns: u[5],
                acts_late: c[0],
                acts_missing: c[1],
                consecutive_misses: c[2],
                frames_bad: c[3],
                truth,
            })),
        (f64s::<7>(), any::<[u64; 3]>()).prop_map(|(f, u)| Payload::Act(Act {
            duty_abc: [f[0], f[1], f[2]],
            u_alpha_beta_v: [f[3], f[4]],
            speed_ref_rad_s: f[5],
            torque_ref_nm: f[6],
            controller_status: u[0],
            meas_send_ns: u[1],
            host_rx_ns: u[2],
        })),
        (any::<[u32; 2]>(), any::<[u64; 3]>()).prop_map(|(r, u)| Payload::Status(Status {
            reason: r[0],
            detail: r[1],
            board_status: u[0],
            last_act_period: u[1],
            last_act_rx_ns: u[2],
        })),
        any::<[u32; 2]>().prop_map(|r| Payload::Bye(Bye {
            reason: r[0],
            detail: r[1],
        })),
    ]
}

/// One mutation of a datagram.
#[derive(Debug, Clone)]
enum Mutation {
    Xor { at: usize, mask: u8 },
    Set { at: usize, value: u8 },
    Truncate { len: usize },
    Extend { bytes: Vec<u8> },
}

fn any_mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 1_u8..=255).prop_map(|(at, mask)| Mutation::Xor { at, mask }),
        (any::<usize>(), any::<u8>()).prop_map(|(at, value)| Mutation::Set { at, value }),
        any::<usize>().prop_map(|len| Mutation::Truncate { len }),
        proptest::collection::vec(any::<u8>(), 1..8).prop_map(|bytes| Mutation::Extend { bytes }),
    ]
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    match m {
        Mutation::Xor { at, mask } if !bytes.is_empty() => {
            let n = bytes.len();
            bytes[at % n] ^= mask;
        }
        Mutation::Set { at, value } if !bytes.is_empty() => {
            let n = bytes.len();
            bytes[at % n] = *value;
        }
        Mutation::Truncate { len } => {
            let n = bytes.len();
            bytes.truncate(len % (n + 1));
        }
        Mutation::Extend { bytes: more } => bytes.extend_from_slice(more),
        _ => {}
    }
}

proptest! {
    #![proptest_config(config())]

    /// Random datagrams of 0..1600 bytes.
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..1600)) {
        decodes_to_itself_or_errs(&bytes)?;
    }

    /// Random datagrams that start like a frame and carry a valid CRC (so they reach the
    /// version, kind, length, flag and field checks).
    #[test]
    fn random_sealed_bytes_never_panic(
        kind in 0_u16..9,
        mut bytes in proptest::collection::vec(any::<u8>(), 44..300),
        keep_len in any::<bool>(),
    ) {
        bytes[..4].copy_from_slice(b"RSMW");
        bytes[4..6].copy_from_slice(&1_u16.to_le_bytes());
        bytes[6..8].copy_from_slice(&kind.to_le_bytes());
        if keep_len && (1..=6).contains(&kind) {
            let k = rsm_wire::Kind::ALL[usize::from(kind) - 1];
            bytes.resize(k.frame_len(), 0);
            bytes[32..36].copy_from_slice(&(k.payload_len() as u32).to_le_bytes());
            bytes[36..40].fill(0);
        }
        reseal(&mut bytes);
        decodes_to_itself_or_errs(&bytes)?;
    }

    /// Valid frames with any field bits round-trip byte-exactly.
    #[test]
    fn valid_frames_round_trip(header in any_header(), payload in any_payload()) {
        let frame = Frame { header, payload };
        let bytes = encode(&frame);
        prop_assert_eq!(bytes.len(), frame.kind().frame_len());
        let back = decode(&bytes);
        prop_assert!(back.is_ok(), "{:?}", back);
        if let Ok(back) = back {
            prop_assert_eq!(encode(&back), bytes);
            prop_assert_eq!(back.header, header);
        }
    }

    /// Valid frames after 1..4 mutations, resealed or not.
    #[test]
    fn mutated_frames_never_panic(
        index in 0_usize..7,
        mutations in proptest::collection::vec(any_mutation(), 1..4),
        seal in any::<bool>(),
    ) {
        let frames = golden_frames();
        let original = encode(&frames[index]);
        let mut bytes = original.clone();
        for m in &mutations {
            apply(&mut bytes, m);
        }
        if seal && bytes.len() >= 4 {
            reseal(&mut bytes);
        }
        if !seal && bytes != original {
            prop_assert!(decode(&bytes).is_err(), "an unsealed mutation was accepted");
        }
        decodes_to_itself_or_errs(&bytes)?;
    }
}
