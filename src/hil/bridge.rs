//! The `bridge` process: the plant side of the set when the plant is an I/O board (or an
//! `rsm-hil io-endpoint`) on the other end of a UDP link (wire protocol v1,
//! `docs/wire-protocol.md`). It stands where the `plant` process stands: it publishes
//! `Setpoint`, `Measurement` (and `PlantTruth` when the board sends it) and `CycleTiming` on
//! the same services and forwards each `Actuation` to the board.
//!
//! # The board is the clock
//!
//! The bridge runs the one plant-side cycle ([`crate::hil::cycle::run_cycle`]) with the board
//! as its plant side (`BoardSide`) and the external pacing ([`Pacing::External`]; lockstep:
//! [`Pacing::Lockstep`]). Cycle k starts when MEAS k arrives: the bridge publishes the scenario's setpoint k (the
//! setpoints come from the scenario beside the plant side, as in the emulator), the truth (if
//! any) and the measurement, waits for actuation k and sends it as ACT k. Cycle k closes when
//! MEAS k+1 arrives, because that frame carries the board's report on ACT k: whether it
//! reached the board before its update instant (`applied_period == k`), when the board
//! received it, and whether the board held or zeroed the period, tripped or went to its
//! safe state. A deadline therefore means: ACT k reached the board before its update
//! instant.
//!
//! # Timing
//!
//! Four timestamps, two per clock ([`rsm_wire::Timestamps`]): the board's MEAS send and ACT
//! receive instants and the host's MEAS receive and ACT send instants. The turnaround is the
//! board's span (ACT rx - MEAS tx, one clock, exact); the host's residence (ACT tx - MEAS rx)
//! splits into transport in, EKF, feedback and transport out as in the emulator run; the
//! rest is the wire, split evenly between in and out (clocks are not synchronised). The
//! `CycleTiming` of a bridge run holds: `t_sample_ns` = host MEAS receive instant,
//! `t_act_rx_ns` = host ACT send instant, `turnaround_ns` = the board's span (the host's
//! residence when the board did not receive the ACT).
//!
//! # Faults
//!
//! Frames lost (gaps), duplicated, reordered, with a bad CRC, malformed or from another
//! session are counted and dropped ([`rsm_wire::RxTracker`]); they are never applied. When
//! the board is silent for `silence_periods` periods (realtime; 5 s in lockstep) or its port
//! is closed, the bridge stops with an error naming the endpoint. When the controller dies,
//! the bridge tells the board (BYE), which enters its safe state at once. A board's STATUS
//! or MEAS that reports its safe state stops the bridge with exit code 3.

use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::Duration;

use rsm_config::RunMode;
use rsm_ipc::{Actuation, CycleTiming, LatencyHistogram, Setpoint, cycle_flags, monotonic_now_ns};
use rsm_wire::{
    Act, Bye, Frame, Header, Hello, Meas, NO_PERIOD, Payload, Received as WireReceived, RxTracker,
    Timestamps, VERSION, board_status, bye_reason, capabilities, hello_options,
};
use serde::{Deserialize, Serialize};

use crate::hil::cycle::{Begin, Pacing, PlantSide, Sample, Verdict, run_cycle};
use crate::hil::endpoint::{is_timeout, measurement_from_wire, truth_from_wire};
use crate::hil::launcher::BRIDGE_NAME;
use crate::hil::monitor::Received;
use crate::hil::plant::{
    CONNECT_TIMEOUT, IpcLink, LOCKSTEP_ANSWER_TIMEOUT, PlantLink, PlantOptions, PlantProcessError,
    PlantReport, SafeStateReason,
};
use crate::hil::recorder::PercentilesUs;
use crate::hil::setup::{ProcessSetup, Role, report_warnings};
use crate::simulation::cycle_count;

/// How often the HELLO is repeated until the board answers.
const HELLO_REPEAT: Duration = Duration::from_millis(100);
/// Part of the period the bridge keeps after its wait for the actuation (realtime), for
/// sending ACT k and receiving MEAS k+1.
const SEND_MARGIN_NS: u64 = 20_000;
/// Slice of a blocking wait between liveness and signal checks.
const SLICE_NS: u64 = 1_000_000;
/// Detail of a BYE `ERROR` sent because the controller is gone.
pub const BYE_DETAIL_CONTROLLER_GONE: u32 = 1;
/// Detail of a BYE `ERROR` sent because a second `Actuation` publisher is on the run.
pub const BYE_DETAIL_FOREIGN_PUBLISHER: u32 = 2;

