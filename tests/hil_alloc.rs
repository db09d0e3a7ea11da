//! The HIL loops allocate nothing per cycle beyond iceoryx2's one `Rc` per publish.
//!
//! - The per-cycle pieces that live in `rsm_hil::hil`: the deadline monitor's decision and
//!   the controller liveness check allocate nothing at all.
//! - The plant and controller process loops themselves ([`run_plant`], [`run_controller`],
//!   the code the `plant` and `controller` binaries run), in lockstep in two threads of this
//!   process: while the run is in its steady state (a window over measurements 1000 to
//!   4000 of 8000, opened by the test thread following the measurement stream), every
//!   allocation of either thread is recorded with its backtrace, and counted by where it
//!   happened:
//!   - iceoryx2 0.10's `Rc` per loan inside `publish` (upstream issue
//!     eclipse-iceoryx/iceoryx2#101; pinned down exactly in rsm-ipc's `no_alloc` test): at
//!     most one per publish, i.e. per cycle of the window at most 4 in the plant (cycle
//!     timing, setpoint, truth, measurement) and 2 in the controller (actuation, state);
//!   - the controller's check whether the plant is gone, which lists the nodes through
//!     iceoryx2 only after 100 ms without a measurement (a host stall of this shared VM, or
//!     the recording of a backtrace here; no cycle is waiting then): none unless the test
//!     thread saw the measurements stop for that long inside the window, and per silence
//!     at most one check at 100 ms and one per 10 ms wait slice after it, each allocating
//!     what one clean-up and publisher count allocate on the test thread's node;
//!   - anywhere else: none.
//!
//!   (Set-up and shutdown allocate, and are outside the window.)
//! - The bridge and io-endpoint loops (issue 11), in lockstep over UDP on loopback with the
//!   controller: the same window; the endpoint allocates nothing at all, the bridge at most
//!   once per publish (cycle timing, setpoint, truth, measurement).

mod hil_support;

use rsm_alloc_counter::{CountingAllocator, close_window, counted, open_window, watched};
use rsm_config::{MissPolicy, RunMode};
use rsm_hil::hil::controller::run_controller;
use rsm_hil::hil::liveness::ProcessWatch;
use rsm_hil::hil::monitor::{DeadlineMonitor, Received};
use rsm_hil::hil::plant::{PlantOptions, run_plant};
use rsm_ipc::{Actuation, IpcNode, Measurement, ServiceNames, Subscriber, SubscriberRole};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn the_monitor_and_the_liveness_check_do_not_allocate() {
    let mut monitor = DeadlineMonitor::new(250_000, MissPolicy::Hold, 1_000_000);
    let watch = ProcessWatch::new(i32::try_from(std::process::id()).expect("pid")).expect("watch");
    let (flags, seen) = counted(true, || {
        let mut flags = 0;
        for k in 0..10_000_u64 {
            let received = (k % 7 != 0).then_some(Received {
                actuation: Actuation {
                    seq: k,
                    ..Actuation::default()
                },
                t_act_rx_ns: k * 250_000 + 40_000,
            });
            let (timing, _) = monitor.close_cycle(k, k * 250_000, received, watch.has_exited());
            flags |= timing.flags;
        }
        flags
    });
    assert_eq!(seen.count, 0, "allocated at {}", seen.where_first());
    assert_ne!(flags, 0);
    assert!(monitor.deadline_misses() > 0);
}

/// Measurements from which, and up to which, the loops are watched (steady state: well
/// after the start, well before the end of the run).
const WINDOW_SEQ: (u64, u64) = (1_000, 4_000);
/// Cycles of the run.
const RUN_CYCLES: u64 = 8_000;
/// The one allocation iceoryx2 0.10 makes per publish (upstream #101).
const LOAN_FRAME: &str = "loan_uninit";
/// The controller's liveness check of a silent plant (`hil::controller::plant_gone`).
const SILENCE_FRAME: &str = "plant_gone";
/// Publishes per cycle of the plant loop: cycle timing, setpoint, truth, measurement.
const PLANT_PUBLISHES: u64 = 4;
/// Publishes per cycle of the controller loop: actuation, controller state.
const CONTROLLER_PUBLISHES: u64 = 2;
/// The controller's `PLANT_SILENCE` (`hil::controller`): no liveness check runs before.
const PLANT_SILENCE: std::time::Duration = std::time::Duration::from_millis(100);
/// Allowance of the test thread's own observation of a silence: it polls every 0.2 ms and
/// sees a measurement up to that late (a gap it sees is at most that much shorter).
const OBSERVATION_SLACK: std::time::Duration = std::time::Duration::from_millis(5);
/// The controller's `WAIT_SLICE_NS` (`hil::controller`): at most one check per slice.
const WAIT_SLICE: std::time::Duration = std::time::Duration::from_millis(10);

