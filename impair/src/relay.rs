//! The UDP relay: one thread, two sockets, a `ppoll` with a short timeout, a preallocated
//! delay queue.

use std::cmp::Ordering as CmpOrdering;
use std::collections::BinaryHeap;
use std::io;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::ImpairError;
use crate::plan::{Event, Planner};
use crate::settings::{Direction, ImpairSettings};
use crate::stats::{SharedStats, Stats, bump};

/// Largest datagram relayed (bytes); longer ones are discarded and counted as `oversize`.
pub const MAX_DATAGRAM: usize = 2048;

/// Longest wait in `ppoll` before the stop flag and the deadline are looked at again.
pub const POLL_INTERVAL: Duration = Duration::from_millis(5);

/// Datagrams read from one socket before the other one and the delay queue get a turn.
const BURST: usize = 64;

/// Receive buffer asked of the kernel for each socket (best effort).
const SOCKET_BUFFER_BYTES: libc::c_int = 4 << 20;

/// Where the relay listens and forwards, what it injects, and when it stops.
#[derive(Debug, Clone)]
pub struct RelayConfig {
    /// Address the host (bridge) sends to; port 0 picks an ephemeral one
    /// ([`Relay::listen_addr`]).
    pub listen: SocketAddr,
    /// Address of the board (endpoint) every host datagram is sent to.
    pub forward: SocketAddr,
    /// The impairments (validated by [`Relay::bind`]).
    pub settings: ImpairSettings,
    /// Stop after this long (`None`: only on the stop flag).
    pub max_duration: Option<Duration>,
    /// Events kept in the per-datagram log (0: no log); preallocated, further events are
    /// counted as `events_lost`.
    pub event_log_capacity: usize,
}

impl RelayConfig {
    /// A relay from `listen` to `forward` with `settings`, no time limit and no event log.
    pub fn new(listen: SocketAddr, forward: SocketAddr, settings: ImpairSettings) -> Self {
        RelayConfig {
            listen,
            forward,
            settings,
            max_duration: None,
            event_log_capacity: 0,
        }
    }
}

/// What a finished relay hands back.
#[derive(Debug, Clone)]
pub struct RelayOutcome {
    /// Final, exact counters (after the flush of the delay queue).
    pub stats: Stats,
    /// The event log, in processing order (empty without `event_log_capacity`).
    pub events: Vec<Event>,
}

/// A bound relay, ready to [`run`](Relay::run) or [`spawn`](Relay::spawn).
#[derive(Debug)]
pub struct Relay {
    listen: UdpSocket,
    upstream: UdpSocket,
    config: RelayConfig,
    stop: Arc<AtomicBool>,
    stats: Arc<SharedStats>,
}

fn set_receive_buffer(socket: &UdpSocket) {
    let size = SOCKET_BUFFER_BYTES;
    for option in [libc::SO_RCVBUFFORCE, libc::SO_RCVBUF] {
        // SAFETY: a valid socket descriptor, a pointer to a live c_int and its size.
        let rc = unsafe {
            libc::setsockopt(
                socket.as_raw_fd(),
                libc::SOL_SOCKET,
                option,
                (&raw const size).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        if rc == 0 {
            return;
        }
    }
}

impl Relay {
    /// Validates the settings and binds both sockets: `listen`, and an ephemeral one of
    /// the `forward` address family for the board side.
    pub fn bind(config: RelayConfig) -> Result<Relay, ImpairError> {
        config.settings.validate()?;
        let listen = UdpSocket::bind(config.listen).map_err(|source| ImpairError::Bind {
            addr: config.listen,
            source,
        })?;
        let unspecified = match config.forward.ip() {
            IpAddr::V4(_) => IpAddr::V4(Ipv4Addr::UNSPECIFIED),
            IpAddr::V6(_) => IpAddr::V6(Ipv6Addr::UNSPECIFIED),
        };
        let upstream_addr = SocketAddr::new(unspecified, 0);
        let upstream = UdpSocket::bind(upstream_addr).map_err(|source| ImpairError::Bind {
            addr: upstream_addr,
            source,
        })?;
        for socket in [&listen, &upstream] {
            socket.set_nonblocking(true)?;
            set_receive_buffer(socket);
        }
        let stats = Arc::new(SharedStats::new(config.settings.seed));
        Ok(Relay {
            listen,
            upstream,
            config,
            stop: Arc::new(AtomicBool::new(false)),
            stats,
        })
    }

    /// The bound listen address (the one to send host datagrams to).
    pub fn listen_addr(&self) -> Result<SocketAddr, ImpairError> {
        Ok(self.listen.local_addr()?)
    }

    /// The local address of the board-side socket (the source the board sees).
    pub fn upstream_addr(&self) -> Result<SocketAddr, ImpairError> {
        Ok(self.upstream.local_addr()?)
    }

    /// The stop flag: set it and the relay flushes and returns within [`POLL_INTERVAL`].
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.stop)
    }

    /// The live counters.
    pub fn shared_stats(&self) -> Arc<SharedStats> {
        Arc::clone(&self.stats)
    }

    /// Runs on this thread until the stop flag or the max duration, then sends everything
    /// still delayed or held (in due-time order) and returns the final counters and log.
    pub fn run(self) -> Result<RelayOutcome, ImpairError> {
        let mut engine = Engine::new(&self);
        engine.run(&self.stop, self.config.max_duration)?;
        let events = std::mem::take(&mut engine.events);
        drop(engine);
        Ok(RelayOutcome {
            stats: self.stats.snapshot(),
            events,
        })
    }

    /// Runs on a new thread.
    pub fn spawn(self) -> Result<RelayHandle, ImpairError> {
        let stop = self.stop_flag();
        let stats = self.shared_stats();
        let thread = std::thread::Builder::new()
            .name("rsm-impair".to_string())
            .spawn(move || self.run())?;
        Ok(RelayHandle {
            stop,
            stats,
            thread,
        })
    }
}