/// Options of the bridge process beyond the configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeOptions {
    /// The board's address `HOST:PORT`.
    pub endpoint: String,
    /// The plant-side options (cycles, subscribers to wait for, the controller's pid).
    pub plant: PlantOptions,
    /// Periods of silence after which the board is given up (realtime).
    pub silence_periods: u64,
    /// The board's watchdog, in periods without a valid host frame.
    pub watchdog_periods: u32,
}

/// The wire's share of a bridge run (part of the bridge's report).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct WireReport {
    /// The board's address.
    pub endpoint: Option<SocketAddr>,
    /// The session id the board chose.
    pub session_id: u64,
    /// MEAS frames received and applied.
    pub meas_received: u64,
    /// MEAS frames lost (sequence gaps not filled later).
    pub frames_lost: u64,
    /// Frames received twice.
    pub frames_duplicated: u64,
    /// Frames that arrived after a later one (too late to apply).
    pub frames_reordered: u64,
    /// Datagrams with a bad CRC-32.
    pub frames_bad_crc: u64,
    /// Datagrams that are not valid frames otherwise (magic, length, kind, fields).
    pub frames_malformed: u64,
    /// Frames of another session (or stale periods).
    pub frames_wrong_session: u64,
    /// ACTs sent.
    pub acts_sent: u64,
    /// Cycles whose actuation did not reach the bridge in time (no ACT sent).
    pub acts_not_sent: u64,
    /// ACTs the board received after their update instant (the board's count).
    pub acts_late: u64,
    /// Periods the board ran without their ACT (the board's count).
    pub acts_missing: u64,
    /// Periods the board held the last actuation.
    pub periods_held: u64,
    /// Periods the board applied the zero vector.
    pub periods_zeroed: u64,
    /// Wire time board -> host, estimated as half of the wire's round trip.
    pub wire_in_us: PercentilesUs,
    /// Wire time host -> board, estimated as half of the wire's round trip.
    pub wire_out_us: PercentilesUs,
    /// Turnaround through the wire (the board's span from MEAS send to ACT receive).
    pub turnaround_us: PercentilesUs,
}

/// Failure of the bridge.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The plant side (iceoryx2, configuration) failed.
    #[error(transparent)]
    Plant(#[from] PlantProcessError),
    /// The endpoint address does not resolve.
    #[error("--endpoint {endpoint}: {reason}")]
    Endpoint {
        /// The address as given.
        endpoint: String,
        /// Why.
        reason: String,
    },
    /// The socket failed.
    #[error("UDP socket to the board at {endpoint}: {source}")]
    Socket {
        /// The board's address.
        endpoint: SocketAddr,
        /// The reason.
        #[source]
        source: std::io::Error,
    },
    /// The board speaks another protocol version.
    #[error(
        "the board at {endpoint} speaks wire protocol version {board}, this bridge speaks \
         version {bridge}"
    )]
    Version {
        /// The board's address.
        endpoint: SocketAddr,
        /// The board's version.
        board: u16,
        /// This bridge's version.
        bridge: u16,
    },
    /// The board refused the HELLO.
    #[error("the board at {endpoint} refused the HELLO (reason {reason}, detail {detail})")]
    Refused {
        /// The board's address.
        endpoint: SocketAddr,
        /// The BYE reason code.
        reason: u32,
        /// Its detail.
        detail: u32,
    },
    /// The board did not answer the HELLO.
    #[error("no answer from the board at {endpoint} within {timeout_s} s")]
    NoAnswer {
        /// The board's address.
        endpoint: SocketAddr,
        /// The timeout in s.
        timeout_s: u64,
    },
    /// The board fell silent.
    #[error(
        "the board at {endpoint} fell silent: no frame for {silent_ms:.1} ms after cycle \
         {last_seq} ({reason})"
    )]
    Silent {
        /// The board's address.
        endpoint: SocketAddr,
        /// The last cycle a MEAS came for.
        last_seq: i64,
        /// How long it has been silent in ms.
        silent_ms: f64,
        /// What was seen.
        reason: &'static str,
    },
    /// The board ended the session.
    #[error("the board at {endpoint} ended the session (BYE reason {reason}, detail {detail})")]
    BoardBye {
        /// The board's address.
        endpoint: SocketAddr,
        /// The BYE reason code.
        reason: u32,
        /// Its detail.
        detail: u32,
    },
    /// The board entered its safe state.
    #[error(
        "the board at {endpoint} entered its safe state (zero vector, load machine torque off) \
         after cycle {seq}: {why}; the run is stopped"
    )]
    SafeState {
        /// The board's address.
        endpoint: SocketAddr,
        /// The last cycle before it.
        seq: i64,
        /// Why, as the board or the bridge saw it.
        why: String,
    },
}