/// What the test thread saw of the window.
#[derive(Debug, Clone, Copy)]
struct Window {
    /// The measurement seen when the window opened.
    first: u64,
    /// The measurement seen when it closed.
    last: u64,
    /// The newest measurement right after it closed (no cycle of the window is later).
    after: u64,
    /// Gaps of at least `PLANT_SILENCE - OBSERVATION_SLACK` without a new measurement.
    silences: u64,
    /// The longest gap without a new measurement.
    longest_gap: std::time::Duration,
    /// Liveness checks the controller can have run in those silences: per silence one at
    /// `PLANT_SILENCE` and one per `WAIT_SLICE` after it.
    checks_allowed: u64,
    /// Allocations of one such check (node clean-up and publisher count), measured on the
    /// test thread's node while the run's nodes exist.
    per_check: u64,
}

/// The allocations of `seen` by place: (in a loan, in the silence check, elsewhere with
/// their backtraces).
fn by_place(seen: &rsm_alloc_counter::WindowAllocations) -> (u64, u64, Vec<(&str, u64)>) {
    let count = |frame: &str| {
        seen.traces
            .iter()
            .filter(|(trace, _)| trace.contains(frame))
            .map(|(_, n)| n)
            .sum::<u64>()
    };
    (
        count(LOAN_FRAME),
        count(SILENCE_FRAME),
        seen.outside(&[LOAN_FRAME, SILENCE_FRAME]),
    )
}

/// The steady-state window is one for the whole process: the two loop tests must not run
/// at once (one's set-up would fall into the other's window).
static LOOP_TESTS: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn the_plant_and_controller_loops_allocate_only_in_publish() {
    let _serial = LOOP_TESTS
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let setup = hil_support::default_setup(RunMode::Lockstep);
    let options = PlantOptions {
        cycles: Some(RUN_CYCLES),
        expect_subscribers: 1,
        controller_pid: None,
    };
    // The test thread follows the measurements and opens the window over WINDOW_SEQ.
    let observer =
        IpcNode::new("observer", ServiceNames::new(setup.run_id.clone())).expect("observer node");
    let measurements = observer
        .subscriber::<Measurement>(SubscriberRole::RealTime)
        .expect("measurement subscriber");
    let ((plant, plant_seen), (controller, controller_seen), window) =
        std::thread::scope(|scope| {
            let controller = scope.spawn(|| watched(|| run_controller(&setup, || {})));
            let plant = scope.spawn(|| watched(|| run_plant(&setup, &options, || {})));
            let window = follow_and_open_window(&observer, &measurements);
            let plant = plant.join().expect("plant thread");
            let controller = controller.join().expect("controller thread");
            (plant, controller, window)
        });
    let plant = plant.expect("plant loop");
    let controller = controller.expect("controller loop");
    assert_eq!((plant.cycles, controller.cycles), (RUN_CYCLES, RUN_CYCLES));
    let window = window.expect("the window opened and closed inside the run");
    let Window {
        first,
        last,
        after,
        silences,
        longest_gap,
        checks_allowed,
        per_check,
    } = window;
    // Cycles of either loop with a part inside the window: measurements first..=after.
    let window_cycles = after - first + 1;
    eprintln!(
        "window over measurements {first}..{last} (newest after closing {after}), longest gap \
         {longest_gap:?}, {silences} silences ({checks_allowed} liveness checks of {per_check} \
         allocations allowed): plant {} allocations, controller {}",
        plant_seen.count(),
        controller_seen.count()
    );
    for (name, seen, publishes) in [
        ("plant", &plant_seen, PLANT_PUBLISHES),
        ("controller", &controller_seen, CONTROLLER_PUBLISHES),
    ] {
        let (loans, silence_checks, outside) = by_place(seen);
        eprintln!("{name}: {loans} in loans, {silence_checks} in the silence check");
        assert!(
            outside.is_empty(),
            "the {name} loop allocated outside iceoryx2's publish (and the silent-plant check):\n{}",
            outside
                .iter()
                .map(|(trace, n)| format!("{n} times at\n{trace}"))
                .collect::<Vec<_>>()
                .join("\n")
        );
        // At most one allocation per publish.
        assert!(
            loans <= publishes * window_cycles,
            "{name}: {loans} loan allocations in {window_cycles} cycles of {publishes} publishes"
        );
        // The counter saw the loop: the publishes' allocations are there.
        assert!(loans >= last - first, "{name}: {loans} loan allocations");
        // The silence check allocates only when there was a silence, as often as it runs.
        assert!(
            silences > 0 || silence_checks == 0,
            "{name}: {silence_checks} allocations in the silence check, but the measurements \
             never stopped for {PLANT_SILENCE:?} (longest gap {longest_gap:?})"
        );
        assert!(
            silence_checks <= checks_allowed * per_check,
            "{name}: {silence_checks} allocations in the silence check, more than \
             {checks_allowed} checks of {per_check} in {silences} silences"
        );
    }
}

