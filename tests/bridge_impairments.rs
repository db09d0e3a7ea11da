//! Issue 11, fault injection: a realtime bridge run (4 kHz, PI, 0.5 s = 2000 periods)
//! through the seeded UDP relay of `rsm-impair` (the kernel has no netem) between the
//! bridge and a local `rsm-hil io-endpoint`, once per impairment kind at a fixed seed:
//!
//! - MEAS (board -> host) dropped, duplicated, reordered, corrupted (one bit): the bridge's
//!   counters, as recorded in the last `CycleTiming` of the run (v2, cumulative), equal
//!   what the relay's event log says it injected into the periods the run used; the run
//!   completes; every recorded measurement is a fresh period (strictly increasing `seq`)
//!   with physically plausible values (no corrupted or stale frame is ever applied); the
//!   recording decodes;
//! - MEAS delayed by 100 us: nothing is counted as lost, only a delayed period can be
//!   overtaken (then counted as reordered), and the wire time of each delayed period is at
//!   least half of the delay (the bridge's estimate is half the round trip);
//! - ACT (host -> board) dropped: the board's count of periods without their ACT equals
//!   the drops plus the ACTs that came late plus the ones the bridge never sent, and a
//!   dropped ACT is never applied.
//!
//! The seed of each kind is the first one whose decisions leave the handshake and the last
//! periods of the run alone (the run ends at a period boundary, where an impairment could
//! be counted either way); it is found by the relay's own planner, not by trial runs.

mod hil_support;

use std::net::{SocketAddr, UdpSocket};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;

use rsm_impair::{
    Direction, DirectionFilter, Event, ImpairSettings, Impairment, Planner, Relay, RelayConfig,
};
use rsm_ipc::{CycleTiming, Measurement, cycle_flags};
use rsm_recordings::read_recording;

/// Periods of the run: 0.5 s at 4 kHz.
const CYCLES: u64 = 2000;
/// One realtime run at a time: the suite's tests would otherwise share the 2 CPUs.
static SERIAL: Mutex<()> = Mutex::new(());

struct Outcome {
    summary: serde_json::Value,
    /// The io-endpoint's report at the end of its session (its final counters, which also
    /// count what reached it after its last MEAS).
    endpoint: serde_json::Value,
    timings: Vec<CycleTiming>,
    measurements: Vec<Measurement>,
    events: Vec<Event>,
}

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn start_endpoint(address: &str) -> (Child, std::io::BufReader<std::process::ChildStdout>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_rsm-hil"))
        .args(["io-endpoint", "--config"])
        .arg(hil_support::default_config())
        .args(["--run-id", "impair-endpoint", "--listen", address])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("io-endpoint");
    // Wait for its `ready` line.
    use std::io::BufRead;
    let stdout = child.stdout.take().expect("stdout");
    let mut reader = std::io::BufReader::new(stdout);
    let mut line = String::new();
    let _ = reader.read_line(&mut line);
    assert_eq!(line.trim(), "ready", "the endpoint starts");
    (child, reader)
}

/// The first seed from 1 whose decisions in `direction` leave the first datagram (the
/// handshake) and datagrams `CYCLES - 2 ..= CYCLES + 4` (the end of the run) untouched.
fn seed_for(impairment: Impairment, direction: Direction) -> u64 {
    let untouched =
        |e: &Event| !(e.dropped || e.duplicated || e.reordered || e.delayed || e.corrupted);
    (1..10_000)
        .find(|&seed| {
            let settings = ImpairSettings::uniform(seed, impairment, DirectionFilter::Both);
            let mut planner = Planner::new(&settings, direction);
            (0..=CYCLES + 5).all(|i| {
                let e = planner.plan(100);
                !(i == 0 || (CYCLES - 1..=CYCLES + 5).contains(&i)) || untouched(&e)
            })
        })
        .expect("a seed")
}

