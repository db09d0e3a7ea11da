//! The real-time operations allocate nothing once the ports are connected: receive, every
//! wait strategy (spin, event, yield, futex, sleep-then-spin), wake/listen, the periodic clock and the latency histogram. The counting
//! global allocator of `rsm-alloc-counter` (installed for this test binary) counts the
//! allocations of the measuring thread and records a backtrace of the first one, so a
//! failure says where it happened.
//!
//! Publishing is the exception, and it is pinned down exactly: iceoryx2 0.10 allocates one
//! `Rc` per loan (`Publisher::loan_uninit` -> `SampleMutUninit::new` ->
//! `ChunkMutSharedState::new` -> `SingleThreaded::new` -> `Rc::new`, freed again when the
//! sample is sent; upstream issue eclipse-iceoryx/iceoryx2#101). The test allows at most that
//! one allocation per publish, and only there.

use std::error::Error;

use rsm_alloc_counter::{CountingAllocator, counted};
use rsm_ipc::fixtures::Fixture;
use rsm_ipc::names::EventDirection;
use rsm_ipc::services::SubscriberRole;
use rsm_ipc::{
    Actuation, IpcNode, LatencyHistogram, Measurement, PeriodicClock, RunId, ServiceNames,
    WaitStrategy, Waiter, Wake, monotonic_now_ns,
};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// The counter sees allocations, also inside a nested count.
#[test]
fn the_counter_counts() {
    let ((_, inner), outer) = counted(true, || {
        let v: Vec<u64> = Vec::with_capacity(std::hint::black_box(16));
        std::hint::black_box(v);
        counted(true, || {
            std::hint::black_box(Box::new(std::hint::black_box(7_u64)))
        })
    });
    assert_eq!((outer.count, inner.count), (1, 1));
    assert!(outer.where_first().contains("the_counter_counts"));
    assert!(inner.first_backtrace.is_some());
}

/// Counts the allocations of one publish; the first backtrace only for the first call.
struct PublishAllocations {
    calls: u64,
    allocations: u64,
    worst: u64,
    first_trace: Option<String>,
}

impl PublishAllocations {
    fn publish<T: rsm_ipc::StreamSample>(
        &mut self,
        publisher: &rsm_ipc::Publisher<T>,
        sample: &T,
    ) -> Result<usize, rsm_ipc::services::PublishError> {
        let (result, seen) = counted(self.calls == 0, || publisher.publish(sample));
        self.calls += 1;
        self.allocations += seen.count;
        self.worst = self.worst.max(seen.count);
        if self.first_trace.is_none() {
            self.first_trace = seen.first_backtrace;
        }
        result
    }
}

/// Spin, event and sleep-then-spin (a run's services take at most four subscribers: three
/// waiters and the recorder).
#[test]
fn real_time_operations_do_not_allocate() -> Result<(), Box<dyn Error>> {
    real_time_operations_with(&[
        WaitStrategy::Spin,
        WaitStrategy::Event,
        WaitStrategy::SleepThenSpin { margin_ns: 0 },
    ])
}

/// Yield and futex (the doorbell's ring and sleep).
#[test]
fn yield_and_futex_waits_do_not_allocate() -> Result<(), Box<dyn Error>> {
    real_time_operations_with(&[WaitStrategy::Yield, WaitStrategy::Futex { spin_ns: 0 }])
}