impl BridgeError {
    /// The process exit code: 2 for bad input (configuration, address, protocol version),
    /// 3 for the board's safe state, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            BridgeError::Plant(PlantProcessError::Setup(_) | PlantProcessError::Plant(_))
            | BridgeError::Endpoint { .. }
            | BridgeError::Version { .. }
            | BridgeError::Refused { .. } => 2,
            BridgeError::SafeState { .. } => crate::hil::launcher::SAFE_STATE_EXIT_CODE,
            _ => 1,
        }
    }
}

/// A cycle waiting for the board's report (MEAS k+1).
#[derive(Debug, Clone, Copy)]
struct OpenCycle {
    seq: u64,
    meas_rx_ns: u64,
    meas_tx_board_ns: u64,
    sent: Option<(Actuation, u64)>,
}

/// The board side of the bridge: the socket, the receive tracker and the counters.
struct Board {
    socket: UdpSocket,
    endpoint: SocketAddr,
    session_id: u64,
    tracker: RxTracker,
    rx: [u8; rsm_wire::MAX_DATAGRAM_LEN],
    tx: [u8; rsm_wire::MAX_DATAGRAM_LEN],
    report: WireReport,
    wire_in: LatencyHistogram,
    wire_out: LatencyHistogram,
    turnaround: LatencyHistogram,
}

/// What one receive gave.
// The MEAS stays inline: boxing it would allocate on the real-time path.
#[allow(clippy::large_enum_variant)]
enum BoardRx {
    /// A fresh MEAS (to apply).
    Meas(Header, Meas),
    /// The board reported its safe state (STATUS).
    SafeState(u32),
    /// The board said BYE.
    Bye(Bye),
    /// Nothing new before the deadline (or a dropped frame: call again).
    Nothing,
    /// The board's port is closed (ICMP port unreachable).
    Refused,
}

impl Board {
    fn socket_error(&self, source: std::io::Error) -> BridgeError {
        BridgeError::Socket {
            endpoint: self.endpoint,
            source,
        }
    }

    fn send(&mut self, frame: &Frame) -> Result<bool, BridgeError> {
        let n = frame.encode(&mut self.tx).map_err(|e| {
            BridgeError::Plant(PlantProcessError::Link(format!("cannot encode: {e}")))
        })?;
        match self.socket.send(&self.tx[..n]) {
            Ok(_) => Ok(true),
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => Ok(false),
            Err(e) => Err(self.socket_error(e)),
        }
    }

    /// Receives one datagram until `deadline_ns` and classifies it.
    fn receive(&mut self, deadline_ns: u64) -> Result<BoardRx, BridgeError> {
        let now = monotonic_now_ns();
        if now >= deadline_ns {
            return Ok(BoardRx::Nothing);
        }
        let wait = Duration::from_nanos((deadline_ns - now).max(1_000));
        self.socket
            .set_read_timeout(Some(wait))
            .map_err(|e| self.socket_error(e))?;
        let n = match self.socket.recv(&mut self.rx) {
            Ok(n) => n,
            Err(e) if is_timeout(&e) || e.kind() == std::io::ErrorKind::Interrupted => {
                return Ok(BoardRx::Nothing);
            }
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {
                return Ok(BoardRx::Refused);
            }
            Err(e) => return Err(self.socket_error(e)),
        };
        Ok(match self.tracker.receive(&self.rx[..n]) {
            WireReceived::Fresh {
                frame:
                    Frame {
                        header,
                        payload: Payload::Meas(meas),
                    },
                ..
            } => BoardRx::Meas(header, meas),
            WireReceived::Control(Frame {
                payload: Payload::Status(status),
                ..
            }) if status.board_status & board_status::WATCHDOG_SAFE_STATE != 0 => {
                BoardRx::SafeState(status.reason)
            }
            WireReceived::Control(Frame {
                payload: Payload::Bye(bye),
                ..
            }) => BoardRx::Bye(bye),
            _ => BoardRx::Nothing,
        })
    }

