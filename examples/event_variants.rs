//! Wake-up latency of the blocking event mechanisms (issue 12 point 1: "iceoryx2's
//! semaphore event variant through a custom service type, or a small futex doorbell of
//! your own; measure both"): a ping-pong between two threads, each blocked in its wait,
//! with both threads on one CPU and on two CPUs.
//!
//! ```text
//! cargo run --release --example event_variants [ROUND_TRIPS]
//! ```
//!
//! Variants:
//! - `socket`: iceoryx2 0.10's default `ipc::Service` event (unix datagram socket),
//!   `Listener::blocking_wait_one`;
//! - `semaphore`: the same service type with its event replaced by iceoryx2-cal's
//!   `SemaphoreShmCountingBitSet` (a custom service type, [`SemaphoreService`]), blocking
//!   wait and timed wait (1 ms timeout: what a real-time wait with liveness checks needs);
//! - `doorbell`: rsm-ipc's futex doorbell (the `futex` wait strategy without its spin).
//!
//! Prints one-way wake-up time (round trip / 2) p50/p99/p99.9/max in us per variant and
//! placement; then the cost of the plant's per-cycle check for a second `Actuation`
//! publisher (`Subscriber::publisher_count`, a counter in iceoryx2's shared memory) beside
//! the cheapest system call (`getppid`), best of 5 x 1e6 calls each.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::service::Service;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend as ZeroCopySendTrait;
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::*;
use rsm_ipc::LatencyHistogram;
use rsm_ipc::doorbell::{Doorbell, Sleep};

/// `ipc::Service` with the semaphore (futex-backed POSIX semaphore) event instead of the
/// unix datagram socket; everything else is the recommended IPC set of iceoryx2 0.10.
#[derive(Debug, Clone)]
pub struct SemaphoreService {}

impl Service for SemaphoreService {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: core::fmt::Debug + Send + Sync + ZeroCopySendTrait + 'static> =
        dynamic_storage::recommended::PersistentIpc<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: core::fmt::Debug + Send + Sync + ZeroCopySendTrait + 'static> =
        dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = zero_copy_connection::recommended::Ipc;
    type Event = event::SemaphoreShmCountingBitSet;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + core::fmt::Debug + Abandonable> =
        arc_sync_policy::single_threaded::SingleThreaded<T>;
    type BlackboardMgmt<KeyType: Send + Sync + core::fmt::Debug + ZeroCopySendTrait + 'static> =
        dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl iceoryx2::service::internal::ServiceInternal<SemaphoreService> for SemaphoreService {}

/// How a side waits.
#[derive(Debug, Clone, Copy)]
enum Wait {
    Blocking,
    Timed,
}

/// Pins the calling thread to `cpu`.
fn pin(cpu: usize) {
    // SAFETY: a zeroed cpu_set_t is valid; CPU_SET on an index below CPU_SETSIZE.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            eprintln!("warning: cannot pin to CPU {cpu}");
        }
    }
}