/// A relay running on its own thread.
#[derive(Debug)]
pub struct RelayHandle {
    stop: Arc<AtomicBool>,
    stats: Arc<SharedStats>,
    thread: JoinHandle<Result<RelayOutcome, ImpairError>>,
}

impl RelayHandle {
    /// The counters now.
    pub fn stats(&self) -> Stats {
        self.stats.snapshot()
    }

    /// The live counters.
    pub fn shared_stats(&self) -> &Arc<SharedStats> {
        &self.stats
    }

    /// Asks the relay to stop (it flushes and ends within [`POLL_INTERVAL`]).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
    }

    /// Whether the relay thread has ended (max duration reached, or an error).
    pub fn is_finished(&self) -> bool {
        self.thread.is_finished()
    }

    /// Stops the relay and waits for its outcome.
    pub fn stop_and_join(self) -> Result<RelayOutcome, ImpairError> {
        self.stop();
        self.join()
    }

    /// Waits for the relay to end on its own (max duration or stop flag set elsewhere).
    pub fn join(self) -> Result<RelayOutcome, ImpairError> {
        self.thread.join().map_err(|_| ImpairError::Panicked)?
    }
}

/// A datagram held back for reordering: its pool slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Held {
    slot: u32,
    copies: u8,
    since_ns: u64,
}

/// A delayed datagram in the queue, possibly followed by a held one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Pending {
    due_ns: u64,
    seq: u64,
    slot: u32,
    copies: u8,
    direction: Direction,
    follower: Option<Held>,
}

impl Ord for Pending {
    /// Reversed (due, seq): `BinaryHeap` pops the earliest due, ties in arrival order.
    fn cmp(&self, other: &Self) -> CmpOrdering {
        (other.due_ns, other.seq).cmp(&(self.due_ns, self.seq))
    }
}

impl PartialOrd for Pending {
    fn partial_cmp(&self, other: &Self) -> Option<CmpOrdering> {
        Some(self.cmp(other))
    }
}

/// The loop's state, all allocated before the first datagram.
struct Engine<'r> {
    relay: &'r Relay,
    start: Instant,
    pool: Vec<u8>,
    lens: Vec<u16>,
    free: Vec<u32>,
    in_use: [u64; 2],
    queue: BinaryHeap<Pending>,
    seq: u64,
    held: [Option<Held>; 2],
    planners: [Planner; 2],
    events: Vec<Event>,
    event_capacity: usize,
    peer: Option<SocketAddr>,
}

impl<'r> Engine<'r> {
    fn new(relay: &'r Relay) -> Self {
        let settings = &relay.config.settings;
        let capacity = settings.queue_capacity;
        Engine {
            relay,
            start: Instant::now(),
            pool: vec![0u8; capacity * MAX_DATAGRAM],
            lens: vec![0u16; capacity],
            free: (0..capacity as u32).rev().collect(),
            in_use: [0; 2],
            queue: BinaryHeap::with_capacity(capacity),
            seq: 0,
            held: [None, None],
            planners: [
                Planner::new(settings, Direction::ToBoard),
                Planner::new(settings, Direction::ToHost),
            ],
            events: Vec::with_capacity(relay.config.event_log_capacity),
            event_capacity: relay.config.event_log_capacity,
            peer: None,
        }
    }