    /// The counters of the tracker into the report.
    fn finish(&mut self) -> WireReport {
        let c = self.tracker.counters();
        let r = &mut self.report;
        r.meas_received = c.accepted;
        // The same formulas as each cycle's `CycleTiming` (`close_cycle`).
        r.frames_lost = c.gap_lost.saturating_sub(c.late);
        r.frames_duplicated = c.duplicates;
        r.frames_reordered = c.late;
        r.frames_bad_crc = c.decode.bad_crc;
        r.frames_malformed = c.decode.total() - c.decode.bad_crc;
        r.frames_wrong_session = c.wrong_session + c.stale;
        r.wire_in_us = self.wire_in.summary().into();
        r.wire_out_us = self.wire_out.summary().into();
        r.turnaround_us = self.turnaround.summary().into();
        r.endpoint = Some(self.endpoint);
        *r
    }
}

/// Resolves `HOST:PORT`.
fn resolve(endpoint: &str) -> Result<SocketAddr, BridgeError> {
    let error = |reason: String| BridgeError::Endpoint {
        endpoint: endpoint.to_owned(),
        reason,
    };
    endpoint
        .to_socket_addrs()
        .map_err(|e| error(format!("not a HOST:PORT address ({e})")))?
        .next()
        .ok_or_else(|| error("resolves to no address".to_owned()))
}

/// Says HELLO until the board answers; returns its session id and capabilities.
fn handshake(
    board: &mut Board,
    setup: &ProcessSetup,
    options: &BridgeOptions,
    link: &IpcLink,
) -> Result<(u64, u64), BridgeError> {
    let run = &setup.config.run;
    let nonce = monotonic_now_ns().max(1);
    let lockstep = run.mode == RunMode::Lockstep;
    let hello = Frame {
        header: Header {
            session_id: nonce,
            period: NO_PERIOD,
            send_ns: 0,
        },
        payload: Payload::Hello(Hello {
            period_ns: setup.period_ns(),
            max_consecutive_misses: u32::try_from(run.max_consecutive_misses).unwrap_or(u32::MAX),
            watchdog_periods: options.watchdog_periods,
            miss_policy: match run.miss_policy {
                rsm_config::MissPolicy::Hold => rsm_wire::MissPolicy::Hold,
                rsm_config::MissPolicy::Zero => rsm_wire::MissPolicy::Zero,
            },
            options: hello_options::WANT_TRUTH | if lockstep { hello_options::LOCKSTEP } else { 0 },
        }),
    };
    let start = std::time::Instant::now();
    loop {
        if start.elapsed() > CONNECT_TIMEOUT || link.termination_requested() {
            return Err(BridgeError::NoAnswer {
                endpoint: board.endpoint,
                timeout_s: CONNECT_TIMEOUT.as_secs(),
            });
        }
        let mut frame = hello;
        frame.header.send_ns = monotonic_now_ns();
        board.send(&frame)?;
        let until = monotonic_now_ns().saturating_add(HELLO_REPEAT.as_nanos() as u64);
        while monotonic_now_ns() < until {
            board
                .socket
                .set_read_timeout(Some(HELLO_REPEAT))
                .map_err(|e| board.socket_error(e))?;
            let n = match board.socket.recv(&mut board.rx) {
                Ok(n) => n,
                Err(e)
                    if is_timeout(&e)
                        || matches!(
                            e.kind(),
                            std::io::ErrorKind::ConnectionRefused | std::io::ErrorKind::Interrupted
                        ) =>
                {
                    // Nobody there yet (refused) or no answer: say HELLO again.
                    break;
                }
                Err(e) => return Err(board.socket_error(e)),
            };
            match rsm_wire::decode(&board.rx[..n]) {
                Ok(Frame {
                    header,
                    payload: Payload::HelloAck(ack),
                }) if ack.host_nonce == nonce => {
                    if lockstep && ack.options & hello_options::LOCKSTEP == 0 {
                        return Err(BridgeError::Refused {
                            endpoint: board.endpoint,
                            reason: bye_reason::HELLO_REJECTED,
                            detail: 0,
                        });
                    }
                    return Ok((header.session_id, ack.capabilities));
                }
                Ok(Frame {
                    payload: Payload::Bye(bye),
                    ..
                }) => {
                    return Err(if bye.reason == bye_reason::VERSION_UNSUPPORTED {
                        BridgeError::Version {
                            endpoint: board.endpoint,
                            board: u16::try_from(bye.detail).unwrap_or(u16::MAX),
                            bridge: VERSION,
                        }
                    } else {
                        BridgeError::Refused {
                            endpoint: board.endpoint,
                            reason: bye.reason,
                            detail: bye.detail,
                        }
                    });
                }
                Err(rsm_wire::WireError::Version { got, supported }) => {
                    return Err(BridgeError::Version {
                        endpoint: board.endpoint,
                        board: got,
                        bridge: supported,
                    });
                }
                _ => {}
            }
        }
    }
}

