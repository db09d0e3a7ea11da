//! The HIL loops allocate nothing per cycle beyond iceoryx2's one `Rc` per publish.
//!
//! - The per-cycle pieces that live in `rsm_hil::hil`: the deadline monitor's decision and
//!   the controller liveness check allocate nothing at all.
//! - The plant and controller process loops themselves ([`run_plant`], [`run_controller`],
//!   the code the `plant` and `controller` binaries run), in lockstep in two threads of this
//!   process: while the run is in its steady state (a window over measurements 1000 to
//!   4000 of 8000, opened by the test thread following the measurement stream), every
//!   allocation of either thread is recorded with its backtrace. The only ones allowed are
//!   iceoryx2 0.10's one `Rc` per loan inside `publish` (upstream issue
//!   eclipse-iceoryx/iceoryx2#101; pinned down exactly in rsm-ipc's `no_alloc` test), and
//!   the controller's check whether the plant is gone, which runs only after 100 ms
//!   without a measurement (a host stall of this shared VM; no cycle is waiting then) and
//!   lists the nodes through iceoryx2.
//!   (Set-up and shutdown allocate, and are outside the window.)

use rsm_alloc_counter::{CountingAllocator, close_window, counted, open_window, watched};
use rsm_config::{Config, MissPolicy, RunMode};
use rsm_hil::hil::controller::run_controller;
use rsm_hil::hil::liveness::ProcessWatch;
use rsm_hil::hil::monitor::{DeadlineMonitor, Received};
use rsm_hil::hil::plant::{PlantOptions, run_plant};
use rsm_hil::hil::setup::ProcessSetup;
use rsm_ipc::{Actuation, IpcNode, Measurement, RunId, ServiceNames, Subscriber, SubscriberRole};
use rsm_machine::fem::MachineData;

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

#[test]
fn the_plant_and_controller_loops_allocate_only_in_publish() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut config = Config::load(root.join("config/default.toml")).expect("default config");
    config.run.mode = RunMode::Lockstep;
    let machine = MachineData::load(root.join(&config.machine.data_file)).expect("machine data");
    let scenario = config.load_scenario().expect("scenario");
    let setup = ProcessSetup {
        config,
        machine,
        scenario,
        run_id: RunId::unique(),
    };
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
            let window = follow_and_open_window(&measurements);
            let plant = plant.join().expect("plant thread");
            let controller = controller.join().expect("controller thread");
            (plant, controller, window)
        });
    let plant = plant.expect("plant loop");
    let controller = controller.expect("controller loop");
    assert_eq!((plant.cycles, controller.cycles), (RUN_CYCLES, RUN_CYCLES));
    let (first, last) = window.expect("the window opened and closed inside the run");
    eprintln!(
        "window over measurements {first}..{last}: plant {} allocations, controller {}",
        plant_seen.count(),
        controller_seen.count()
    );
    for (name, seen) in [("plant", &plant_seen), ("controller", &controller_seen)] {
        let outside = seen.outside(&[LOAN_FRAME, SILENCE_FRAME]);
        assert!(
            outside.is_empty(),
            "the {name} loop allocated outside iceoryx2's publish (and the silent-plant check):\n{}",
            outside
                .iter()
                .map(|(trace, n)| format!("{n} times at\n{trace}"))
                .collect::<Vec<_>>()
                .join("\n")
        );
        // The counter saw the loop: the publishes' allocations are there.
        assert!(seen.count() >= last - first, "{name}: {}", seen.count());
    }
}

/// Follows the measurements; opens the window at the first one at or after
/// `WINDOW_SEQ.0` and closes it at the first at or after `WINDOW_SEQ.1`. Returns those
/// sequence numbers, or `None` (window closed) if the run did not get there in 60 s.
fn follow_and_open_window(measurements: &Subscriber<Measurement>) -> Option<(u64, u64)> {
    let start = std::time::Instant::now();
    let mut first = None;
    while start.elapsed() < std::time::Duration::from_secs(60) {
        let latest = measurements.receive_latest().expect("receive measurement");
        if let Some(seq) = latest.map(|l| l.sample.seq) {
            match first {
                None if seq >= WINDOW_SEQ.0 => {
                    open_window();
                    first = Some(seq);
                }
                Some(first) if seq >= WINDOW_SEQ.1 => {
                    close_window();
                    return Some((first, seq));
                }
                _ => {}
            }
        }
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
    close_window();
    None
}