fn real_time_operations_with(strategies: &[WaitStrategy]) -> Result<(), Box<dyn Error>> {
    const CYCLES: u64 = 3_000;
    let names = ServiceNames::new(RunId::unique());
    let plant = IpcNode::new("plant", names.clone())?;
    let controller = IpcNode::new("controller", names.clone())?;
    let recorder = IpcNode::new("recorder", names)?;

    let measurement_out = plant.publisher::<Measurement>()?;
    let notify_measurement = Wake::both(&plant, EventDirection::PlantToController)?;
    let actuation_in = plant.subscriber::<Actuation>(SubscriberRole::RealTime)?;
    let waiters = strategies
        .iter()
        .map(|&strategy| Waiter::<Measurement>::new(&controller, strategy))
        .collect::<Result<Vec<_>, _>>()?;
    let actuation_out = controller.publisher::<Actuation>()?;
    let recorded = recorder.subscriber::<Measurement>(SubscriberRole::Recorder)?;
    let mut clock = PeriodicClock::new(20_000)?;
    let mut latencies = LatencyHistogram::new();

    // Connect: the first publish on a new topology sets up the connections.
    measurement_out.publish(&Measurement::fixture(0))?;
    actuation_out.publish(&Actuation::fixture(0))?;
    notify_measurement.wake()?;
    while recorded.receive()?.is_some() {}
    for waiter in &waiters {
        let _ = waiter.wait(0, 0)?;
    }
    let _ = actuation_in.receive()?;

    let mut publishes = PublishAllocations {
        calls: 0,
        allocations: 0,
        worst: 0,
        first_trace: None,
    };
    let (result, others) = counted(true, || -> Result<(), Box<dyn Error>> {
        for k in 1..=CYCLES {
            let tick = clock.wait();
            latencies.record(tick.latency_ns());
            publishes.publish(&measurement_out, &Measurement::fixture(k))?;
            notify_measurement.wake()?;
            let now = monotonic_now_ns();
            let waiter = &waiters[k as usize % waiters.len()];
            let got = waiter.wait(tick.deadline_ns, now + 1_000_000_000)?;
            assert!(got.is_some_and(|l| l.sample.seq == k), "cycle {k}");
            publishes.publish(&actuation_out, &Actuation::fixture(k))?;
            assert!(
                actuation_in
                    .receive_latest()?
                    .is_some_and(|l| l.sample.seq == k)
            );
            assert!(recorded.receive()?.is_some_and(|m| m.seq == k));
        }
        Ok(())
    });
    result?;
    assert_eq!(latencies.count(), CYCLES);
    eprintln!(
        "{} publishes made {} allocations (worst {} in one publish); everything else made {}",
        publishes.calls, publishes.allocations, publishes.worst, others.count
    );
    assert_eq!(
        others.count,
        0,
        "receive/wait/notify/listen/clock allocated {} times; first allocation at:\n{}",
        others.count,
        others.where_first()
    );
    assert!(
        publishes.worst <= 1,
        "a publish allocated {} times",
        publishes.worst
    );
    if let Some(trace) = &publishes.first_trace {
        assert!(
            trace.contains("ChunkMutSharedState") && trace.contains("loan_uninit"),
            "a publish allocated somewhere else than iceoryx2's loan Rc:\n{trace}"
        );
    }
    Ok(())
}

/// Yield and futex waits that really wait (the sample comes from another thread about
/// 100 us after the wait starts, so the waiter yields or sleeps on the doorbell first)
/// allocate nothing in the waiting thread.
#[test]
fn waits_that_yield_or_sleep_do_not_allocate() -> Result<(), Box<dyn Error>> {
    const SAMPLES: u64 = 400;
    let names = ServiceNames::new(RunId::unique());
    let controller = IpcNode::new("controller", names.clone())?;
    let yielding = Waiter::<Measurement>::new(&controller, WaitStrategy::Yield)?;
    let futex = Waiter::<Measurement>::new(&controller, WaitStrategy::Futex { spin_ns: 0 })?;
    // The next seq to publish (a channel would allocate in the counted thread); STOP ends.
    const STOP: u64 = u64::MAX;
    let go = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let go_producer = std::sync::Arc::clone(&go);
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();
    let producer = std::thread::spawn(move || -> Result<(), String> {
        let node = IpcNode::new("plant", names).map_err(|e| e.to_string())?;
        let publisher = node.publisher::<Measurement>().map_err(|e| e.to_string())?;
        let wake = Wake::new(
            &node,
            EventDirection::PlantToController,
            WaitStrategy::Futex { spin_ns: 0 },
        )
        .map_err(|e| e.to_string())?;
        ready_tx.send(()).map_err(|e| e.to_string())?;
        let mut published = 0;
        loop {
            let k = go_producer.load(std::sync::atomic::Ordering::Acquire);
            if k == STOP {
                break;
            }
            if k == published {
                std::thread::sleep(std::time::Duration::from_micros(20));
                continue;
            }
            published = k;
            rsm_ipc::clock::sleep_until_ns(monotonic_now_ns() + 100_000);
            publisher
                .publish(&Measurement::fixture(k))
                .map_err(|e| e.to_string())?;
            wake.wake().map_err(|e| e.to_string())?;
        }
        Ok(())
    });
    ready_rx.recv()?;
    // Connect: the first samples set up the connections (outside the count).
    for (k, waiter) in [(1, &yielding), (2, &futex)] {
        go.store(k, std::sync::atomic::Ordering::Release);
        while waiter
            .wait(0, monotonic_now_ns() + 1_000_000_000)?
            .is_none()
        {}
    }
    let (result, seen) = counted(true, || -> Result<(), Box<dyn Error>> {
        for k in 3..SAMPLES + 3 {
            let waiter = if k % 2 == 0 { &yielding } else { &futex };
            go.store(k, std::sync::atomic::Ordering::Release);
            // The other waiter's buffer may still hold an older sample: skip it, as the
            // plant skips late answers.
            loop {
                let got = waiter.wait(0, monotonic_now_ns() + 1_000_000_000)?;
                let seq = got.map(|l| l.sample.seq);
                assert!(seq.is_some(), "sample {k} did not come");
                if seq == Some(k) {
                    break;
                }
            }
        }
        Ok(())
    });
    go.store(STOP, std::sync::atomic::Ordering::Release);
    producer.join().map_err(|_| "producer panicked")??;
    result?;
    assert_eq!(
        seen.count,
        0,
        "waiting allocated {} times; first at:\n{}",
        seen.count,
        seen.where_first()
    );
    Ok(())
}