/// Runs the bridge of `setup` to the board at `options.endpoint`; `on_ready` is called once
/// the ports exist.
pub fn run_bridge(
    setup: &ProcessSetup,
    options: &BridgeOptions,
    on_ready: impl FnOnce(),
) -> Result<PlantReport, BridgeError> {
    let endpoint = resolve(&options.endpoint)?;
    let bind: SocketAddr = if endpoint.is_ipv4() {
        "0.0.0.0:0"
    } else {
        "[::]:0"
    }
    .parse()
    .map_err(|e| BridgeError::Endpoint {
        endpoint: options.endpoint.clone(),
        reason: format!("{e}"),
    })?;
    let socket_error = |source| BridgeError::Socket { endpoint, source };
    let socket = UdpSocket::bind(bind).map_err(socket_error)?;
    socket.connect(endpoint).map_err(socket_error)?;
    // The start-up handshake does not wait for a truth subscriber: a board has no truth.
    let mut link = IpcLink::for_node(setup, &options.plant, BRIDGE_NAME, false)?;
    let warnings = setup
        .apply_realtime(Role::Plant)
        .map_err(PlantProcessError::from)?;
    report_warnings(Role::Plant, &warnings);
    on_ready();
    link.connect()?;
    let mut board = Board {
        socket,
        endpoint,
        session_id: 0,
        tracker: RxTracker::host(0, 0),
        rx: [0; rsm_wire::MAX_DATAGRAM_LEN],
        tx: [0; rsm_wire::MAX_DATAGRAM_LEN],
        report: WireReport::default(),
        wire_in: LatencyHistogram::new(),
        wire_out: LatencyHistogram::new(),
        turnaround: LatencyHistogram::new(),
    };
    let (session_id, caps) = handshake(&mut board, setup, options, &link)?;
    board.session_id = session_id;
    board.report.session_id = session_id;
    board.tracker = RxTracker::host(session_id, 0);
    eprintln!(
        "bridge: session {session_id:#018x} with the board at {endpoint}{}",
        if caps & capabilities::HAS_TRUTH != 0 {
            " (emulated: it sends its truth)"
        } else {
            ""
        }
    );
    let run = &setup.config.run;
    let period_ns = setup.period_ns();
    let mut pacing = Pacing::external(run.mode, period_ns);
    let cycles = options
        .plant
        .cycles
        .unwrap_or(cycle_count(&setup.scenario, run.period_s()) as u64);
    let silence_ns = if pacing.is_lockstep() {
        LOCKSTEP_ANSWER_TIMEOUT.as_nanos() as u64
    } else {
        period_ns.saturating_mul(options.silence_periods.max(1))
    };
    let mut side = BoardSide {
        board,
        period_s: run.period_s(),
        budget_ns: pacing.budget_ns(run),
        speed_ref_rad_s: setup.scenario.speed_ref_rad_s,
        silence_ns,
        last_rx_ns: monotonic_now_ns(),
        current: None,
        open: None,
        controller_gone_told: false,
        deadline_misses: 0,
        fallback_periods: 0,
    };
    let result = run_cycle(&setup.scenario, &mut side, &mut link, &mut pacing, cycles);
    let board = &mut side.board;
    // Tell the board the session is over (best effort: it may be gone).
    let reason = match &result {
        Ok(_) => bye_reason::END_OF_RUN,
        Err(_) => bye_reason::ERROR,
    };
    let bye = Frame {
        header: Header {
            session_id,
            period: NO_PERIOD,
            send_ns: monotonic_now_ns(),
        },
        payload: Payload::Bye(Bye { reason, detail: 0 }),
    };
    let _ = board.send(&bye);
    result.map(|mut report| {
        report.wire = Some(board.finish());
        report
    })
}

