//! Sample frames shared by the tests: one of every kind (two MEAS: with and without truth),
//! with values that exercise sign, NaN payloads, -0.0, subnormals and extreme integers.

#![allow(dead_code)]

use rsm_wire::{
    Act, Bye, Frame, Header, Hello, HelloAck, Meas, MissPolicy, NO_PERIOD, Payload, Status, Truth,
    board_status, bye_reason, capabilities, hello_options, status_reason,
};

pub fn header(period: u64) -> Header {
    Header {
        session_id: 0x0123_4567_89AB_CDEF,
        period,
        send_ns: 5_000_000_000 + period,
    }
}

pub fn hello() -> Hello {
    Hello {
        period_ns: 100_000,
        max_consecutive_misses: 3,
        watchdog_periods: 40,
        miss_policy: MissPolicy::Zero,
        options: hello_options::WANT_TRUTH | hello_options::LOCKSTEP,
    }
}

pub fn hello_ack() -> HelloAck {
    HelloAck {
        period_ns: 100_000,
        capabilities: capabilities::HAS_TRUTH | capabilities::LOCKSTEP,
        host_nonce: 0xFEED_FACE_CAFE_BEEF,
        max_consecutive_misses: 3,
        watchdog_periods: 40,
        miss_policy: MissPolicy::Hold,
        options: hello_options::WANT_TRUTH,
        board_name: HelloAck::name_field("c-board-stub"),
    }
}

pub fn meas(with_truth: bool) -> Meas {
    Meas {
        t_sample_ns: 123_456_789,
        i_abc_a: [
            1.5,
            f64::from_bits(0x8000_0000_0000_0000),
            f64::from_bits(0x7FF8_0000_0000_BEEF),
        ],
        theta_m_rad: std::f64::consts::PI,
        omega_m_rad_s: -104.719_755_119_659_77,
        u_dc_v: 560.25,
        board_status: board_status::ACTUATION_HELD | board_status::ACTUATION_LATE,
        applied_period: 998,
        update_ns: 123_450_000,
        last_act_period: 999,
        last_act_rx_ns: 123_455_555,
        acts_late: 7,
        acts_missing: 11,
        consecutive_misses: 1,
        frames_bad: 2,
        truth: with_truth.then_some(Truth {
            t_s: 0.1001,
            i_dq_a: [2.5, -7.25],
            psi_dq_wb: [0.125, f64::from_bits(1)],
            torque_rsm_nm: 3.75,
            torque_load_nm: -3.5,
            omega_m_rad_s: -104.719_755_119_659_77,
            theta_m_rad: std::f64::consts::PI,
            u_dc_v: 560.25,
            u_applied_dq_v: [f64::NEG_INFINITY, 12.0],
        }),
    }
}

pub fn act() -> Act {
    Act {
        duty_abc: [0.5, 0.25, -0.0],
        u_alpha_beta_v: [100.5, f64::from_bits(0x7FF4_0000_0000_0001)],
        speed_ref_rad_s: 104.719_755_119_659_77,
        torque_ref_nm: 4.0,
        controller_status: 5,
        meas_send_ns: 123_456_999,
        host_rx_ns: 777_000_111,
    }
}

pub fn status() -> Status {
    Status {
        reason: status_reason::MISS_LIMIT,
        detail: 3,
        board_status: board_status::WATCHDOG_SAFE_STATE | board_status::ACTUATION_ZEROED,
        last_act_period: NO_PERIOD,
        last_act_rx_ns: 0,
    }
}

pub fn bye() -> Bye {
    Bye {
        reason: bye_reason::VERSION_UNSUPPORTED,
        detail: 1,
    }
}

/// The golden frames in the order `board_stub --golden` writes them (header period 1000+i).
pub fn golden_frames() -> Vec<Frame> {
    let payloads = [
        Payload::Hello(hello()),
        Payload::HelloAck(hello_ack()),
        Payload::Meas(meas(false)),
        Payload::Meas(meas(true)),
        Payload::Act(act()),
        Payload::Status(status()),
        Payload::Bye(bye()),
    ];
    payloads
        .into_iter()
        .enumerate()
        .map(|(i, payload)| Frame {
            header: header(1000 + i as u64),
            payload,
        })
        .collect()
}

/// Encodes a frame into a fresh vector of its length.
pub fn encode(frame: &Frame) -> Vec<u8> {
    let mut buf = vec![0_u8; frame.encoded_len()];
    let n = frame
        .encode(&mut buf)
        .expect("buffer has the frame's length");
    assert_eq!(n, buf.len());
    buf
}

/// Recomputes the CRC trailer of a (modified) datagram.
pub fn reseal(bytes: &mut [u8]) {
    let n = bytes.len();
    let crc = rsm_wire::crc32(&bytes[..n - 4]);
    bytes[n - 4..].copy_from_slice(&crc.to_le_bytes());
}