fn impaired_run(name: &str, impairment: Impairment, direction: Direction) -> Outcome {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = hil_support::scratch_dir(name);
    let endpoint_address = format!("127.0.0.1:{}", free_port());
    let (mut endpoint, mut endpoint_stdout) = start_endpoint(&endpoint_address);
    let filter = match direction {
        Direction::ToHost => DirectionFilter::ToHost,
        Direction::ToBoard => DirectionFilter::ToBoard,
    };
    let seed = seed_for(impairment, direction);
    let mut config = RelayConfig::new(
        "127.0.0.1:0".parse().expect("address"),
        endpoint_address.parse::<SocketAddr>().expect("address"),
        ImpairSettings::uniform(seed, impairment, filter),
    );
    config.event_log_capacity = 100_000;
    let relay = Relay::bind(config).expect("relay");
    let relay_address = relay.listen_addr().expect("relay address").to_string();
    let handle = relay.spawn().expect("relay thread");
    let record = dir.join("run.mcap");
    // The run must go on through the impairments and through the host stalls of a loaded
    // 2-vCPU machine: a long miss limit (the safe state has its own tests).
    let mut config =
        rsm_config::Config::load(hil_support::default_config()).expect("default config");
    config.run.max_consecutive_misses = 1000;
    let config_path = dir.join("config.toml");
    std::fs::write(&config_path, config.to_toml_string().expect("toml")).expect("config");
    let output = Command::new(env!("CARGO_BIN_EXE_rsm-hil"))
        .arg("run")
        .arg("--config")
        .arg(&config_path)
        .args([
            "--mode",
            "realtime",
            "--plant",
            "bridge",
            "--endpoint",
            &relay_address,
            "--controller",
            "pi",
            "--duration",
            "0.5",
            "--record",
            record.to_str().expect("utf-8 path"),
            "--json",
        ])
        .output()
        .expect("rsm-hil run");
    let outcome = handle.stop_and_join().expect("relay outcome");
    // The endpoint ends its session at the host's BYE and prints its report.
    let start = std::time::Instant::now();
    while endpoint.try_wait().ok().flatten().is_none()
        && start.elapsed() < std::time::Duration::from_secs(10)
    {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let _ = endpoint.kill();
    let _ = endpoint.wait();
    let mut endpoint_report = String::new();
    let _ = std::io::BufRead::read_line(&mut endpoint_stdout, &mut endpoint_report);
    assert!(
        output.status.success(),
        "{name}: the run continues through the impairment: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = hil_support::summary(&output);
    let recording = read_recording(&record).expect("the recording decodes");
    assert!(recording.integrity.complete, "{:?}", recording.integrity);
    let timings: Vec<CycleTiming> = recording.samples().collect();
    let measurements: Vec<Measurement> = recording.samples().collect();
    // Never a stale, duplicated or corrupted measurement: strictly increasing periods, and
    // values a 10 kW machine at 157 rad/s can have.
    assert!(
        measurements.windows(2).all(|w| w[0].seq < w[1].seq),
        "{name}"
    );
    for m in &measurements {
        let plausible = m.i_abc_a.iter().all(|i| i.abs() < 200.0)
            && (400.0..700.0).contains(&m.u_dc_v)
            && (-10.0..250.0).contains(&m.omega_m_rad_s)
            && (0.0..std::f64::consts::TAU).contains(&m.theta_m_rad);
        assert!(plausible, "{name}: implausible measurement {m:?}");
    }
    eprintln!(
        "{name}: seed {seed}, relay {:?}, wire {}",
        outcome.stats.direction(direction),
        summary["wire"]
    );
    let endpoint = serde_json::from_str(endpoint_report.trim())
        .unwrap_or_else(|e| panic!("{name}: the endpoint's report {endpoint_report:?}: {e}"));
    Outcome {
        summary,
        endpoint,
        timings,
        measurements,
        events: outcome.events,
    }
}

/// The MEAS events of the log (by length), with their period (the MEAS ordinal: the
/// endpoint sends one MEAS per period, in order).
fn meas_events(events: &[Event]) -> Vec<(u64, Event)> {
    events
        .iter()
        .filter(|e| {
            e.direction == Direction::ToHost && usize::from(e.len) == rsm_wire::MEAS_FRAME_LEN
        })
        .enumerate()
        .map(|(k, e)| (k as u64, *e))
        .collect()
}

/// Events of the periods before `CYCLES - 1` (those the run used for certain).
fn in_run(events: &[(u64, Event)], what: impl Fn(&Event) -> bool) -> u64 {
    events
        .iter()
        .filter(|(k, e)| *k < CYCLES - 1 && what(e))
        .count() as u64
}

fn last(outcome: &Outcome) -> CycleTiming {
    *outcome.timings.last().expect("timings")
}

fn impairment(f: impl FnOnce(&mut Impairment)) -> Impairment {
    let mut i = Impairment::NONE;
    f(&mut i);
    i
}

#[test]
fn dropped_meas_frames_are_counted_exactly_as_injected() {
    let o = impaired_run(
        "impair-drop",
        impairment(|i| i.drop = 0.03),
        Direction::ToHost,
    );
    let meas = meas_events(&o.events);
    let dropped = in_run(&meas, |e| e.dropped);
    assert!(dropped > 20, "the seed drops enough: {dropped}");
    let t = last(&o);
    assert_eq!(t.frames_lost, dropped, "{t:?}");
    assert_eq!(
        (t.frames_duplicated, t.frames_reordered, t.frames_bad_crc),
        (0, 0, 0)
    );
    assert_eq!(o.summary["wire_skipped_periods"].as_u64(), Some(dropped));
    assert_eq!(o.summary["lost_samples"].as_u64(), Some(0), "{}", o.summary);
    // Exactly the dropped periods are missing from the recording.
    let missing = (0..CYCLES - 1)
        .filter(|k| o.measurements.binary_search_by_key(k, |m| m.seq).is_err())
        .count() as u64;
    assert_eq!(missing, dropped);
}

#[test]
fn duplicated_meas_frames_are_counted_and_dropped() {
    let o = impaired_run(
        "impair-duplicate",
        impairment(|i| i.duplicate = 0.03),
        Direction::ToHost,
    );
    let duplicated = in_run(&meas_events(&o.events), |e| e.duplicated);
    assert!(duplicated > 20, "{duplicated}");
    let t = last(&o);
    assert_eq!(t.frames_duplicated, duplicated, "{t:?}");
    assert_eq!(
        (t.frames_lost, t.frames_reordered, t.frames_bad_crc),
        (0, 0, 0)
    );
    assert_eq!(o.measurements.len() as u64, CYCLES);
}

#[test]
fn reordered_meas_frames_are_counted_and_never_applied() {
    let o = impaired_run(
        "impair-reorder",
        impairment(|i| i.reorder = 0.03),
        Direction::ToHost,
    );
    let reordered = in_run(&meas_events(&o.events), |e| e.reordered);
    assert!(reordered > 20, "{reordered}");
    let t = last(&o);
    assert_eq!(t.frames_reordered, reordered, "{t:?}");
    assert_eq!(
        (t.frames_lost, t.frames_duplicated, t.frames_bad_crc),
        (0, 0, 0)
    );
    // A held frame arrives after its successor: too late, so its period is skipped.
    assert_eq!(o.summary["wire_skipped_periods"].as_u64(), Some(reordered));
    assert_eq!(o.measurements.len() as u64, CYCLES - reordered);
}

#[test]
fn corrupted_meas_frames_fail_the_crc_and_are_never_applied() {
    let o = impaired_run(
        "impair-corrupt",
        impairment(|i| i.corrupt = 0.03),
        Direction::ToHost,
    );
    let corrupted = in_run(&meas_events(&o.events), |e| e.corrupted);
    assert!(corrupted > 20, "{corrupted}");
    let t = last(&o);
    // CRC-32 detects every single-bit error.
    assert_eq!(t.frames_bad_crc, corrupted, "{t:?}");
    assert_eq!(
        t.frames_lost, corrupted,
        "a corrupted frame's period is lost"
    );
    assert_eq!(
        (t.frames_duplicated, t.frames_reordered, t.frames_malformed),
        (0, 0, 0)
    );
}

#[test]
fn delayed_meas_frames_arrive_and_show_in_the_wire_time() {
    let o = impaired_run(
        "impair-delay",
        impairment(|i| {
            i.delay = 0.05;
            i.delay_ns = 100_000;
        }),
        Direction::ToHost,
    );
    let meas = meas_events(&o.events);
    let delayed: Vec<u64> = meas
        .iter()
        .filter(|(k, e)| *k < CYCLES - 1 && e.delayed)
        .map(|(k, _)| *k)
        .collect();
    assert!(delayed.len() > 40, "{}", delayed.len());
    let t = last(&o);
    assert_eq!(
        (t.frames_lost, t.frames_duplicated, t.frames_bad_crc),
        (0, 0, 0),
        "{t:?}"
    );
    // A delayed frame can be overtaken by the next one when the endpoint, after a host
    // stall, sends two periods back to back: then it arrives too late and is counted as
    // reordered. Only delayed periods may be missing, and exactly as many as counted.
    let missing: Vec<u64> = (0..CYCLES - 1)
        .filter(|k| o.measurements.binary_search_by_key(k, |m| m.seq).is_err())
        .collect();
    assert_eq!(missing.len() as u64, t.frames_reordered, "{missing:?}");
    assert!(
        missing.iter().all(|k| delayed.contains(k)),
        "missing {missing:?} not all delayed"
    );
    let mut checked = 0;
    for k in delayed {
        let Some(timing) = o.timings.iter().find(|t| t.seq == k) else {
            continue;
        };
        // Cycles whose ACT the board acknowledged carry the wire estimate.
        if timing.wire_in_ns != 0 {
            assert!(
                timing.wire_in_ns >= 50_000,
                "period {k} was delayed by 100 us, wire estimate {} ns",
                timing.wire_in_ns
            );
            checked += 1;
        }
    }
    assert!(checked > 20, "{checked} delayed periods checked");
}

#[test]
fn dropped_act_frames_are_held_by_the_board_and_counted() {
    let o = impaired_run(
        "impair-act-drop",
        impairment(|i| i.drop = 0.03),
        Direction::ToBoard,
    );
    let act_len = usize::from(u16::try_from(rsm_wire::ACT_FRAME_LEN).unwrap_or(u16::MAX));
    let dropped = o
        .events
        .iter()
        .filter(|e| e.direction == Direction::ToBoard && usize::from(e.len) == act_len && e.dropped)
        .count() as u64;
    assert!(dropped > 20, "{dropped}");
    let not_sent = o.summary["wire"]["acts_not_sent"]
        .as_u64()
        .expect("acts_not_sent");
    // The board's final counters (its last MEAS cannot count an ACT still on its way): each
    // period without its ACT had it dropped by the relay, not sent by the bridge, or
    // arriving after its update instant; plus the period the host's BYE ended, which the
    // host never answers.
    let missing = o.endpoint["acts_missing"].as_u64().expect("acts_missing");
    let late = o.endpoint["acts_late"].as_u64().expect("acts_late");
    assert_eq!(
        missing,
        dropped + late + not_sent + 1,
        "board: missing {missing}, late {late}; bridge: not sent {not_sent}; relay dropped \
         {dropped}"
    );
    // What the board reported in its last MEAS lags its final count by the ACTs in flight.
    let t = last(&o);
    assert!(t.acts_missing <= missing && t.acts_late <= late, "{t:?}");
    // Each dropped ACT's period is flagged HELD (the board held the last actuation).
    let held = o
        .timings
        .iter()
        .filter(|t| t.flags & cycle_flags::HELD != 0)
        .count() as u64;
    assert!(held >= dropped, "held {held}, dropped {dropped}");
}
