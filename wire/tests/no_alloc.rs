//! Encoding and decoding allocate nothing (they run in the real-time loop): the counting
//! global allocator of `rsm-alloc-counter` counts this thread's allocations while every
//! kind is encoded (both encoders), decoded, rejected as malformed, and tracked.

mod common;

use common::{encode, golden_frames};
use rsm_alloc_counter::{CountingAllocator, counted};
use rsm_wire::{
    ACT_FRAME_LEN, Frame, MAX_FRAME_LEN, MEAS_FRAME_LEN, Payload, RxTracker, decode, decode_prefix,
};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// The counter sees an allocation (so a zero below means something).
#[test]
fn the_counter_counts() {
    let (_, seen) = counted(false, || {
        std::hint::black_box(Box::new(std::hint::black_box(1_u64)))
    });
    assert_eq!(seen.count, 1);
}

#[test]
fn codec_and_tracker_do_not_allocate() {
    let frames = golden_frames();
    let encoded: Vec<Vec<u8>> = frames.iter().map(encode).collect();
    let mut corrupt = encoded[4].clone();
    corrupt[50] ^= 0xFF;
    let Payload::Meas(meas) = frames[3].payload else {
        unreachable!("frame 3 is a MEAS")
    };
    let Payload::Act(act) = frames[4].payload else {
        unreachable!("frame 4 is an ACT")
    };
    let mut tracker = RxTracker::host(frames[3].header.session_id, 0);
    let mut buf = [0_u8; MAX_FRAME_LEN];
    let mut meas_buf = [0_u8; MEAS_FRAME_LEN];
    let mut act_buf = [0_u8; ACT_FRAME_LEN];

    let (checksum, seen) = counted(true, || {
        let mut checksum = 0_u64;
        for round in 0..1000_u64 {
            for (frame, bytes) in frames.iter().zip(&encoded) {
                let n = frame.encode(&mut buf).unwrap_or(0);
                checksum += n as u64;
                let back: Result<Frame, _> = decode(bytes);
                checksum += back.map(|f| f.header.period).unwrap_or(0);
            }
            let h = rsm_wire::Header {
                period: round,
                ..frames[3].header
            };
            meas.encode(&h, &mut meas_buf);
            act.encode(&h, &mut act_buf);
            checksum += u64::from(meas_buf[200]) + u64::from(act_buf[100]);
            checksum += u64::from(decode(&corrupt).is_err());
            checksum += u64::from(decode(&corrupt[..10]).is_err());
            checksum += decode_prefix(&corrupt)
                .map(|p| u64::from(p.kind))
                .unwrap_or(0);
            let received = tracker.receive(&meas_buf);
            checksum += u64::from(matches!(received, rsm_wire::Received::Fresh { .. }));
            let _ = tracker.receive(&meas_buf); // duplicate
            let _ = tracker.receive(&corrupt); // bad CRC
        }
        checksum
    });
    assert!(checksum > 0);
    assert_eq!(seen.count, 0, "allocated at: {}", seen.where_first());
    assert_eq!(tracker.counters().accepted, 1000);
    assert_eq!(tracker.counters().duplicates, 1000);
    assert_eq!(tracker.counters().decode.bad_crc, 1000);
}
