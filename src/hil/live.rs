//! The live view: every stream of a run (or of a recording) served over the Foxglove
//! WebSocket protocol with the `foxglove` crate, as the same channels as the recording:
//! topic `/<stream>`, schema `rsm_hil/msg/<Type>` (`ros2msg`), message encoding `cdr`,
//! channel metadata `type_name`, and the message bytes of
//! [`rsm_recordings::schema::encode_message`], the one encoding the recording writer uses.
//! So one Foxglove layout (`docs/foxglove-layout.json`) serves live runs and recordings.
//!
//! # The `live` process
//!
//! It subscribes to every stream as the recorder does (deep buffers, [`SubscriberRole::Recorder`];
//! it takes the spare subscriber slot of each service, `rsm_ipc::services::MAX_SUBSCRIBERS`),
//! so the real-time processes never wait for it: a publisher discards the oldest sample of a
//! full buffer. It runs with normal scheduling, on the recorder's CPUs
//! (`run.realtime.recorder_cpus`, or the placement's choice for the recorder) or, if plant or
//! controller have CPU lists, off theirs ([`crate::hil::setup::tool_cpus`]); the server's
//! threads inherit that affinity.
//!
//! # Bounded per client, nothing encoded without a client
//!
//! The foxglove server queues the messages of each client in a bounded queue of
//! [`LIVE_BACKLOG_MESSAGES`] messages and drops the *oldest* when it is full (its
//! `message_backlog_size`; a stalled client loses messages, it never blocks this loop or
//! grows its memory). A message is encoded only when its channel has a subscribed client
//! (`RawChannel::has_sinks`, which the server sets on a client's `subscribe`), so without
//! a client the process only drains its buffers.
//!
//! # Time
//!
//! The server has the `time` capability and broadcasts the log time of the samples it sends
//! (every [`TIME_BROADCAST_INTERVAL_NS`]): Foxglove and Lichtblick stamp each message with the
//! last server time, so a live plot's time axis is the samples' log time, as when the
//! recording is opened, even when the viewer falls behind (without it they stamp messages
//! with their arrival, and a lagging viewer shows a torque step seconds late).
//!
//! # Protocol
//!
//! The foxglove 0.30 server speaks the subprotocols `foxglove.sdk.v1` and
//! `foxglove.sdk.v1.1`; a client that offers neither (e.g. only the older
//! `foxglove.websocket.v1`) gets HTTP 400 `Missing expected sec-websocket-protocol header`.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use foxglove::{Context, FoxgloveError, PartialMetadata, RawChannel, Schema, WebSocketServer};
use rsm_ipc::{IpcNode, ServiceNames, Stream, SubscriberRole};
use rsm_recordings::Recording;
use rsm_recordings::schema::{
    MESSAGE_ENCODING, SCHEMA_ENCODING, TYPE_NAME_KEY, encode_message, stream_schema, topic,
};
use serde::{Deserialize, Serialize};

use crate::hil::setup::{IpcError, ProcessSetup, SetupError, from_ipc_errors};
use crate::hil::streams::{
    RunSample, SampleSink, Sequenced, StreamVisitor, Subscriptions, for_each_stream,
};

/// Default address of the live view.
pub const DEFAULT_LIVE_ADDRESS: &str = "127.0.0.1:8765";
/// Messages the server queues per client before it drops the oldest (its
/// `message_backlog_size`): 4096 messages are 0.17 s of a 4 kHz run's six streams, and at
/// most about 1 MB per client (a queued message is its frame of at most 197 bytes in its
/// own allocation).
pub const LIVE_BACKLOG_MESSAGES: usize = 4096;
/// Log time between two broadcasts of the server time (the `time` capability: the viewer's
/// clock), in ns: 100 per second. The viewer stamps each message with the last time it got,
/// so a plot's resolution is this interval. Time messages travel in a client's control
/// queue of [`LIVE_BACKLOG_MESSAGES`], which the server does not thin out: a client that
/// reads nothing for 41 s is disconnected.
pub const TIME_BROADCAST_INTERVAL_NS: u64 = 10_000_000;
/// Name of the live process (binary and iceoryx2 node).
pub const LIVE_NAME: &str = "live";
/// Prefix of the live process's report on stderr (the launcher owns its stdout).
pub const LIVE_REPORT_PREFIX: &str = "live: report ";