/// One ping-pong over two iceoryx2 events of service type `S`: the returned histogram has
/// the one-way wake-up times (round trip / 2).
fn iceoryx2_ping_pong<S: Service>(
    tag: &str,
    cpus: (usize, usize),
    wait: Wait,
    round_trips: usize,
) -> Result<LatencyHistogram, Box<dyn std::error::Error>> {
    let run = format!("rsm-hil-bench-events/{}/{tag}", std::process::id());
    let ping_name = format!("{run}/ping");
    let pong_name = format!("{run}/pong");
    let stop = AtomicBool::new(false);
    let mut hist = LatencyHistogram::new();
    // iceoryx2 ports are not `Send`: each thread has its own node and ports.
    std::thread::scope(|scope| -> Result<(), Box<dyn std::error::Error>> {
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();
        let (stop, ping_name, pong_name) = (&stop, &ping_name, &pong_name);
        let echo = scope.spawn(move || -> Result<(), String> {
            pin(cpus.1);
            let err = |e: &dyn std::fmt::Display| format!("echo: {e}");
            let node = NodeBuilder::new().create::<S>().map_err(|e| err(&e))?;
            let open = |name: &str| -> Result<_, String> {
                let name: ServiceName = name.try_into().map_err(|e| err(&e))?;
                node.service_builder(&name)
                    .event()
                    .open_or_create()
                    .map_err(|e| err(&e))
            };
            let listener = open(ping_name)?
                .listener_builder()
                .create()
                .map_err(|e| err(&e))?;
            let notifier = open(pong_name)?
                .notifier_builder()
                .create()
                .map_err(|e| err(&e))?;
            let _ = ready_tx.send(());
            while !stop.load(Ordering::Relaxed) {
                let got = match wait {
                    Wait::Blocking => listener.blocking_wait(|_| {}),
                    Wait::Timed => listener.timed_wait(|_| {}, Duration::from_millis(1)),
                };
                if matches!(got, Ok(n) if n > 0) {
                    let _ = notifier.notify();
                }
            }
            Ok(())
        });
        pin(cpus.0);
        let node = NodeBuilder::new().create::<S>()?;
        let ping = node
            .service_builder(&ping_name.as_str().try_into()?)
            .event()
            .open_or_create()?;
        let pong = node
            .service_builder(&pong_name.as_str().try_into()?)
            .event()
            .open_or_create()?;
        let notifier = ping.notifier_builder().create()?;
        let listener = pong.listener_builder().create()?;
        ready_rx.recv_timeout(Duration::from_secs(10))?;
        for i in 0..round_trips + 1000 {
            let t0 = Instant::now();
            notifier.notify()?;
            loop {
                let got = match wait {
                    Wait::Blocking => listener.blocking_wait(|_| {})?,
                    Wait::Timed => listener.timed_wait(|_| {}, Duration::from_millis(1))?,
                };
                if got > 0 {
                    break;
                }
            }
            if i >= 1000 {
                hist.record((t0.elapsed().as_nanos() / 2) as u64);
            }
        }
        stop.store(true, Ordering::Relaxed);
        // Release the echo from a blocking wait.
        notifier.notify()?;
        echo.join().map_err(|_| "echo thread panicked")??;
        Ok(())
    })?;
    Ok(hist)
}

