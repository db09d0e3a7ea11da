//! The real-time operations allocate nothing once the ports are connected: receive, every
//! wait strategy, notify/listen, the periodic clock and the latency histogram. A counting
//! global allocator (this test binary only) counts the allocations of the measuring thread
//! and records a backtrace of the first one, so a failure says where it happened.
//!
//! Publishing is the exception, and it is pinned down exactly: iceoryx2 0.10 allocates one
//! `Rc` per loan (`Publisher::loan_uninit` -> `SampleMutUninit::new` ->
//! `ChunkMutSharedState::new` -> `SingleThreaded::new` -> `Rc::new`, freed again when the
//! sample is sent; upstream issue eclipse-iceoryx/iceoryx2#101). The test allows at most that
//! one allocation per publish, and only there.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::{Cell, RefCell};
use std::error::Error;

use rsm_ipc::fixtures::Fixture;
use rsm_ipc::names::EventDirection;
use rsm_ipc::services::SubscriberRole;
use rsm_ipc::{
    Actuation, IpcNode, LatencyHistogram, Measurement, PeriodicClock, RunId, ServiceNames,
    WaitStrategy, Waiter, monotonic_now_ns,
};

struct CountingAllocator;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static CAPTURE: Cell<bool> = const { Cell::new(true) };
    static IN_HOOK: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
    static FIRST: RefCell<Option<String>> = const { RefCell::new(None) };
}

fn note_allocation() {
    // `try_with`: the thread-locals may already be gone while a thread shuts down.
    let armed = ARMED.try_with(Cell::get).unwrap_or(false);
    let in_hook = IN_HOOK.try_with(Cell::get).unwrap_or(true);
    if armed && !in_hook {
        IN_HOOK.with(|h| h.set(true));
        COUNT.with(|c| c.set(c.get() + 1));
        if CAPTURE.with(Cell::get) {
            FIRST.with(|f| {
                if f.borrow().is_none() {
                    let trace = std::backtrace::Backtrace::force_capture().to_string();
                    *f.borrow_mut() = Some(trace);
                }
            });
        }
        IN_HOOK.with(|h| h.set(false));
    }
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Allocations made by `f` on this thread (not counting those of nested `counted` calls),
/// and, if `capture`, the backtrace of the first one. Nests: the enclosing count resumes.
fn counted<R>(capture: bool, f: impl FnOnce() -> R) -> (R, u64, Option<String>) {
    let saved = (
        ARMED.with(Cell::get),
        CAPTURE.with(Cell::get),
        COUNT.with(Cell::get),
        FIRST.with(|t| t.borrow_mut().take()),
    );
    COUNT.with(|c| c.set(0));
    CAPTURE.with(|c| c.set(capture));
    ARMED.with(|a| a.set(true));
    let result = f();
    ARMED.with(|a| a.set(false));
    let count = COUNT.with(Cell::get);
    let first = FIRST.with(|t| t.borrow_mut().take());
    ARMED.with(|a| a.set(saved.0));
    CAPTURE.with(|c| c.set(saved.1));
    COUNT.with(|c| c.set(saved.2));
    FIRST.with(|t| *t.borrow_mut() = saved.3);
    (result, count, first)
}

/// The counter sees allocations, also inside a nested count.
#[test]
fn the_counter_counts() {
    let ((_, inner, inner_first), outer, outer_first) = counted(true, || {
        let v: Vec<u64> = Vec::with_capacity(std::hint::black_box(16));
        std::hint::black_box(v);
        counted(true, || {
            std::hint::black_box(Box::new(std::hint::black_box(7_u64)))
        })
    });
    assert_eq!((outer, inner), (1, 1));
    assert!(outer_first.is_some_and(|t| t.contains("the_counter_counts")));
    assert!(inner_first.is_some());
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
        let (result, n, trace) = counted(self.calls == 0, || publisher.publish(sample));
        self.calls += 1;
        self.allocations += n;
        self.worst = self.worst.max(n);
        if self.first_trace.is_none() {
            self.first_trace = trace;
        }
        result
    }
}

#[test]
fn real_time_operations_do_not_allocate() -> Result<(), Box<dyn Error>> {
    const CYCLES: u64 = 3_000;
    let names = ServiceNames::new(RunId::unique());
    let plant = IpcNode::new("plant", names.clone())?;
    let controller = IpcNode::new("controller", names.clone())?;
    let recorder = IpcNode::new("recorder", names)?;

    let measurement_out = plant.publisher::<Measurement>()?;
    let notify_measurement = plant.notifier(EventDirection::PlantToController)?;
    let actuation_in = plant.subscriber::<Actuation>(SubscriberRole::RealTime)?;
    let spin = Waiter::<Measurement>::new(&controller, WaitStrategy::Spin)?;
    let event = Waiter::<Measurement>::new(&controller, WaitStrategy::Event)?;
    let sleepy =
        Waiter::<Measurement>::new(&controller, WaitStrategy::SleepThenSpin { margin_ns: 0 })?;
    let actuation_out = controller.publisher::<Actuation>()?;
    let recorded = recorder.subscriber::<Measurement>(SubscriberRole::Recorder)?;
    let mut clock = PeriodicClock::new(20_000)?;
    let mut latencies = LatencyHistogram::new();

    // Connect: the first publish on a new topology sets up the connections.
    measurement_out.publish(&Measurement::fixture(0))?;
    actuation_out.publish(&Actuation::fixture(0))?;
    notify_measurement.notify()?;
    while recorded.receive()?.is_some() {}
    let _ = (spin.wait(0, 0)?, event.wait(0, 0)?, sleepy.wait(0, 0)?);
    let _ = actuation_in.receive()?;

    let mut publishes = PublishAllocations {
        calls: 0,
        allocations: 0,
        worst: 0,
        first_trace: None,
    };
    let (result, others, first_other) = counted(true, || -> Result<(), Box<dyn Error>> {
        for k in 1..=CYCLES {
            let tick = clock.wait();
            latencies.record(tick.latency_ns());
            publishes.publish(&measurement_out, &Measurement::fixture(k))?;
            notify_measurement.notify()?;
            let now = monotonic_now_ns();
            let waiter = match k % 3 {
                0 => &spin,
                1 => &event,
                _ => &sleepy,
            };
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
        "{} publishes made {} allocations (worst {} in one publish); everything else made {others}",
        publishes.calls, publishes.allocations, publishes.worst
    );
    assert_eq!(
        others,
        0,
        "receive/wait/notify/listen/clock allocated {others} times; first allocation at:\n{}",
        first_other.unwrap_or_default()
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