/// How long stopping waits for the server's connections to close.
const SHUTDOWN_WAIT: Duration = Duration::from_secs(1);
/// How long a replay keeps the server up after its last message, so the queues drain.
const REPLAY_LINGER: Duration = Duration::from_millis(500);
/// Once a viewer has subscribed, the pause before the samples start (its clock message
/// goes out first).
const VIEWER_SUBSCRIBE_PAUSE: Duration = Duration::from_millis(100);
/// How long after a viewer's first subscription the samples wait for the rest of the
/// channels to get a subscriber (a layout's scripts subscribe seconds after its plots: 17 s
/// in a headless software-rendered Lichtblick on this machine).
pub const VIEWER_SUBSCRIBE_GRACE: Duration = Duration::from_secs(30);

/// The Foxglove app's address that opens the live view at `address`.
pub fn app_url(address: SocketAddr) -> String {
    format!("https://app.foxglove.dev/?ds=foxglove-websocket&ds.url=ws://{address}")
}

/// Failure of the live view.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The process could not be set up.
    #[error(transparent)]
    Setup(#[from] SetupError),
    /// An iceoryx2 operation failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The WebSocket server could not be started or a channel could not be created.
    #[error("live view at {address}: {source}")]
    Server {
        /// The address.
        address: SocketAddr,
        /// The reason.
        #[source]
        source: FoxgloveError,
    },
    /// `--live-decimate 0`.
    #[error("--live-decimate must be at least 1")]
    Decimate,
}

from_ipc_errors!(LiveError);

/// What the live view did (printed on stderr at the end, after [`LIVE_REPORT_PREFIX`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LiveReport {
    /// Samples taken from the streams (or the recording).
    pub samples: u64,
    /// Messages encoded and handed to the server (only for channels a client subscribed to).
    pub messages_encoded: u64,
}

/// The six channels of the live view on one WebSocket server.
pub struct LiveServer {
    address: SocketAddr,
    /// The server's context; the channels belong to it.
    _context: Arc<Context>,
    server: Option<foxglove::WebSocketServerHandle>,
    channels: Vec<(Stream, Arc<RawChannel>)>,
    decimate: u64,
    buffer: Vec<u8>,
    report: LiveReport,
    /// The last server time broadcast (the `time` capability), in ns of log time.
    last_time_ns: Option<u64>,
}

impl LiveServer {
    /// Starts the server on `address` (port 0: a free port, see [`LiveServer::address`]) with
    /// a channel per stream; sends every `decimate`-th sample (by `seq`).
    pub fn start(address: SocketAddr, decimate: u64) -> Result<Self, LiveError> {
        if decimate == 0 {
            return Err(LiveError::Decimate);
        }
        let server_error = |source| LiveError::Server { address, source };
        let context = Context::new();
        let mut channels = Vec::with_capacity(Stream::ALL.len());
        for stream in Stream::ALL {
            let schema = stream_schema(stream);
            let channel = context
                .channel_builder(topic(stream))
                .message_encoding(MESSAGE_ENCODING)
                .schema(Schema::new(
                    schema.schema_name,
                    SCHEMA_ENCODING,
                    schema.schema_text.into_bytes(),
                ))
                .add_metadata(TYPE_NAME_KEY, schema.type_name)
                .build_raw()
                .map_err(server_error)?;
            channels.push((stream, channel));
        }
        let server = WebSocketServer::new()
            .context(&context)
            .name("rsm-hil")
            // The viewer's clock is the samples' log time, the recording's time axis (without
            // it, Foxglove and Lichtblick stamp each message with its arrival).
            .capabilities([foxglove::websocket::Capability::Time])
            .bind(address.ip().to_string(), address.port())
            .message_backlog_size(LIVE_BACKLOG_MESSAGES)
            .start_blocking()
            .map_err(server_error)?;
        let address = SocketAddr::new(address.ip(), server.port());
        Ok(Self {
            address,
            _context: context,
            server: Some(server),
            channels,
            decimate,
            buffer: Vec::with_capacity(256),
            report: LiveReport::default(),
            last_time_ns: None,
        })
    }

    /// The address the server listens on.
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// Connected clients.
    pub fn client_count(&self) -> usize {
        self.server.as_ref().map_or(0, |s| s.client_count())
    }

    /// Whether a client subscribes to at least one channel.
    pub fn has_subscribers(&self) -> bool {
        self.channels.iter().any(|(_, c)| c.has_sinks())
    }

    /// Channels with a subscribed client.
    pub fn subscribed_channels(&self) -> usize {
        self.channels.iter().filter(|(_, c)| c.has_sinks()).count()
    }