    fn now_ns(&self) -> u64 {
        u64::try_from(self.start.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }

    fn stats(&self) -> &SharedStats {
        &self.relay.stats
    }

    fn run(
        &mut self,
        stop: &AtomicBool,
        max_duration: Option<Duration>,
    ) -> Result<(), ImpairError> {
        let deadline_ns = max_duration.map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
        let mut rx = [0u8; MAX_DATAGRAM + 1];
        let fds = [
            self.relay.listen.as_raw_fd(),
            self.relay.upstream.as_raw_fd(),
        ];
        loop {
            let now = self.now_ns();
            self.stats().elapsed_ns.store(now, Ordering::Relaxed);
            if stop.load(Ordering::SeqCst) || deadline_ns.is_some_and(|d| now >= d) {
                break;
            }
            self.release_due(now);
            let mut wait = POLL_INTERVAL.as_nanos() as u64;
            if let Some(top) = self.queue.peek() {
                wait = wait.min(top.due_ns.saturating_sub(now));
            }
            let timeout = self.relay.config.settings.hold_timeout_ns;
            if timeout > 0 {
                for held in self.held.iter().flatten() {
                    wait = wait.min((held.since_ns + timeout).saturating_sub(now));
                }
            }
            if let Some(d) = deadline_ns {
                wait = wait.min(d.saturating_sub(now));
            }
            let mut pollfds = [
                libc::pollfd {
                    fd: fds[0],
                    events: libc::POLLIN,
                    revents: 0,
                },
                libc::pollfd {
                    fd: fds[1],
                    events: libc::POLLIN,
                    revents: 0,
                },
            ];
            if wait > 0 {
                let ts = libc::timespec {
                    tv_sec: (wait / 1_000_000_000) as libc::time_t,
                    tv_nsec: (wait % 1_000_000_000) as libc::c_long,
                };
                // SAFETY: two live pollfd structs, a live timespec, no signal mask change.
                let rc = unsafe {
                    libc::ppoll(pollfds.as_mut_ptr(), 2, &raw const ts, std::ptr::null())
                };
                if rc < 0 {
                    let err = io::Error::last_os_error();
                    if err.kind() != io::ErrorKind::Interrupted {
                        return Err(err.into());
                    }
                    continue;
                }
                if rc == 0 {
                    continue;
                }
            } else {
                pollfds[0].revents = libc::POLLIN;
                pollfds[1].revents = libc::POLLIN;
            }
            if pollfds[0].revents != 0 {
                self.drain_listen(&mut rx);
            }
            if pollfds[1].revents != 0 {
                self.drain_upstream(&mut rx);
            }
        }
        self.flush();
        self.stats()
            .elapsed_ns
            .store(self.now_ns(), Ordering::Relaxed);
        Ok(())
    }

    fn drain_listen(&mut self, rx: &mut [u8; MAX_DATAGRAM + 1]) {
        for _ in 0..BURST {
            match self.relay.listen.recv_from(rx) {
                Ok((n, from)) => {
                    self.peer = Some(from);
                    let now = self.now_ns();
                    self.on_datagram(Direction::ToBoard, &mut rx[..n], now);
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(_) => bump(&self.stats().recv_errors),
            }
        }
    }

    fn drain_upstream(&mut self, rx: &mut [u8; MAX_DATAGRAM + 1]) {
        for _ in 0..BURST {
            match self.relay.upstream.recv_from(rx) {
                Ok((n, from)) => {
                    if from != self.relay.config.forward {
                        bump(&self.stats().foreign);
                    } else if self.peer.is_none() {
                        bump(&self.stats().no_peer);
                    } else {
                        let now = self.now_ns();
                        self.on_datagram(Direction::ToHost, &mut rx[..n], now);
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(_) => bump(&self.stats().recv_errors),
            }
        }
    }

    /// One datagram read at `now`: plan, count, log, send or queue.
    fn on_datagram(&mut self, direction: Direction, data: &mut [u8], now: u64) {
        let d = direction.as_index();
        if data.len() > MAX_DATAGRAM {
            bump(&self.stats().dir(direction).oversize);
            return;
        }
        let mut event = self.planners[d].plan(data.len());
        let relay = self.relay;
        let counters = relay.stats.dir(direction);
        bump(&counters.received);
        if event.dropped {
            bump(&counters.dropped);
            self.release_held(direction);
            self.log(event);
            return;
        }
        if event.corrupted {
            data[usize::from(event.corrupt_byte)] ^= 1 << event.corrupt_bit;
        }
        let copies = if event.duplicated { 2 } else { 1 };
        if event.reordered || event.delayed {
            // Defensive: the planner never holds two in a row, so nothing is held here.
            if event.reordered {
                self.release_held(direction);
            }
            let Some(slot) = self.store(direction, data) else {
                event.queue_overflow = true;
                bump(&counters.queue_overflow);
                self.release_held(direction);
                self.log(event);
                return;
            };
            if event.reordered {
                self.held[d] = Some(Held {
                    slot,
                    copies,
                    since_ns: now,
                });
                bump(&counters.reordered);
            } else {
                let follower = self.held[d].take();
                self.seq += 1;
                self.queue.push(Pending {
                    due_ns: now.saturating_add(event.delay_ns),
                    seq: self.seq,
                    slot,
                    copies,
                    direction,
                    follower,
                });
                bump(&counters.delayed);
            }
        } else {
            self.send(direction, data, copies);
            self.release_held(direction);
        }
        if event.corrupted {
            bump(&counters.corrupted);
        }
        if event.duplicated {
            bump(&counters.duplicated);
        }
        self.log(event);
    }

    fn log(&mut self, event: Event) {
        if self.events.len() < self.event_capacity {
            self.events.push(event);
        } else if self.event_capacity > 0 {
            bump(&self.stats().events_lost);
        }
    }

    /// Copies `data` into a free pool slot.
    fn store(&mut self, direction: Direction, data: &[u8]) -> Option<u32> {
        let slot = self.free.pop()?;
        let start = slot as usize * MAX_DATAGRAM;
        self.pool[start..start + data.len()].copy_from_slice(data);
        self.lens[slot as usize] = data.len() as u16;
        self.set_in_use(direction, 1);
        Some(slot)
    }

    fn set_in_use(&mut self, direction: Direction, delta: i64) {
        let d = direction.as_index();
        self.in_use[d] = self.in_use[d].saturating_add_signed(delta);
        self.relay.stats.directions[d]
            .pending
            .store(self.in_use[d], Ordering::Relaxed);
    }

    /// Sends pool slot `slot` and frees it.
    fn send_slot(&mut self, direction: Direction, slot: u32, copies: u8) {
        let start = slot as usize * MAX_DATAGRAM;
        let len = usize::from(self.lens[slot as usize]);
        self.send(direction, &self.pool[start..start + len], copies);
        self.free.push(slot);
        self.set_in_use(direction, -1);
    }

    /// Sends `copies` copies of `data` on in `direction`.
    fn send(&self, direction: Direction, data: &[u8], copies: u8) {
        let counters = self.relay.stats.dir(direction);
        let (socket, dest) = match direction {
            Direction::ToBoard => (&self.relay.upstream, self.relay.config.forward),
            Direction::ToHost => match self.peer {
                Some(peer) => (&self.relay.listen, peer),
                None => {
                    for _ in 0..copies {
                        bump(&counters.send_errors);
                    }
                    return;
                }
            },
        };
        for _ in 0..copies {
            let mut result = socket.send_to(data, dest);
            if matches!(&result, Err(e) if e.kind() == io::ErrorKind::Interrupted) {
                result = socket.send_to(data, dest);
            }
            match result {
                Ok(_) => bump(&counters.forwarded),
                Err(_) => bump(&counters.send_errors),
            }
        }
    }

    /// Sends the held datagram of `direction`, if any.
    fn release_held(&mut self, direction: Direction) {
        if let Some(held) = self.held[direction.as_index()].take() {
            self.send_slot(direction, held.slot, held.copies);
        }
    }

    /// Sends every queued datagram due at `now`, then the held ones past the hold timeout.
    fn release_due(&mut self, now: u64) {
        while self.queue.peek().is_some_and(|top| top.due_ns <= now) {
            if let Some(p) = self.queue.pop() {
                self.send_pending(p);
            }
        }
        let timeout = self.relay.config.settings.hold_timeout_ns;
        if timeout == 0 {
            return;
        }
        for direction in Direction::ALL {
            let d = direction.as_index();
            if let Some(held) = self.held[d]
                && now.saturating_sub(held.since_ns) >= timeout
            {
                self.held[d] = None;
                bump(&self.relay.stats.dir(direction).hold_timeouts);
                self.send_slot(direction, held.slot, held.copies);
            }
        }
    }

    fn send_pending(&mut self, p: Pending) {
        self.send_slot(p.direction, p.slot, p.copies);
        if let Some(f) = p.follower {
            self.send_slot(p.direction, f.slot, f.copies);
        }
    }

    /// At the stop: everything queued in due-time order, then the held datagrams.
    fn flush(&mut self) {
        while let Some(p) = self.queue.pop() {
            self.send_pending(p);
        }
        for direction in Direction::ALL {
            self.release_held(direction);
        }
    }
}
