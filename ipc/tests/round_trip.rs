//! Samples cross between two iceoryx2 nodes unchanged, publishers never block, and every
//! wait strategy delivers.

use std::error::Error;
use std::time::{Duration, Instant};

use rsm_ipc::fixtures::Fixture;
use rsm_ipc::names::EventDirection;
use rsm_ipc::services::{RECORDER_BUFFER_SAMPLES, SubscriberRole};
use rsm_ipc::{
    Actuation, ControllerState, CycleTiming, IpcNode, Measurement, PlantTruth, RunId, ServiceNames,
    Setpoint, StreamSample, WaitStrategy, Waiter, Wake, monotonic_now_ns,
};

type TestResult = Result<(), Box<dyn Error>>;

/// Two nodes of a fresh run (unique run id, so parallel tests never share a service).
fn two_nodes() -> Result<(IpcNode, IpcNode), Box<dyn Error>> {
    let names = ServiceNames::new(RunId::unique());
    let a = IpcNode::new("producer", names.clone())?;
    let b = IpcNode::new("consumer", names)?;
    Ok((a, b))
}

fn round_trip<T: StreamSample + Fixture + PartialEq>() -> TestResult {
    let (producer, consumer) = two_nodes()?;
    let publisher = producer.publisher::<T>()?;
    let recorder = consumer.subscriber::<T>(SubscriberRole::Recorder)?;
    let real_time = consumer.subscriber::<T>(SubscriberRole::RealTime)?;
    assert_eq!(publisher.subscriber_count(), 2);
    assert_eq!(recorder.publisher_count(), 1);
    for k in 0..10 {
        assert_eq!(publisher.publish(&T::fixture(k))?, 2, "delivered to both");
    }
    for k in 0..10 {
        assert_eq!(recorder.receive()?, Some(T::fixture(k)), "{}", T::TYPE_NAME);
    }
    assert_eq!(recorder.receive()?, None);
    // the real-time subscriber keeps the newest sample only.
    assert_eq!(real_time.receive()?, Some(T::fixture(9)));
    assert_eq!(real_time.receive()?, None);
    Ok(())
}

#[test]
fn measurement_round_trip() -> TestResult {
    round_trip::<Measurement>()
}

#[test]
fn setpoint_round_trip() -> TestResult {
    round_trip::<Setpoint>()
}

#[test]
fn actuation_round_trip() -> TestResult {
    round_trip::<Actuation>()
}

#[test]
fn controller_state_round_trip() -> TestResult {
    round_trip::<ControllerState>()
}

#[test]
fn plant_truth_round_trip() -> TestResult {
    round_trip::<PlantTruth>()
}

#[test]
fn cycle_timing_round_trip() -> TestResult {
    round_trip::<CycleTiming>()
}

/// 100k samples into subscribers that never read: every publish returns (at once: the
/// whole run takes well under a second even in a debug build), the recorder buffer holds
/// exactly the newest `RECORDER_BUFFER_SAMPLES` in order, the real-time one the newest.
#[test]
fn publisher_never_blocks_on_a_stalled_subscriber() -> TestResult {
    const N: u64 = 100_000;
    let (producer, consumer) = two_nodes()?;
    let publisher = producer.publisher::<Measurement>()?;
    let stalled_recorder = consumer.subscriber::<Measurement>(SubscriberRole::Recorder)?;
    let stalled_real_time = consumer.subscriber::<Measurement>(SubscriberRole::RealTime)?;
    let start = Instant::now();
    let mut delivered = 0;
    let mut slowest = Duration::ZERO;
    for k in 0..N {
        let t = Instant::now();
        delivered += publisher.publish(&Measurement::fixture(k))?;
        slowest = slowest.max(t.elapsed());
    }
    let elapsed = start.elapsed();
    eprintln!(
        "published {N} samples into stalled subscribers in {elapsed:?} (slowest publish {slowest:?})"
    );
    assert_eq!(
        delivered as u64,
        2 * N,
        "safe overflow delivers every sample"
    );
    let first_kept = N - RECORDER_BUFFER_SAMPLES as u64;
    for k in first_kept..N {
        assert_eq!(stalled_recorder.receive()?, Some(Measurement::fixture(k)));
    }
    assert_eq!(stalled_recorder.receive()?, None);
    let latest = stalled_real_time.receive_latest()?;
    assert_eq!(latest.map(|l| l.sample), Some(Measurement::fixture(N - 1)));
    assert_eq!(latest.map(|l| l.skipped), Some(0), "buffer of one");
    Ok(())
}

