//! Issue 14: the live view (`rsm-hil run --live`, the `live` process) against a Foxglove
//! WebSocket client in Python (`tests/live_client.py`, the `websockets` package of the
//! virtual environment of `scripts/setup-python.sh`; without it the tests fail and say so),
//! and the terminal progress of a run.
//!
//! The client is started first and retries until the server listens; nothing in the product
//! waits for a client. Lockstep runs are as fast as the machine (tens of times real time
//! here), so they last 2 s of simulated time: 8000 cycles, within the recorder's 8192-sample
//! buffers, so the recording is complete however far the recorder falls behind. The stalled
//! client's run is realtime (5 s at 4 kHz), so that the client stalls for 120 000 messages.

mod hil_support;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use rsm_hil::hil::live::{LIVE_BACKLOG_MESSAGES, TIME_BROADCAST_INTERVAL_NS};
use rsm_ipc::Stream;

const TOPICS: [&str; 6] = [
    "/measurement",
    "/actuation",
    "/setpoint",
    "/controller_state",
    "/plant_truth",
    "/cycle_timing",
];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The virtual environment's Python, with `websockets`, `mcap` and `mcap_ros2`.
fn python() -> PathBuf {
    let python = root().join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run scripts/setup-python.sh",
        python.display()
    );
    let check = Command::new(&python)
        .args(["-c", "import websockets, mcap, mcap_ros2"])
        .output()
        .expect("python");
    assert!(
        check.status.success(),
        "the virtual environment lacks websockets/mcap/mcap_ros2 (scripts/setup-python.sh): {}",
        String::from_utf8_lossy(&check.stderr)
    );
    python
}

fn client(args: &[&str]) -> Command {
    let mut command = Command::new(python());
    command.arg(root().join("tests/live_client.py")).args(args);
    command
}

/// Starts the client in `mode` and waits until it tries to connect (its first line).
fn start_client(args: &[&str]) -> (Child, std::thread::JoinHandle<Vec<String>>) {
    let mut child = client(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("live_client.py");
    let stdout = child.stdout.take().expect("stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    let lines = std::thread::spawn(move || {
        let mut lines = Vec::new();
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if lines.is_empty() {
                let _ = tx.send(());
            }
            lines.push(line);
        }
        lines
    });
    assert!(
        rx.recv_timeout(Duration::from_secs(30)).is_ok(),
        "live_client.py {args:?} does not start"
    );
    (child, lines)
}

/// The last line the client printed, as JSON, once it has exited successfully.
fn client_json(
    mut child: Child,
    lines: std::thread::JoinHandle<Vec<String>>,
    timeout: Duration,
) -> serde_json::Value {
    let status = wait_with_timeout(&mut child, timeout).expect("live_client.py ends");
    let lines = lines.join().unwrap_or_default();
    assert!(status.success(), "live_client.py failed: {lines:?}");
    let last = lines.last().cloned().unwrap_or_default();
    serde_json::from_str(&last)
        .unwrap_or_else(|e| panic!("no JSON from live_client.py ({e}): {lines:?}"))
}

/// A TCP port on 127.0.0.1 that was free a moment ago.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn wait_with_timeout(child: &mut Child, timeout: Duration) -> Option<std::process::ExitStatus> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if let Ok(Some(status)) = child.try_wait() {
            return Some(status);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    None
}

