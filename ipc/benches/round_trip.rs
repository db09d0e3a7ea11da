//! iceoryx2 latency between a plant thread and a controller thread, release build:
//!
//! ```text
//! cargo bench -p rsm-ipc --bench round_trip [-- --cycles N --pin --slack --fifo]
//! ```
//!
//! 1. Back to back: the plant publishes measurement k and spins for actuation k; the
//!    controller spins for the measurement and answers at once. Round trip =
//!    receive instant of actuation k - sampling instant of measurement k.
//! 2. 4 kHz: the plant wakes at absolute 250 us deadlines, publishes and notifies, then
//!    spins for the actuation until the next period starts (a miss otherwise); the
//!    controller waits with each strategy (spin, event, sleep-then-spin with a 50 us
//!    margin). Turnaround as in 1, plus the plant's wake-up latency and skipped periods.
//!
//! `--pin` pins the plant to CPU 0 and the controller to CPU 1; `--slack` sets both threads'
//! timer slack to 1 ns (Linux's default of 50 us delays every sleep); `--fifo` runs the plant
//! thread (which sleeps between periods) under SCHED_FIFO 80. The controller stays under the
//! normal scheduler: a spinning SCHED_FIFO thread would take a whole vCPU of this 2-vCPU VM.

use std::error::Error;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use rsm_ipc::names::EventDirection;
use rsm_ipc::realtime::{Setup, pin_to_cpus, set_fifo_priority, set_timer_slack_ns};
use rsm_ipc::services::SubscriberRole;
use rsm_ipc::{
    Actuation, IpcNode, LatencyHistogram, Measurement, PeriodicClock, RunId, ServiceNames,
    WaitStrategy, Waiter, monotonic_now_ns,
};

const TIMEOUT_NS: u64 = 100_000_000;
const PERIOD_NS: u64 = 250_000;

/// Options of the real-time threads.
#[derive(Clone, Copy)]
struct Tuning {
    pin: bool,
    slack: bool,
    fifo: bool,
}

/// SCHED_FIFO priority of the plant thread with `--fifo`.
const PLANT_FIFO_PRIORITY: i32 = 80;

fn tune(cpu: usize, tuning: Tuning) -> Result<(), Box<dyn Error>> {
    let mut setups = Vec::new();
    if tuning.pin {
        setups.push(pin_to_cpus(&[cpu])?);
    }
    if tuning.slack {
        setups.push(set_timer_slack_ns(1));
    }
    if tuning.fifo && cpu == 0 {
        setups.push(set_fifo_priority(PLANT_FIFO_PRIORITY)?);
    }
    for setup in setups {
        if let Setup::Degraded(warning) = setup {
            eprintln!("warning: {warning}");
        }
    }
    Ok(())
}

/// The controller: waits for each measurement and answers with actuation `seq`.
fn controller(
    names: ServiceNames,
    strategy: WaitStrategy,
    period_ns: u64,
    stop: Arc<AtomicBool>,
    tuning: Tuning,
) -> Result<(), String> {
    tune(1, tuning).map_err(|e| e.to_string())?;
    let node = IpcNode::new("controller", names).map_err(|e| e.to_string())?;
    let waiter = Waiter::<Measurement>::new(&node, strategy).map_err(|e| e.to_string())?;
    let publisher = node.publisher::<Actuation>().map_err(|e| e.to_string())?;
    let mut expected_ns = monotonic_now_ns();
    while !stop.load(Ordering::Relaxed) {
        let now = monotonic_now_ns();
        let Some(latest) = waiter
            .wait(expected_ns, now + TIMEOUT_NS / 10)
            .map_err(|e| e.to_string())?
        else {
            continue;
        };
        let t_rx = monotonic_now_ns();
        let actuation = Actuation {
            seq: latest.sample.seq,
            t_ctrl_rx_ns: t_rx,
            t_ctrl_tx_ns: monotonic_now_ns(),
            ..Actuation::default()
        };
        publisher.publish(&actuation).map_err(|e| e.to_string())?;
        expected_ns = latest.sample.t_sample_ns + period_ns;
    }
    Ok(())
}

struct Figures {
    turnaround: LatencyHistogram,
    transport_in: LatencyHistogram,
    transport_out: LatencyHistogram,
    publish: LatencyHistogram,
    wake_up: LatencyHistogram,
    misses: u64,
}