/// The same ping-pong over two rsm-ipc futex doorbells (`futex` wait, no spin).
fn doorbell_ping_pong(
    cpus: (usize, usize),
    round_trips: usize,
) -> Result<LatencyHistogram, Box<dyn std::error::Error>> {
    let dir = std::env::temp_dir();
    let ping_path = dir.join(format!("rsm-hil-bench-events-{}.ping", std::process::id()));
    let pong_path = dir.join(format!("rsm-hil-bench-events-{}.pong", std::process::id()));
    let ping = Doorbell::open_path(ping_path.clone())?;
    let pong = Doorbell::open_path(pong_path.clone())?;
    let stop = AtomicBool::new(false);
    let mut hist = LatencyHistogram::new();
    // Waits for the counter of `bell` to pass `seen` (returns the new count).
    fn wait_ring(bell: &Doorbell, seen: &mut u32) {
        loop {
            let observed = bell.enter();
            if observed != *seen {
                bell.leave();
                *seen = observed;
                return;
            }
            // Rang, timed out or interrupted: look at the counter again.
            let _: Sleep = bell.sleep(observed, 1_000_000);
            bell.leave();
        }
    }
    std::thread::scope(|scope| {
        let (ping, pong, stop) = (&ping, &pong, &stop);
        // Both counters as they are before the first ring.
        let ping_start = ping.enter();
        ping.leave();
        let mut seen = pong.enter();
        pong.leave();
        let echo = scope.spawn(move || {
            pin(cpus.1);
            let mut seen = ping_start;
            while !stop.load(Ordering::Relaxed) {
                wait_ring(ping, &mut seen);
                pong.ring();
            }
        });
        pin(cpus.0);
        for i in 0..round_trips + 1000 {
            let t0 = Instant::now();
            ping.ring();
            wait_ring(pong, &mut seen);
            if i >= 1000 {
                hist.record((t0.elapsed().as_nanos() / 2) as u64);
            }
        }
        stop.store(true, Ordering::Relaxed);
        ping.ring();
        let _ = echo.join();
    });
    drop((ping, pong));
    let _ = std::fs::remove_file(ping_path);
    let _ = std::fs::remove_file(pong_path);
    Ok(hist)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let round_trips: usize = match std::env::args().nth(1) {
        Some(n) => n.parse().map_err(|e| format!("ROUND_TRIPS {n:?}: {e}"))?,
        None => 20_000,
    };
    let cpus = std::thread::available_parallelism().map_or(1, usize::from);
    let mut placements = vec![("one CPU", (0, 0))];
    if cpus >= 2 {
        placements.push(("two CPUs", (0, 1)));
    }
    println!(
        "one-way wake-up (round trip / 2) over {round_trips} round trips, us\n\n\
         | variant | wait | placement | p50 | p99 | p99.9 | max |\n|---|---|---|---|---|---|---|"
    );
    for (placement, pair) in placements {
        type Bench = Box<dyn Fn() -> Result<LatencyHistogram, Box<dyn std::error::Error>>>;
        let rows: Vec<(&str, &str, Bench)> = vec![
            (
                "socket (iceoryx2 default)",
                "blocking",
                Box::new(move || {
                    iceoryx2_ping_pong::<ipc::Service>("socket", pair, Wait::Blocking, round_trips)
                }),
            ),
            (
                "socket (iceoryx2 default)",
                "timed 1 ms",
                Box::new(move || {
                    iceoryx2_ping_pong::<ipc::Service>("socket-t", pair, Wait::Timed, round_trips)
                }),
            ),
            (
                "semaphore (custom service type)",
                "blocking",
                Box::new(move || {
                    iceoryx2_ping_pong::<SemaphoreService>("sem", pair, Wait::Blocking, round_trips)
                }),
            ),
            (
                "semaphore (custom service type)",
                "timed 1 ms",
                Box::new(move || {
                    iceoryx2_ping_pong::<SemaphoreService>("sem-t", pair, Wait::Timed, round_trips)
                }),
            ),
            (
                "doorbell (rsm-ipc futex)",
                "timed 1 ms",
                Box::new(move || doorbell_ping_pong(pair, round_trips)),
            ),
        ];
        for (variant, wait, bench) in rows {
            let s = bench()?.summary();
            println!(
                "| {variant} | {wait} | {placement} | {:.1} | {:.1} | {:.1} | {:.1} |",
                s.p50_ns as f64 / 1e3,
                s.p99_ns as f64 / 1e3,
                s.p999_ns as f64 / 1e3,
                s.max_ns as f64 / 1e3
            );
        }
    }
    publisher_count_cost()?;
    Ok(())
}

/// The plant's per-cycle foreign-publisher check against a system call (issue 15 point 5).
fn publisher_count_cost() -> Result<(), Box<dyn std::error::Error>> {
    use rsm_ipc::{Actuation, IpcNode, RunId, ServiceNames, SubscriberRole};
    let run = RunId::new(&format!("bench-publisher-count-{}", std::process::id()))?;
    let node = IpcNode::new("bench", ServiceNames::new(run))?;
    let _publisher = node.publisher::<Actuation>()?;
    let subscriber = node.subscriber::<Actuation>(SubscriberRole::RealTime)?;
    const N: u32 = 1_000_000;
    let best = |f: &dyn Fn() -> usize| {
        (0..5)
            .map(|_| {
                let start = Instant::now();
                let mut sum = 0;
                for _ in 0..N {
                    sum += std::hint::black_box(f());
                }
                std::hint::black_box(sum);
                start.elapsed().as_secs_f64() * 1e9 / f64::from(N)
            })
            .fold(f64::INFINITY, f64::min)
    };
    let count_ns = best(&|| subscriber.publisher_count());
    // SAFETY: getppid has no preconditions.
    let syscall_ns = best(&|| unsafe { libc::getppid() } as usize);
    println!(
        "\nper-cycle foreign-publisher check: publisher_count {count_ns:.1} ns per call, \
         getppid {syscall_ns:.1} ns"
    );
    Ok(())
}