    /// Waits for a viewer before the samples start: until a client subscribes, then until
    /// every channel has a subscriber or [`VIEWER_SUBSCRIBE_GRACE`] has passed since the
    /// first subscription (a layout's user scripts subscribe to their inputs seconds after
    /// its plots do: the shipped layout reads all six channels), then
    /// [`VIEWER_SUBSCRIBE_PAUSE`]. The viewer's clock is set to `log_time_ns` (the log time
    /// of what follows, or earlier) before any sample is sent, so no message reaches it
    /// before its first time. Returns `false` if `stop` turned true first.
    pub fn wait_for_viewer(&mut self, log_time_ns: u64, stop: &dyn Fn() -> bool) -> bool {
        while !self.has_subscribers() {
            if stop() {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let first = Instant::now();
        while self.subscribed_channels() < self.channels.len()
            && first.elapsed() < VIEWER_SUBSCRIBE_GRACE
        {
            if stop() {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.broadcast_time(log_time_ns);
        std::thread::sleep(VIEWER_SUBSCRIBE_PAUSE);
        true
    }

    /// Sets the viewers' clock to `log_time_ns` (the `time` capability).
    fn broadcast_time(&mut self, log_time_ns: u64) {
        if let Some(server) = &self.server {
            server.broadcast_time(log_time_ns);
        }
        self.last_time_ns = Some(log_time_ns);
    }

    /// Sends `sample` with `log_time_ns` to the clients subscribed to its channel (nothing
    /// is encoded without one, or for a sample the decimation skips).
    pub fn send<T: RunSample>(&mut self, sample: &T, log_time_ns: u64) {
        self.report.samples += 1;
        if !Sequenced::seq(sample).is_multiple_of(self.decimate) {
            return;
        }
        let Some((_, channel)) = self.channels.iter().find(|(s, _)| *s == T::STREAM) else {
            return;
        };
        if !channel.has_sinks() {
            return;
        }
        if self
            .last_time_ns
            .is_none_or(|t| log_time_ns >= t.saturating_add(TIME_BROADCAST_INTERVAL_NS))
        {
            if let Some(server) = &self.server {
                server.broadcast_time(log_time_ns);
            }
            self.last_time_ns = Some(log_time_ns);
        }
        self.buffer.clear();
        encode_message(sample, &mut self.buffer);
        channel.log_with_meta(
            &self.buffer,
            PartialMetadata {
                log_time: Some(log_time_ns),
            },
        );
        self.report.messages_encoded += 1;
    }

    /// What was sent so far.
    pub fn report(&self) -> LiveReport {
        self.report
    }

    /// Stops the server (clients are disconnected) and returns the report.
    pub fn stop(mut self) -> LiveReport {
        if let Some(server) = self.server.take() {
            // The server closes every connection; a stalled client could hold its task up,
            // so the wait is bounded (the process ends anyway).
            let shutdown = server.stop();
            let (done_tx, done_rx) = std::sync::mpsc::channel();
            std::thread::spawn(move || {
                shutdown.wait_blocking();
                let _ = done_tx.send(());
            });
            let _ = done_rx.recv_timeout(SHUTDOWN_WAIT);
        }
        self.report
    }
}

/// The live view takes the samples of a run as [`LiveServer::send`] does.
impl SampleSink for LiveServer {
    fn on<T: RunSample>(&mut self, sample: &T, log_time_ns: u64) {
        self.send(sample, log_time_ns);
    }
}

/// Runs the live process of `setup`: subscribes, pins itself ([`crate::hil::setup::tool_cpus`]), starts the
/// server on `address`, calls `on_listening` with the address it listens on, with
/// `wait_for_viewer` waits until a client subscribes to a channel (or a stop signal comes),
/// calls `on_ready`, and serves until SIGINT/SIGTERM or until every publisher is gone.
pub fn run_live(
    setup: &ProcessSetup,
    address: SocketAddr,
    decimate: u64,
    wait_for_viewer: bool,
    on_listening: impl FnOnce(SocketAddr),
    on_ready: impl FnOnce(),
) -> Result<LiveReport, LiveError> {
    let node = IpcNode::new(LIVE_NAME, ServiceNames::new(setup.run_id.clone()))?;
    let inputs = Subscriptions::new(&node, SubscriberRole::Recorder, &Stream::ALL)?;
    // Normal scheduling, no locked memory; the affinity before the server's threads exist,
    // so they inherit it.
    let options = rsm_ipc::realtime::RealtimeOptions {
        cpus: crate::hil::setup::tool_cpus(&setup.config.run.realtime),
        ..Default::default()
    };
    let warnings = rsm_ipc::realtime::apply(&options).map_err(|source| SetupError::Realtime {
        config: setup.config.file().to_path_buf(),
        source,
    })?;
    for w in &warnings {
        eprintln!("{LIVE_NAME}: warning: {w}");
    }
    let mut live = LiveServer::start(address, decimate)?;
    on_listening(live.address());
    // The samples' log time is their drain instant: the clock now precedes all of them.
    if wait_for_viewer
        && !live.wait_for_viewer(rsm_ipc::monotonic_now_ns(), &|| {
            node.termination_requested()
        })
    {
        return Ok(live.stop());
    }
    on_ready();

    inputs.drain_until_done(&node, &mut live, |_| {})?;
    Ok(live.stop())
}

/// One message of a recording on its way to the live view.
struct Pending<'a> {
    log_time_ns: u64,
    send: Box<dyn FnOnce(&mut LiveServer) + 'a>,
}

/// The messages of `T`'s stream, in file order, each as a sending step.
fn stream_steps<'a, T: RunSample>(
    recording: &'a Recording,
) -> Box<dyn Iterator<Item = Pending<'a>> + 'a> {
    Box::new(recording.recorded::<T>().map(|r| Pending {
        log_time_ns: r.log_time_ns,
        send: Box::new(move |live: &mut LiveServer| live.send(&r.sample, r.log_time_ns)),
    }))
}

/// The sending steps of every stream of a recording, one iterator per stream.
struct StreamSteps<'a> {
    recording: &'a Recording,
    streams: Vec<Steps<'a>>,
}

impl StreamVisitor for StreamSteps<'_> {
    type Error = std::convert::Infallible;
    fn visit<T: RunSample>(&mut self) -> Result<(), Self::Error> {
        self.streams
            .push(stream_steps::<T>(self.recording).peekable());
        Ok(())
    }
}