fn output_of(child: Child, what: &str) -> Output {
    child
        .wait_with_output()
        .unwrap_or_else(|e| panic!("{what}: {e}"))
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// The live process's report on stderr (`live: report {json}`).
fn live_report(stderr: &str) -> serde_json::Value {
    let line = stderr
        .lines()
        .find_map(|l| l.strip_prefix(rsm_hil::hil::live::LIVE_REPORT_PREFIX))
        .unwrap_or_else(|| panic!("no live report on stderr:\n{stderr}"));
    serde_json::from_str(line).expect("live report JSON")
}

fn python_json(output: &Output) -> serde_json::Value {
    assert!(
        output.status.success(),
        "live_client.py failed:\n{}",
        stderr(output)
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    serde_json::from_str(stdout.lines().last().unwrap_or_default())
        .unwrap_or_else(|e| panic!("no JSON from live_client.py ({e}): {stdout}"))
}

/// The recording holds every sample of the run (`summary`: its `--json` summary): `cycles`
/// of every stream the plant publishes, and an actuation and a controller state for every
/// measurement the controller answered (realtime: all but `unanswered_measurements`).
fn assert_complete_recording(path: &Path, summary: &serde_json::Value) {
    let cycles = summary["cycles"].as_u64().expect("cycles");
    let unanswered = summary["unanswered_measurements"]
        .as_u64()
        .expect("unanswered_measurements");
    assert_eq!(summary["lost_samples"], 0, "{summary}");
    let recording = rsm_recordings::read_recording(path).expect("the recording reads");
    assert!(recording.integrity.complete, "{:?}", recording.integrity);
    for stream in Stream::ALL {
        let expected = match stream {
            Stream::Actuation | Stream::ControllerState => cycles - unanswered,
            _ => cycles,
        };
        assert_eq!(
            recording.count(stream) as u64,
            expected,
            "stream {} of {}",
            stream.name(),
            path.display()
        );
    }
}

/// A client connected during a lockstep run, subscribed to every channel, receives
/// messages on all six channels whose schemas (name, encoding `ros2msg`, text, message
/// encoding `cdr`, `type_name`) are the recording's, each of which mcap_ros2's decoder (the
/// one of `scripts/validate_mcap.py`) decodes and re-encodes to the same bytes, and each
/// of which is byte-identical to the recorded message of the same channel and `seq`.
#[test]
fn live_messages_are_the_recorded_bytes() {
    let dir = hil_support::scratch_dir("live-identical");
    let record = dir.join("run.mcap");
    let capture = dir.join("capture.json");
    let port = free_port();
    let url = format!("ws://127.0.0.1:{port}");
    let (collector, collector_lines) =
        start_client(&["collect", &url, capture.to_str().expect("utf-8")]);
    let address = format!("127.0.0.1:{port}");
    let run = hil_support::run(&[
        "--mode",
        "lockstep",
        "--duration",
        "2",
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
        "--live",
        &address,
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    let summary = hil_support::summary(&run);
    assert_eq!(summary["cycles"], 8000);
    assert_complete_recording(&record, &summary);
    // The client ends when the server closes the connection.
    let collected = client_json(collector, collector_lines, Duration::from_secs(60));
    assert_eq!(collected["bad_frames"], 0, "{collected}");

    let compare = client(&[
        "compare",
        capture.to_str().expect("utf-8"),
        record.to_str().expect("utf-8"),
    ])
    .output()
    .expect("live_client.py compare");
    let report = python_json(&compare);
    assert_eq!(report["subprotocol"], "foxglove.sdk.v1");
    assert_eq!(report["bad_frames"], 0);
    // The viewer's clock is the messages' log time: the server has the `time` capability and
    // broadcasts log times of what it sends, non-decreasing, one per interval at most.
    let capabilities = report["capabilities"].as_array().expect("capabilities");
    assert!(capabilities.iter().any(|c| c == "time"), "{report}");
    let time = &report["time"];
    assert!(time["count"].as_u64().unwrap_or(0) >= 10, "{time}");
    assert_eq!(time["monotonic"], true, "{time}");
    assert_eq!(time["outside_log_times"], 0, "{time}");
    assert!(
        time["min_step_ns"].as_u64().unwrap_or(0) >= TIME_BROADCAST_INTERVAL_NS,
        "{time}"
    );
    let topics = report["topics"].as_object().expect("topics");
    assert_eq!(topics.len(), 6, "{report}");
    for topic in TOPICS {
        let t = &topics[topic];
        let n = |key: &str| t[key].as_u64().unwrap_or(u64::MAX);
        assert_eq!(t["schema_equal"], true, "{topic}: {t}");
        assert!(n("received") >= 100, "{topic}: {t}");
        assert_eq!(n("decoded"), n("received"), "{topic}: {t}");
        assert_eq!(n("identical"), n("received"), "{topic}: {t}");
        assert_eq!(n("different"), 0, "{topic}: {t}");
        assert_eq!(n("not_recorded"), 0, "{topic}: {t}");
    }
}

/// `RssAnon` (the process's own heap and stacks, without the shared memory of the
/// iceoryx2 segments it maps) of `pid`, in bytes.
fn rss_anon(pid: i32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("RssAnon:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map(|kb| kb * 1024)
}

/// A client that subscribes to every channel and then never reads: the run completes, the
/// recording has every sample, and the live process's own memory (`RssAnon`, sampled
/// through the run) grows by less than the server's per-client queue can hold:
/// [`LIVE_BACKLOG_MESSAGES`] frames of at most 197 bytes (256 with the allocator's
/// rounding), twice (the data queue and the frames in the WebSocket writer), plus 4 MiB
/// for the runtime's buffers. The run's 120 000 messages after the client stalls (~200
/// bytes each, 24 MB) are many times that.
#[test]
fn a_stalled_client_neither_stops_the_run_nor_grows_memory() {
    let dir = hil_support::scratch_dir("live-stalled");
    let record = dir.join("run.mcap");
    let ready = dir.join("client-ready");
    let port = free_port();
    let url = format!("ws://127.0.0.1:{port}");
    let (mut staller, _staller_lines) =
        start_client(&["stall", &url, ready.to_str().expect("utf-8")]);
    let address = format!("127.0.0.1:{port}");
    let launcher = hil_support::spawn_run(&[
        "--mode",
        "realtime",
        "--duration",
        "5",
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
        "--live",
        &address,
    ]);
    let live = hil_support::wait_for_child(launcher.id(), "live", Duration::from_secs(60))
        .expect("the live process starts");
    let start = Instant::now();
    while !ready.exists() && start.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(ready.exists(), "the client subscribed");
    let baseline = rss_anon(live).expect("RssAnon of the live process");
    let mut peak = baseline;
    let mut samples = 0;
    while hil_support::process_exists(live) {
        if let Some(rss) = rss_anon(live) {
            peak = peak.max(rss);
            samples += 1;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let run = output_of(launcher, "rsm-hil run");
    let _ = staller.kill();
    let _ = staller.wait();
    assert!(run.status.success(), "{}", stderr(&run));
    let summary = hil_support::summary(&run);
    let cycles = summary["cycles"].as_u64().expect("cycles");
    assert_eq!(cycles, 20_000);
    assert_complete_recording(&record, &summary);
    let report = live_report(&stderr(&run));
    let answered = cycles - summary["unanswered_measurements"].as_u64().unwrap_or(0);
    assert_eq!(
        report["samples"].as_u64(),
        Some(4 * cycles + 2 * answered),
        "the live process took every sample: {report}"
    );
    let bound = 2 * LIVE_BACKLOG_MESSAGES as u64 * 256 + 4 * 1024 * 1024;
    let growth = peak.saturating_sub(baseline);
    eprintln!(
        "live RssAnon: baseline {baseline} B, peak {peak} B, growth {growth} B, bound {bound} B \
         ({samples} samples); messages encoded {}",
        report["messages_encoded"]
    );
    assert!(samples >= 5, "memory sampled {samples} times");
    assert!(
        growth < bound,
        "the live process grew by {growth} B with a stalled client (bound {bound} B)"
    );
}

/// A client that offers only the old subprotocol `foxglove.websocket.v1` is refused with
/// the server's answer (HTTP 400, `Missing expected sec-websocket-protocol header`), and
/// the run completes with every sample recorded.
#[test]
fn an_old_subprotocol_is_refused_and_the_run_goes_on() {
    let dir = hil_support::scratch_dir("live-refused");
    let record = dir.join("run.mcap");
    let port = free_port();
    let url = format!("ws://127.0.0.1:{port}");
    let (refused, refused_lines) = start_client(&["refused", &url, "foxglove.websocket.v1"]);
    let address = format!("127.0.0.1:{port}");
    let run = hil_support::run(&[
        "--mode",
        "lockstep",
        "--duration",
        "2",
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
        "--live",
        &address,
    ]);
    let answer = client_json(refused, refused_lines, Duration::from_secs(60));
    assert_eq!(answer["refused"], true, "{answer}");
    assert_eq!(answer["status"], 400, "{answer}");
    assert_eq!(
        answer["body"], "Missing expected sec-websocket-protocol header",
        "{answer}"
    );
    assert!(run.status.success(), "{}", stderr(&run));
    let summary = hil_support::summary(&run);
    assert_eq!(summary["cycles"], 8000);
    assert_complete_recording(&record, &summary);
    assert_eq!(
        live_report(&stderr(&run))["messages_encoded"],
        0,
        "nothing is encoded without a subscribed client"
    );
}

/// The text with every run of digits replaced by `#` and every run of blanks by one
/// blank: the shape of a summary line, whatever its timings and their widths.
fn shape(text: &str) -> String {
    let text = text.split_whitespace().collect::<Vec<_>>().join(" ");
    let mut out = String::new();
    let mut in_digits = false;
    for c in text.chars() {
        if c.is_ascii_digit() {
            if !in_digits {
                out.push('#');
            }
            in_digits = true;
        } else {
            out.push(c);
            in_digits = false;
        }
    }
    out
}

/// Without a terminal, stdout is what it was before the live view and the status line:
/// with `--json` one line, the summary object, with the same keys with and without
/// `--live`; without `--json` the summary table, line for line the same shape as
/// a run without `--live`, and no carriage return or escape sequence (a status line) in
/// either. The lockstep tracking figure, deterministic, is the same in both. A live
/// process without a client encodes nothing.
#[test]
fn stdout_without_a_terminal_is_unchanged() {
    let dir = hil_support::scratch_dir("live-stdout");
    let port = free_port().to_string();
    let address = format!("127.0.0.1:{port}");
    // Long enough (8000 cycles) for the recorder's 200 ms progress reports to exist, were
    // they requested.
    let base = ["--mode", "lockstep", "--duration", "2"];
    let with = |extra: &[&str]| {
        let mut args: Vec<&str> = base.to_vec();
        args.extend_from_slice(extra);
        let out = hil_support::run(&args);
        assert!(out.status.success(), "{}", stderr(&out));
        out
    };
    let record = dir.join("a.mcap");
    let record = record.to_str().expect("utf-8");
    let mut key_sets = Vec::new();
    for extra in [
        vec!["--json", "--record", record],
        vec!["--json", "--record", record, "--live", &address],
    ] {
        let out = with(&extra);
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        assert_eq!(stdout.lines().count(), 1, "{extra:?}: {stdout}");
        assert!(!stdout.contains(['\r', '\x1b']), "{extra:?}: {stdout:?}");
        let summary: serde_json::Value = serde_json::from_str(&stdout).expect("JSON");
        let keys: Vec<String> = summary
            .as_object()
            .expect("object")
            .keys()
            .cloned()
            .collect();
        assert!(keys.len() >= 30, "{keys:?}");
        key_sets.push(keys);
    }
    assert_eq!(key_sets[0], key_sets[1], "the same summary with --live");
    let plain = with(&["--record", record]);
    let live = with(&["--record", record, "--live", &address]);
    let (plain_out, live_out) = (
        String::from_utf8_lossy(&plain.stdout).into_owned(),
        String::from_utf8_lossy(&live.stdout).into_owned(),
    );
    assert!(!plain_out.contains(['\r', '\x1b']), "{plain_out:?}");
    assert!(!live_out.contains(['\r', '\x1b']), "{live_out:?}");
    let plain_lines: Vec<&str> = plain_out.lines().collect();
    let live_lines: Vec<&str> = live_out.lines().collect();
    assert_eq!(
        plain_lines.len(),
        live_lines.len(),
        "{plain_out}\n---\n{live_out}"
    );
    for (i, (a, b)) in plain_lines.iter().zip(&live_lines).enumerate() {
        // The first line names the run id, the rest have timings.
        if i > 0 {
            assert_eq!(shape(a), shape(b), "line {i}");
        }
        if a.starts_with("tracking:") {
            assert_eq!(a, b, "the deterministic tracking line");
        }
    }
    let report = live_report(&stderr(&live));
    assert_eq!(report["messages_encoded"], 0, "no client, nothing encoded");
    assert!(report["samples"].as_u64().unwrap_or(0) > 0, "{report}");
}

/// On a terminal (a pseudo-terminal of `script`), a run shows the status line (cycles,
/// deadline misses, turnaround p99) while it runs and still ends with the summary table.
#[test]
fn a_terminal_shows_the_status_line() {
    let bin = env!("CARGO_BIN_EXE_rsm-hil");
    let config = hil_support::default_config();
    let command = format!(
        "{bin} run --config {} --mode lockstep --duration 3",
        config.display()
    );
    let mut child = Command::new("script")
        .args(["-q", "-e", "-c", &command, "/dev/null"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("script");
    let stdout = child.stdout.take().expect("stdout");
    let mut text = String::new();
    let mut reader = BufReader::new(stdout);
    let mut buf = Vec::new();
    while reader.read_until(b'\r', &mut buf).unwrap_or(0) > 0 {
        text.push_str(&String::from_utf8_lossy(&buf));
        buf.clear();
    }
    let status = child.wait().expect("script");
    assert!(status.success(), "{text}");
    assert!(
        text.contains("cycles,") && text.contains("deadline misses") && text.contains("p99"),
        "no status line:\n{text}"
    );
    assert!(text.contains("turnaround histogram"), "no summary:\n{text}");
}

/// `rsm-hil replay FILE --live` serves a recording as the run does: a client subscribed to
/// every channel gets messages on all six with the recording's schemas, each decoding with
/// mcap_ros2's decoder and byte-identical to the recorded message of the same `seq`.
#[test]
fn a_replay_serves_the_recording() {
    let dir = hil_support::scratch_dir("live-replay");
    let record = dir.join("run.mcap");
    let record_arg = record.to_str().expect("utf-8 path");
    let run = hil_support::run(&[
        "--mode",
        "lockstep",
        "--duration",
        "0.5",
        "--record",
        record_arg,
        "--json",
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    let capture = dir.join("capture.json");
    let port = free_port();
    let url = format!("ws://127.0.0.1:{port}");
    let (collector, collector_lines) =
        start_client(&["collect", &url, capture.to_str().expect("utf-8")]);
    let replay = Command::new(env!("CARGO_BIN_EXE_rsm-hil"))
        .args(["replay", record_arg, "--live", &format!("127.0.0.1:{port}")])
        .output()
        .expect("rsm-hil replay --live");
    assert!(replay.status.success(), "{}", stderr(&replay));
    client_json(collector, collector_lines, Duration::from_secs(60));
    let compare = client(&["compare", capture.to_str().expect("utf-8"), record_arg])
        .output()
        .expect("live_client.py compare");
    let report = python_json(&compare);
    let topics = report["topics"].as_object().expect("topics");
    assert_eq!(topics.len(), 6, "{report}");
    for topic in TOPICS {
        let t = &topics[topic];
        let n = |key: &str| t[key].as_u64().unwrap_or(u64::MAX);
        assert_eq!(t["schema_equal"], true, "{topic}: {t}");
        assert!(n("received") >= 100, "{topic}: {t}");
        assert_eq!(n("decoded"), n("received"), "{topic}: {t}");
        assert_eq!(n("identical"), n("received"), "{topic}: {t}");
    }
}

/// The shipped layout (`docs/foxglove-layout.json`) names what the streams carry: every plot
/// path is a field of a live channel's schema (the recording's) or of a user script's
/// output topic, every script reads live channels, and every panel carries its title for
/// Foxglove (`foxglovePanelTitle`) and for Lichtblick (`lichtblickPanelTitle`, which
/// Lichtblick 1.28 reads instead).
#[test]
fn the_shipped_layout_names_the_recorded_fields() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/foxglove-layout.json");
    let text = std::fs::read_to_string(&path).expect("layout");
    let layout: serde_json::Value = serde_json::from_str(&text).expect("layout JSON");
    let quoted = |line: &str| {
        line.split('"')
            .skip(1)
            .step_by(2)
            .map(str::to_owned)
            .collect::<Vec<_>>()
    };
    let mut script_outputs = Vec::new();
    for (id, node) in layout["userNodes"].as_object().expect("userNodes") {
        let source = node["sourceCode"].as_str().expect("sourceCode");
        for line in source.lines() {
            if line.starts_with("export const inputs") {
                for input in quoted(line) {
                    assert!(
                        TOPICS.contains(&input.as_str()),
                        "script {id} reads {input}"
                    );
                }
            } else if line.starts_with("export const output") {
                script_outputs.extend(quoted(line));
            }
        }
    }
    assert_eq!(script_outputs.len(), 2, "{script_outputs:?}");
    let fields = |topic: &str| -> Vec<String> {
        let stream = Stream::ALL
            .into_iter()
            .find(|&s| rsm_recordings::schema::topic(s) == topic)
            .unwrap_or_else(|| panic!("no stream for {topic}"));
        rsm_recordings::schema::stream_schema(stream)
            .schema_text
            .lines()
            .filter_map(|l| l.split_whitespace().nth(1).map(str::to_owned))
            .collect()
    };
    let mut checked = 0;
    for (id, panel) in layout["configById"].as_object().expect("configById") {
        let title = panel["foxglovePanelTitle"].as_str().unwrap_or("");
        assert!(!title.is_empty(), "{id} has a title");
        assert_eq!(panel["lichtblickPanelTitle"].as_str(), Some(title), "{id}");
        let mut paths: Vec<&str> = panel["paths"]
            .as_array()
            .expect("paths")
            .iter()
            .filter_map(|p| p["value"].as_str())
            .collect();
        paths.extend(panel["xAxisPath"]["value"].as_str());
        for p in paths {
            let (topic, field) = p.split_once('.').unwrap_or_else(|| panic!("{id}: {p}"));
            let field = field.split('[').next().unwrap_or(field);
            if script_outputs.iter().any(|o| o == topic) {
                continue;
            }
            assert!(TOPICS.contains(&topic), "{id}: {p} is not a live channel");
            assert!(
                fields(topic).iter().any(|f| f == field),
                "{id}: {p}: no field {field} in {topic}'s schema"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 13, "the plots read 13 recorded fields");
}

/// Starts a lockstep run of 1 s (4000 cycles) recorded in a scratch directory named `name`
/// with `--live` on a free port and `--live-wait`, every 10th sample sent: 400 per stream,
/// 2400 in all, fewer than the server's queue for a client holds, so none is dropped
/// however slowly the client reads. Returns the launcher and the live address.
fn spawn_waiting_run(name: &str) -> (Child, String) {
    let record = hil_support::scratch_dir(name).join("run.mcap");
    let address = format!("127.0.0.1:{}", free_port());
    let launcher = hil_support::spawn_run(&[
        "--mode",
        "lockstep",
        "--duration",
        "1",
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
        "--live",
        &address,
        "--live-wait",
        "--live-decimate",
        "10",
    ]);
    (launcher, address)
}

/// `run --live --live-wait` (the default on a terminal) starts the run only once a viewer
/// subscribes to every channel (or 30 s after its first subscription): the live process
/// listens, the controller and plant wait (seconds, not the launcher's 60 s ready limit),
/// and the run starts and completes once the client has subscribed to all six channels, in
/// two steps 2 s apart, and it receives every sample. So a user has the time to open
/// Foxglove, and a layout's scripts the time to subscribe.
#[test]
fn with_live_wait_the_run_starts_when_a_viewer_subscribes() {
    let (mut launcher, address) = spawn_waiting_run("live-wait");
    let live_started =
        hil_support::wait_for_child(launcher.id(), "live", Duration::from_secs(30)).is_some();
    std::thread::sleep(Duration::from_secs(2));
    let started_early: Vec<&str> = ["controller", "plant"]
        .into_iter()
        .filter(|p| {
            hil_support::wait_for_child(launcher.id(), p, Duration::from_millis(50)).is_some()
        })
        .collect();
    if !live_started || !started_early.is_empty() {
        // A launcher waiting for a viewer waits for ever: stop it before failing.
        hil_support::send_signal(launcher.id() as i32, libc::SIGINT);
        let _ = launcher.wait();
    }
    assert!(live_started, "the live process starts");
    assert!(
        started_early.is_empty(),
        "{started_early:?} started before a viewer subscribed"
    );
    // The client subscribes to one channel, and to the five others 2 s later (as the
    // shipped layout's user scripts do): the run waits for all six.
    let (reader, reader_lines) = start_client(&["read", &format!("ws://{address}"), "2"]);
    let run = launcher.wait_with_output().expect("rsm-hil run");
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(
        stderr(&run).contains("the run starts once a viewer subscribes"),
        "{}",
        stderr(&run)
    );
    let summary = hil_support::summary(&run);
    assert_eq!(summary["cycles"], 4000);
    let read = client_json(reader, reader_lines, Duration::from_secs(60));
    // Every sample sent of every stream from seq 0 on (every 10th of the 4000 cycles): the
    // viewer had subscribed to all six channels before the first sample.
    for topic in TOPICS {
        let t = &read["per_topic"][topic];
        assert_eq!(t["min_seq"], 0, "{topic}: {read}");
        assert_eq!(t["frames"], 400, "{topic}: {read}");
    }
}

/// The benchmark's lean reader (`live_client.py lean`: RFC 6455 by hand on a socket, the
/// reading client that costs the live host almost nothing) reads every message of a run:
/// with `--live-wait` the run starts once it has subscribed to all six channels, and it
/// counts all 400 samples sent of each stream (every 10th of 4000 cycles), seq 0 to 3990.
#[test]
fn the_lean_benchmark_client_reads_every_message() {
    let (launcher, address) = spawn_waiting_run("live-lean");
    let (reader, reader_lines) = start_client(&["lean", &format!("ws://{address}")]);
    let run = launcher.wait_with_output().expect("rsm-hil run");
    assert!(run.status.success(), "{}", stderr(&run));
    assert_eq!(hil_support::summary(&run)["cycles"], 4000);
    let read = client_json(reader, reader_lines, Duration::from_secs(60));
    assert_eq!(read["frames"], 2400, "{read}");
    for topic in TOPICS {
        let t = &read["per_topic"][topic];
        assert_eq!(t["frames"], 400, "{topic}: {read}");
        assert_eq!(t["min_seq"], 0, "{topic}: {read}");
        assert_eq!(t["max_seq"], 3990, "{topic}: {read}");
    }
}