/// The board as the plant side of the one plant-side cycle ([`crate::hil::cycle`]): its
/// MEAS frames start the cycles, its reports in MEAS k+1 close cycle k, and actuation k goes
/// to it as ACT k.
struct BoardSide {
    board: Board,
    period_s: f64,
    /// The deadline budget in ns (`u64::MAX` in lockstep).
    budget_ns: u64,
    /// The scenario's speed reference (for a sample without a setpoint).
    speed_ref_rad_s: f64,
    /// Silence after which the board is given up, in ns.
    silence_ns: u64,
    /// When the last MEAS arrived.
    last_rx_ns: u64,
    /// The latest MEAS: sample k and the board's report on ACT k-1.
    current: Option<(Header, Meas)>,
    /// The cycle waiting for the board's report.
    open: Option<OpenCycle>,
    /// Whether the board was told that the controller is gone.
    controller_gone_told: bool,
    deadline_misses: u64,
    fallback_periods: u64,
}

impl BoardSide {
    fn last_seq(&self) -> i64 {
        self.open.map_or(-1, |o| o.seq as i64)
    }

    fn silent(&self, reason: &'static str) -> BridgeError {
        BridgeError::Silent {
            endpoint: self.board.endpoint,
            last_seq: self.last_seq(),
            silent_ms: monotonic_now_ns().saturating_sub(self.last_rx_ns) as f64 / 1e6,
            reason,
        }
    }

    /// Tells the board once that the controller is gone, if it is.
    fn watch_controller(&mut self, link: &impl PlantLink) -> Result<(), BridgeError> {
        if !self.controller_gone_told && link.peer_gone() {
            self.controller_gone_told = tell_controller_gone(&mut self.board)?;
        }
        Ok(())
    }
}

impl PlantSide for BoardSide {
    type Error = BridgeError;

    fn period_s(&self) -> f64 {
        self.period_s
    }

    fn begin<L: PlantLink>(&mut self, _k: u64, link: &mut L) -> Result<Begin, BridgeError> {
        loop {
            if link.termination_requested() {
                return Ok(Begin::Interrupted);
            }
            let silence_at = self.last_rx_ns.saturating_add(self.silence_ns);
            let slice_end = monotonic_now_ns().saturating_add(SLICE_NS).min(silence_at);
            match self.board.receive(slice_end)? {
                BoardRx::Meas(header, meas) => {
                    let t_rx_ns = monotonic_now_ns();
                    self.last_rx_ns = t_rx_ns;
                    let k = header.period;
                    if self.open.is_none()
                        && meas.board_status & board_status::WATCHDOG_SAFE_STATE != 0
                    {
                        return Err(BridgeError::SafeState {
                            endpoint: self.board.endpoint,
                            seq: k as i64 - 1,
                            why: safe_state_reason(0, self.controller_gone_told).to_owned(),
                        });
                    }
                    self.current = Some((header, meas));
                    return Ok(Begin::Sample(Sample {
                        seq: k,
                        measurement: measurement_from_wire(k, &meas),
                        // The truth goes out only with a MEAS that carries one (an emulated
                        // board's).
                        truth: meas.truth.map(|t| truth_from_wire(k, &t)),
                        arrived_ns: Some(t_rx_ns),
                    }));
                }
                BoardRx::Nothing => {
                    if monotonic_now_ns() >= silence_at {
                        return Err(self.silent("no MEAS"));
                    }
                    self.watch_controller(link)?;
                }
                BoardRx::Refused => return Err(self.silent("its port is closed")),
                BoardRx::SafeState(reason) => {
                    return Err(BridgeError::SafeState {
                        endpoint: self.board.endpoint,
                        seq: self.last_seq(),
                        why: safe_state_reason(reason, self.controller_gone_told).to_owned(),
                    });
                }
                // A board that runs a fixed number of periods ends the session itself.
                BoardRx::Bye(bye) if bye.reason == bye_reason::END_OF_RUN => {
                    return Ok(Begin::End);
                }
                BoardRx::Bye(bye) => {
                    return Err(BridgeError::BoardBye {
                        endpoint: self.board.endpoint,
                        reason: bye.reason,
                        detail: bye.detail,
                    });
                }
            }
        }
    }

