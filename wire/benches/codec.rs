//! Encode + decode of one MEAS (with truth: the largest frame) and one ACT, release build:
//!
//! ```text
//! cargo bench -p rsm-wire --bench codec
//! ```
//!
//! Goal (issue 11): encode + decode of a frame <= 100 ns. Each benchmark encodes into a
//! `[u8; N]` (CRC included) and decodes the bytes back (CRC check and all field checks).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use rsm_wire::{ACT_FRAME_LEN, Act, Header, MEAS_FRAME_LEN, Meas, Truth, decode};

fn header(period: u64) -> Header {
    Header {
        session_id: 0x0123_4567_89AB_CDEF,
        period,
        send_ns: 1_000_000 + period,
    }
}

fn meas() -> Meas {
    Meas {
        t_sample_ns: 123_456_789,
        i_abc_a: [1.5, -0.75, -0.75],
        theta_m_rad: 1.0,
        omega_m_rad_s: 104.7,
        u_dc_v: 560.0,
        applied_period: 41,
        last_act_period: 41,
        truth: Some(Truth {
            t_s: 0.1,
            i_dq_a: [2.0, 3.0],
            u_dc_v: 560.0,
            ..Truth::default()
        }),
        ..Meas::default()
    }
}

fn act() -> Act {
    Act {
        duty_abc: [0.5, 0.25, 0.75],
        u_alpha_beta_v: [10.0, -10.0],
        speed_ref_rad_s: 104.7,
        torque_ref_nm: 3.0,
        controller_status: 0,
        meas_send_ns: 1_000_042,
        host_rx_ns: 2_000_000,
    }
}

fn codec(c: &mut Criterion) {
    let m = meas();
    let a = act();
    let mut meas_buf = [0_u8; MEAS_FRAME_LEN];
    let mut act_buf = [0_u8; ACT_FRAME_LEN];
    let mut k = 0_u64;
    c.bench_function("meas_encode_decode", |b| {
        b.iter(|| {
            k += 1;
            black_box(&m).encode(&header(k), &mut meas_buf);
            decode(black_box(&meas_buf)).map(|f| f.header.period)
        })
    });
    c.bench_function("act_encode_decode", |b| {
        b.iter(|| {
            k += 1;
            black_box(&a).encode(&header(k), &mut act_buf);
            decode(black_box(&act_buf)).map(|f| f.header.period)
        })
    });
    c.bench_function("meas_encode", |b| {
        b.iter(|| {
            k += 1;
            black_box(&m).encode(&header(k), &mut meas_buf);
            meas_buf[100]
        })
    });
    c.bench_function("meas_decode", |b| {
        b.iter(|| decode(black_box(&meas_buf)).map(|f| f.header.period))
    });
    c.bench_function("act_encode", |b| {
        b.iter(|| {
            k += 1;
            black_box(&a).encode(&header(k), &mut act_buf);
            act_buf[100]
        })
    });
    c.bench_function("act_decode", |b| {
        b.iter(|| decode(black_box(&act_buf)).map(|f| f.header.period))
    });
    c.bench_function("crc32_meas_248_bytes", |b| {
        b.iter(|| rsm_wire::crc32(black_box(&meas_buf[..MEAS_FRAME_LEN - 4])))
    });
}

criterion_group!(benches, codec);
criterion_main!(benches);