/// Each wait strategy returns a sample published by another thread before the timeout,
/// and `None` at the timeout when nothing is published.
fn wait_strategy_delivers(strategy: WaitStrategy) -> TestResult {
    let names = ServiceNames::new(RunId::unique());
    let consumer = IpcNode::new("controller", names.clone())?;
    let waiter = Waiter::<Measurement>::new(&consumer, strategy)?;

    let nothing = waiter.wait(monotonic_now_ns(), monotonic_now_ns() + 2_000_000)?;
    assert_eq!(nothing, None, "{strategy:?}: timeout without a sample");

    let publish_at = monotonic_now_ns() + 5_000_000;
    // The producer keeps its ports until the consumer is done: a dropped publisher takes its
    // unread samples with it.
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    let producer = std::thread::spawn(move || -> Result<(), String> {
        let node = IpcNode::new("plant", names).map_err(|e| e.to_string())?;
        let publisher = node.publisher::<Measurement>().map_err(|e| e.to_string())?;
        let wake = Wake::new(&node, EventDirection::PlantToController, strategy)
            .map_err(|e| e.to_string())?;
        rsm_ipc::clock::sleep_until_ns(publish_at);
        publisher
            .publish(&Measurement::fixture(42))
            .map_err(|e| e.to_string())?;
        wake.wake().map_err(|e| e.to_string())?;
        done_rx.recv().map_err(|e| e.to_string())
    });
    let got = waiter.wait(publish_at, publish_at + 2_000_000_000);
    let received_at = monotonic_now_ns();
    done_tx.send(())?;
    producer.join().map_err(|_| "producer panicked")??;
    let got = got?;
    assert_eq!(
        got.map(|l| l.sample),
        Some(Measurement::fixture(42)),
        "{strategy:?}"
    );
    assert!(received_at >= publish_at);
    // Woken by the publication, not found at the end of a 2 s sleep: a wake-up bound three
    // orders of magnitude above the expected tens of us, far below the timeout.
    assert!(
        received_at - publish_at < 500_000_000,
        "{strategy:?}: received {} ms after the publication",
        (received_at - publish_at) / 1_000_000
    );
    Ok(())
}

#[test]
fn spin_waiting_delivers() -> TestResult {
    wait_strategy_delivers(WaitStrategy::Spin)
}

#[test]
fn event_waiting_delivers() -> TestResult {
    wait_strategy_delivers(WaitStrategy::Event)
}

#[test]
fn yield_waiting_delivers() -> TestResult {
    wait_strategy_delivers(WaitStrategy::Yield)
}

/// The futex waiter sleeps (no spin) 5 ms before the sample: only the doorbell's ring
/// wakes it before its 2 s timeout.
#[test]
fn futex_waiting_delivers() -> TestResult {
    wait_strategy_delivers(WaitStrategy::Futex { spin_ns: 0 })
}

#[test]
fn futex_waiting_with_a_spin_delivers() -> TestResult {
    wait_strategy_delivers(WaitStrategy::Futex { spin_ns: 50_000 })
}

#[test]
fn sleep_then_spin_waiting_delivers() -> TestResult {
    wait_strategy_delivers(WaitStrategy::SleepThenSpin {
        margin_ns: 1_000_000,
    })
}

/// Only the measurement and actuation streams have event services.
#[test]
fn event_waiting_needs_an_event_service() -> TestResult {
    let node = IpcNode::new("recorder", ServiceNames::new(RunId::unique()))?;
    let err = Waiter::<PlantTruth>::new(&node, WaitStrategy::Event).err();
    assert!(
        err.is_some_and(|e| e.to_string().contains("plant_truth has no event service")),
        "expected a NoEventService error"
    );
    Ok(())
}

/// Notifications reach every listener; `try_wait` consumes them without blocking.
#[test]
fn notifications_reach_the_listener() -> TestResult {
    let (plant, controller) = two_nodes()?;
    let notifier = plant.notifier(EventDirection::PlantToController)?;
    let listener = controller.listener(EventDirection::PlantToController)?;
    assert_eq!(notifier.listener_count(), 1);
    assert!(!listener.try_wait()?, "nothing pending yet");
    assert_eq!(notifier.notify()?, 1);
    assert!(listener.try_wait()?);
    assert!(!listener.try_wait()?, "consumed");
    assert_eq!(notifier.notify()?, 1);
    assert!(listener.timed_wait(std::time::Duration::from_secs(1))?);
    assert!(!listener.timed_wait(std::time::Duration::from_millis(1))?);
    Ok(())
}