    fn close(&mut self, seq: u64, _controller_gone: bool) -> (CycleTiming, Verdict) {
        let (Some(open), Some((_, next))) = (self.open.take(), self.current) else {
            // Unreachable: a cycle is closed only after its commit and the next MEAS.
            return (
                CycleTiming {
                    seq,
                    ..CycleTiming::default()
                },
                Verdict::Go,
            );
        };
        let timing = close_cycle(&mut self.board, &open, &next, self.budget_ns);
        if timing.flags & cycle_flags::DEADLINE_MISSED != 0 {
            self.deadline_misses += 1;
        }
        if timing.flags & cycle_flags::HELD != 0 {
            self.fallback_periods += 1;
        }
        let verdict = if next.board_status & board_status::WATCHDOG_SAFE_STATE != 0 {
            Verdict::SafeState(SafeStateReason::Board(safe_state_reason(
                0,
                self.controller_gone_told,
            )))
        } else {
            Verdict::Go
        };
        (timing, verdict)
    }

    fn answer_reserve_ns(&self) -> u64 {
        SEND_MARGIN_NS
    }

    /// The board runs the period on its own.
    fn advance(&mut self, _setpoint: Option<&Setpoint>) {}

    fn commit<L: PlantLink>(
        &mut self,
        seq: u64,
        t_sample_ns: u64,
        setpoint: Option<&Setpoint>,
        received: Option<Received>,
        link: &mut L,
    ) -> Result<(), BridgeError> {
        let meas_tx_board_ns = self.current.map_or(0, |(header, _)| header.send_ns);
        // The scenario has a setpoint for every sample; without one the board keeps the
        // scenario's speed and gets no torque reference.
        let (speed_ref_rad_s, torque_ref_nm) = setpoint.map_or((self.speed_ref_rad_s, 0.0), |s| {
            (s.speed_ref_rad_s, s.torque_ref_nm)
        });
        let sent = match received {
            Some(r) => {
                let mut frame = Frame {
                    header: Header {
                        session_id: self.board.session_id,
                        period: seq,
                        send_ns: 0,
                    },
                    payload: Payload::Act(Act {
                        duty_abc: r.actuation.duty_abc,
                        u_alpha_beta_v: r.actuation.u_alpha_beta_v,
                        speed_ref_rad_s,
                        torque_ref_nm,
                        controller_status: r.actuation.status,
                        meas_send_ns: meas_tx_board_ns,
                        host_rx_ns: t_sample_ns,
                    }),
                };
                let t_tx_ns = monotonic_now_ns();
                frame.header.send_ns = t_tx_ns;
                self.board.send(&frame)?;
                self.board.report.acts_sent += 1;
                Some((r.actuation, t_tx_ns))
            }
            None => {
                self.board.report.acts_not_sent += 1;
                self.watch_controller(link)?;
                None
            }
        };
        self.open = Some(OpenCycle {
            seq,
            meas_rx_ns: t_sample_ns,
            meas_tx_board_ns,
            sent,
        });
        Ok(())
    }

    /// Ends the session in the board's safe state: a second actuation publisher is told to
    /// the board (BYE `ERROR`, detail [`BYE_DETAIL_FOREIGN_PUBLISHER`]); the board's own safe
    /// state needs no word.
    fn enter_safe_state<L: PlantLink>(
        &mut self,
        seq: u64,
        reason: SafeStateReason,
        _link: &mut L,
        _pacing: &mut Pacing,
    ) -> BridgeError {
        if let SafeStateReason::ForeignActuationPublisher { .. } = reason
            && let Err(e) = send_bye_error(&mut self.board, BYE_DETAIL_FOREIGN_PUBLISHER)
        {
            return e;
        }
        BridgeError::SafeState {
            endpoint: self.board.endpoint,
            seq: seq as i64,
            why: reason.to_string(),
        }
    }

    fn finish(&mut self, report: &mut PlantReport, _pacing: &Pacing) {
        report.deadline_misses = self.deadline_misses;
        report.fallback_periods = self.fallback_periods;
    }
}

/// Tells the board the controller is gone (BYE `ERROR`): it enters its safe state at the
/// first period without an ACT.
fn tell_controller_gone(board: &mut Board) -> Result<bool, BridgeError> {
    send_bye_error(board, BYE_DETAIL_CONTROLLER_GONE)?;
    Ok(true)
}