/// The sending steps of one stream, with a look at the next.
type Steps<'a> = std::iter::Peekable<Box<dyn Iterator<Item = Pending<'a>> + 'a>>;

/// Messages of a recording, all streams merged in log-time order.
fn merged_messages(recording: &Recording) -> impl Iterator<Item = Pending<'_>> {
    let mut steps = StreamSteps {
        recording,
        streams: Vec::with_capacity(Stream::ALL.len()),
    };
    let Ok(()) = for_each_stream(&mut steps);
    let mut streams = steps.streams;
    std::iter::from_fn(move || {
        let next = streams
            .iter_mut()
            .enumerate()
            .filter_map(|(i, s)| s.peek().map(|p| (p.log_time_ns, i)))
            .min()?;
        streams.get_mut(next.1).and_then(Iterator::next)
    })
}

/// Messages in a recording (all streams).
pub fn message_count(recording: &Recording) -> u64 {
    Stream::ALL.iter().map(|&s| recording.count(s) as u64).sum()
}

/// Serves `recording` on `live` at `speed` times its log times (messages in log-time order,
/// each with its recorded log time). With `wait_for_client` it starts once a client
/// subscribes to a channel, or stops at once when `stop` turns true. `on_progress` gets the
/// messages sent so far (every 100 ms).
pub fn serve_recording(
    live: &mut LiveServer,
    recording: &Recording,
    speed: f64,
    wait_for_client: bool,
    stop: &dyn Fn() -> bool,
    on_progress: &mut dyn FnMut(u64),
) {
    let first_log_time_ns = merged_messages(recording)
        .next()
        .map_or(0, |m| m.log_time_ns);
    if wait_for_client && !live.wait_for_viewer(first_log_time_ns, stop) {
        return;
    }
    let speed = if speed.is_finite() && speed > 0.0 {
        speed
    } else {
        1.0
    };
    let start = Instant::now();
    let mut first_log_time = None;
    let mut sent = 0;
    let mut last_progress = Instant::now();
    for message in merged_messages(recording) {
        let t0 = *first_log_time.get_or_insert(message.log_time_ns);
        let due =
            Duration::from_secs_f64(message.log_time_ns.saturating_sub(t0) as f64 / 1e9 / speed);
        if let Some(ahead) = due.checked_sub(start.elapsed())
            && ahead > Duration::from_millis(1)
        {
            std::thread::sleep(ahead);
        }
        if stop() {
            break;
        }
        (message.send)(live);
        sent += 1;
        if last_progress.elapsed() > Duration::from_millis(100) {
            on_progress(sent);
            last_progress = Instant::now();
        }
    }
    on_progress(sent);
    std::thread::sleep(REPLAY_LINGER);
}