/// The plant side of one run.
fn run(
    label: &str,
    strategy: WaitStrategy,
    period_ns: Option<u64>,
    cycles: u64,
    tuning: Tuning,
) -> Result<(), Box<dyn Error>> {
    let names = ServiceNames::new(RunId::unique());
    let node = IpcNode::new("plant", names.clone())?;
    let measurements = node.publisher::<Measurement>()?;
    let notifier = node.notifier(EventDirection::PlantToController)?;
    let actuations = node.subscriber::<Actuation>(SubscriberRole::RealTime)?;
    let stop = Arc::new(AtomicBool::new(false));
    let controller = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            controller(names, strategy, period_ns.unwrap_or(0), stop, tuning)
        })
    };
    tune(0, tuning)?;
    while measurements.subscriber_count() == 0 || actuations.publisher_count() == 0 {
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let mut figures = Figures {
        turnaround: LatencyHistogram::new(),
        transport_in: LatencyHistogram::new(),
        transport_out: LatencyHistogram::new(),
        publish: LatencyHistogram::new(),
        wake_up: LatencyHistogram::new(),
        misses: 0,
    };
    let mut clock = period_ns.map(PeriodicClock::new).transpose()?;
    let warm_up = cycles / 10;
    for k in 0..warm_up + cycles {
        if let Some(clock) = clock.as_mut() {
            let tick = clock.wait();
            if k >= warm_up {
                figures.wake_up.record(tick.latency_ns());
            }
        }
        let t_sample = monotonic_now_ns();
        measurements.publish(&Measurement {
            seq: k,
            t_sample_ns: t_sample,
            ..Measurement::default()
        })?;
        notifier.notify()?;
        let t_published = monotonic_now_ns();
        // Periodic: the answer must come before the next period starts (a deadline miss
        // otherwise); back to back: within the timeout.
        let give_up_ns = clock
            .as_ref()
            .map_or(t_sample + TIMEOUT_NS, PeriodicClock::next_deadline_ns);
        let answer = loop {
            if let Some(a) = actuations.receive_latest()?
                && a.sample.seq == k
            {
                break Some(a.sample);
            }
            if monotonic_now_ns() >= give_up_ns {
                break None;
            }
            core::hint::spin_loop();
        };
        let t_rx = monotonic_now_ns();
        if k < warm_up {
            continue;
        }
        figures.publish.record(t_published - t_sample);
        match answer {
            Some(a) => {
                figures.turnaround.record(t_rx - t_sample);
                figures
                    .transport_in
                    .record(a.t_ctrl_rx_ns.saturating_sub(t_sample));
                figures
                    .transport_out
                    .record(t_rx.saturating_sub(a.t_ctrl_tx_ns));
            }
            None => figures.misses += 1,
        }
    }
    stop.store(true, Ordering::Relaxed);
    controller.join().map_err(|_| "controller panicked")??;

    println!("{label}:");
    println!(
        "  round trip / turnaround  {}",
        figures.turnaround.summary()
    );
    println!(
        "  transport plant->ctrl    {}",
        figures.transport_in.summary()
    );
    println!(
        "  transport ctrl->plant    {}",
        figures.transport_out.summary()
    );
    println!("  publish + notify         {}", figures.publish.summary());
    if let Some(clock) = &clock {
        println!("  plant wake-up latency    {}", figures.wake_up.summary());
        println!("  plant deadlines overrun  {}", clock.overruns());
    }
    let miss = if clock.is_some() {
        "no answer before the next period"
    } else {
        "no answer within 100 ms"
    };
    println!("  {miss}: {} of {cycles}", figures.misses);
    Ok(())
}

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().collect();
    let cycles = args
        .iter()
        .position(|a| a == "--cycles")
        .and_then(|i| args.get(i + 1))
        .map(|n| n.parse::<u64>())
        .transpose()?
        .unwrap_or(20_000);
    let tuning = Tuning {
        pin: args.iter().any(|a| a == "--pin"),
        slack: args.iter().any(|a| a == "--slack"),
        fifo: args.iter().any(|a| a == "--fifo"),
    };
    println!(
        "iceoryx2 plant <-> controller, {cycles} cycles per case, pinned: {}, timer slack 1 ns: {}, plant SCHED_FIFO {PLANT_FIFO_PRIORITY}: {}",
        tuning.pin, tuning.slack, tuning.fifo
    );
    run(
        "back to back, spin",
        WaitStrategy::Spin,
        None,
        cycles * 5,
        tuning,
    )?;
    let period = Some(PERIOD_NS);
    run(
        "4 kHz, controller spins",
        WaitStrategy::Spin,
        period,
        cycles,
        tuning,
    )?;
    run(
        "4 kHz, controller waits on the event",
        WaitStrategy::Event,
        period,
        cycles,
        tuning,
    )?;
    run(
        "4 kHz, controller sleeps until 50 us before the sample, then spins",
        WaitStrategy::SleepThenSpin { margin_ns: 50_000 },
        period,
        cycles,
        tuning,
    )?;
    Ok(())
}