/// Sends BYE `ERROR` with `detail`: the board enters its safe state at the first period
/// without an ACT.
fn send_bye_error(board: &mut Board, detail: u32) -> Result<(), BridgeError> {
    let bye = Frame {
        header: Header {
            session_id: board.session_id,
            period: NO_PERIOD,
            send_ns: monotonic_now_ns(),
        },
        payload: Payload::Bye(Bye {
            reason: bye_reason::ERROR,
            detail,
        }),
    };
    board.send(&bye)?;
    Ok(())
}

/// Why the board entered its safe state, in words (its STATUS reason code).
fn safe_state_reason(reason: u32, controller_gone: bool) -> &'static str {
    if controller_gone {
        return "the controller is gone (exited or not answering)";
    }
    match reason {
        rsm_wire::status_reason::MISS_LIMIT => "too many consecutive periods without an ACT",
        rsm_wire::status_reason::HOST_SILENT => "the host fell silent",
        rsm_wire::status_reason::TRIP_OVERCURRENT => "overcurrent trip",
        rsm_wire::status_reason::TRIP_DC_LINK => "DC-link trip",
        _ => "the board's watchdog",
    }
}

/// The deadline monitor's record of cycle `open.seq` from the board's report in the MEAS of
/// the next period (see the module documentation).
fn close_cycle(board: &mut Board, open: &OpenCycle, next: &Meas, budget_ns: u64) -> CycleTiming {
    let mut timing = CycleTiming {
        seq: open.seq,
        t_sample_ns: open.meas_rx_ns,
        ..CycleTiming::default()
    };
    board.report.acts_late = u64::from(next.acts_late);
    board.report.acts_missing = u64::from(next.acts_missing);
    if next.board_status & board_status::ACTUATION_HELD != 0 {
        board.report.periods_held += 1;
    }
    if next.board_status & board_status::ACTUATION_ZEROED != 0 {
        board.report.periods_zeroed += 1;
    }
    let applied = next.applied_period == open.seq;
    if let Some((a, t_tx_ns)) = open.sent {
        timing.t_ctrl_rx_ns = a.t_ctrl_rx_ns;
        timing.t_ctrl_tx_ns = a.t_ctrl_tx_ns;
        timing.t_act_rx_ns = t_tx_ns;
        timing.transport_in_ns = a.t_ctrl_rx_ns.saturating_sub(open.meas_rx_ns);
        timing.ekf_ns = a.ekf_ns;
        timing.feedback_ns = a.feedback_ns;
        timing.transport_out_ns = t_tx_ns.saturating_sub(a.t_ctrl_tx_ns);
        let stamps = Timestamps {
            board_meas_tx_ns: open.meas_tx_board_ns,
            host_meas_rx_ns: open.meas_rx_ns,
            host_act_tx_ns: t_tx_ns,
            board_act_rx_ns: next.last_act_rx_ns,
        };
        let residence = t_tx_ns.saturating_sub(open.meas_rx_ns);
        timing.turnaround_ns = residence;
        if next.last_act_period == open.seq
            && let Some(span) = stamps.board_span_ns()
        {
            timing.turnaround_ns = span;
            board.turnaround.record(span);
            if let Some(one_way) = stamps.one_way_estimate_ns() {
                board.wire_in.record(one_way);
                board.wire_out.record(one_way);
                timing.wire_in_ns = one_way;
                timing.wire_out_ns = one_way;
            }
        }
        if timing.turnaround_ns > budget_ns {
            timing.flags |= cycle_flags::DEADLINE_MISSED;
        }
    }
    if !applied {
        timing.flags |= cycle_flags::DEADLINE_MISSED | cycle_flags::HELD;
    }
    if next.board_status & board_status::WATCHDOG_SAFE_STATE != 0 {
        timing.flags |= cycle_flags::SAFE_STATE;
    }
    timing.board_status = next.board_status;
    let c = board.tracker.counters();
    timing.frames_lost = c.gap_lost.saturating_sub(c.late);
    timing.frames_duplicated = c.duplicates;
    timing.frames_reordered = c.late;
    timing.frames_bad_crc = c.decode.bad_crc;
    timing.frames_malformed = c.decode.total() - c.decode.bad_crc;
    timing.frames_wrong_session = c.wrong_session + c.stale;
    timing.acts_late = u64::from(next.acts_late);
    timing.acts_missing = u64::from(next.acts_missing);
    timing
}