/// Follows the measurements; opens the window at the first one at or after
/// `WINDOW_SEQ.0` and closes it at the first at or after `WINDOW_SEQ.1`, timing the gaps
/// between new measurements in between. `None` (window closed) if the run did not get
/// there in 60 s.
fn follow_and_open_window(
    observer: &IpcNode,
    measurements: &Subscriber<Measurement>,
) -> Option<Window> {
    let start = std::time::Instant::now();
    let mut open: Option<(u64, u64)> = None;
    let mut silences = 0;
    let mut checks_allowed = 0;
    let mut longest_gap = std::time::Duration::ZERO;
    let mut last_new = std::time::Instant::now();
    while start.elapsed() < std::time::Duration::from_secs(60) {
        let latest = measurements.receive_latest().expect("receive measurement");
        let now = std::time::Instant::now();
        if let (Some((_, newest)), Some(seq)) =
            (open.as_mut(), latest.as_ref().map(|l| l.sample.seq))
            && seq > *newest
        {
            let gap = now - last_new;
            if gap + OBSERVATION_SLACK >= PLANT_SILENCE {
                silences += 1;
                let after_silence = (gap + OBSERVATION_SLACK).saturating_sub(PLANT_SILENCE);
                checks_allowed += 1 + (after_silence.as_nanos() / WAIT_SLICE.as_nanos()) as u64;
            }
            longest_gap = longest_gap.max(gap);
            *newest = seq;
            last_new = now;
        }
        if let Some(seq) = latest.map(|l| l.sample.seq) {
            match open {
                None if seq >= WINDOW_SEQ.0 => {
                    open_window();
                    open = Some((seq, seq));
                    last_new = std::time::Instant::now();
                }
                Some((first, _)) if seq >= WINDOW_SEQ.1 => {
                    close_window();
                    let after = measurements
                        .receive_latest()
                        .expect("receive measurement")
                        .map_or(seq, |l| l.sample.seq.max(seq));
                    let ((), one_check) = counted(false, || {
                        observer.cleanup_dead_nodes();
                        let _ = measurements.publisher_count();
                    });
                    return Some(Window {
                        first,
                        last: seq,
                        after,
                        silences,
                        longest_gap,
                        checks_allowed,
                        per_check: one_check.count,
                    });
                }
                _ => {}
            }
        }
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
    close_window();
    None
}

/// Publishes per cycle of the bridge loop: cycle timing, setpoint, truth (the emulated
/// board sends its truth), measurement.
const BRIDGE_PUBLISHES: u64 = 4;

/// The bridge's loop and the io-endpoint's loop (issue 11), in lockstep over UDP on
/// loopback with the controller, in three threads of this process: in the steady-state
/// window the endpoint (the board's stand-in: wire codec, tracker, plant emulator, no
/// iceoryx2) allocates nothing at all, the bridge only in iceoryx2's publish (at most one
/// per publish), the controller as in the emulator run.
#[test]
fn the_bridge_and_endpoint_loops_allocate_only_in_publish() {
    let _serial = LOOP_TESTS
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    use rsm_hil::hil::bridge::{BridgeOptions, run_bridge};
    use rsm_hil::hil::endpoint::run_endpoint;

    let setup = hil_support::default_setup(RunMode::Lockstep);
    // A free loopback port for the endpoint (taken and released; the endpoint binds it).
    let listen = std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("free loopback port");
    let options = BridgeOptions {
        endpoint: listen.to_string(),
        plant: PlantOptions {
            cycles: Some(RUN_CYCLES),
            expect_subscribers: 1,
            controller_pid: None,
        },
        silence_periods: setup.config.run.bridge.silence_periods,
        watchdog_periods: u32::try_from(setup.config.run.bridge.watchdog_periods)
            .expect("watchdog periods fit the frame's u32"),
    };
    let observer =
        IpcNode::new("observer", ServiceNames::new(setup.run_id.clone())).expect("observer node");
    let measurements = observer
        .subscriber::<Measurement>(SubscriberRole::RealTime)
        .expect("measurement subscriber");
    let ((endpoint, endpoint_seen), (bridge, bridge_seen), (controller, controller_seen), window) =
        std::thread::scope(|scope| {
            let (ready_tx, ready_rx) = std::sync::mpsc::channel();
            let endpoint = scope.spawn(|| {
                watched(|| {
                    run_endpoint(&setup, listen, move || {
                        let _ = ready_tx.send(());
                    })
                })
            });
            ready_rx
                .recv_timeout(std::time::Duration::from_secs(10))
                .expect("the endpoint bound its port");
            let controller = scope.spawn(|| watched(|| run_controller(&setup, || {})));
            let bridge = scope.spawn(|| watched(|| run_bridge(&setup, &options, || {})));
            let window = follow_and_open_window(&observer, &measurements);
            let bridge = bridge.join().expect("bridge thread");
            let controller = controller.join().expect("controller thread");
            let endpoint = endpoint.join().expect("endpoint thread");
            (endpoint, bridge, controller, window)
        });
    let bridge = bridge.expect("bridge loop");
    let controller = controller.expect("controller loop");
    let endpoint = endpoint.expect("endpoint loop");
    assert_eq!((bridge.cycles, controller.cycles), (RUN_CYCLES, RUN_CYCLES));
    assert!(endpoint.plant.cycles >= RUN_CYCLES, "{endpoint:?}");
    let window = window.expect("the window opened and closed inside the run");
    let window_cycles = window.after - window.first + 1;
    eprintln!(
        "window over measurements {}..{}: endpoint {} allocations, bridge {}, controller {}",
        window.first,
        window.last,
        endpoint_seen.count(),
        bridge_seen.count(),
        controller_seen.count()
    );
    assert_eq!(
        endpoint_seen.count(),
        0,
        "the endpoint loop allocated:\n{}",
        endpoint_seen
            .outside(&[])
            .iter()
            .map(|(trace, n)| format!("{n} times at\n{trace}"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    for (name, seen, publishes) in [
        ("bridge", &bridge_seen, BRIDGE_PUBLISHES),
        ("controller", &controller_seen, CONTROLLER_PUBLISHES),
    ] {
        let (loans, silence_checks, outside) = by_place(seen);
        assert!(
            outside.is_empty(),
            "the {name} loop allocated outside iceoryx2's publish:\n{}",
            outside
                .iter()
                .map(|(trace, n)| format!("{n} times at\n{trace}"))
                .collect::<Vec<_>>()
                .join("\n")
        );
        assert!(
            loans <= publishes * window_cycles,
            "{name}: {loans} loan allocations in {window_cycles} cycles of {publishes} publishes"
        );
        assert!(
            loans >= window.last - window.first,
            "{name}: {loans} loan allocations"
        );
        assert!(
            silence_checks <= window.checks_allowed * window.per_check,
            "{name}: {silence_checks} allocations in the silence check"
        );
    }
}
