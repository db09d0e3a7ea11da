//! How a real-time subscriber waits for its next sample, and how its publisher wakes it.
//!
//! Measured on these VMs (architecture notes, README "Wait strategies"): a busy-poll round
//! trip is about 1.4 us; waking a process on the other vCPU costs 10-20 us whatever the
//! mechanism (the idle vCPU halts), a hand-off between two processes on the same vCPU
//! 1.3 us (`sched_yield`) to 1.8 us (futex); iceoryx2's socket event takes about 7 system
//! calls per wait; a 4 kHz sleep wakes 20-90 us late at the median with millisecond tails.
//! Hence five strategies:
//!
//! - **yield**: poll, `sched_yield`, poll: the hand-off for plant and controller placed on
//!   one CPU (the waiting side gives the CPU to the side that computes);
//! - **futex**: poll for a short spin, then sleep on the stream's [`Doorbell`] (a futex in
//!   shared memory; frees the CPU, one system call per side and wake-up);
//! - **event**: block on iceoryx2's event (unix datagram socket);
//! - **spin**: poll in a loop (lowest latency on a CPU of its own, burns it);
//! - **sleep-then-spin**: sleep until shortly before the sample is due, then spin.
//!
//! The publishing side wakes the reader with a [`Wake`] of the same strategy.

use core::time::Duration;

use crate::clock::{monotonic_now_ns, sleep_until_ns};
use crate::doorbell::{Doorbell, DoorbellError, Sleep};
use crate::names::{EventDirection, StreamSample};
use crate::services::{
    EventPortCreateError, IpcNode, Latest, ListenError, Listener, Notifier, NotifyError,
    ReceiveError, Subscriber, SubscriberCreateError, SubscriberRole,
};

/// How [`Waiter::wait`] waits for a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitStrategy {
    /// Poll the subscriber in a loop until a sample arrives or the timeout passes.
    Spin,
    /// Block on the listener of the stream's event service until the publisher notifies
    /// (the publishing process must call `Notifier::notify` after each publish).
    Event,
    /// Sleep (absolute `clock_nanosleep`) until `margin_ns` before the sample is expected,
    /// then spin.
    SleepThenSpin {
        /// How long before the expected arrival the sleep ends, in ns.
        margin_ns: u64,
    },
    /// Poll the subscriber and `sched_yield` between polls (the timeout is checked on
    /// every poll): a hand-off of about 1.3 us to a process on the same CPU.
    Yield,
    /// Poll for `spin_ns`, then sleep on the stream's [`Doorbell`] (the publishing process
    /// rings it with a [`Wake`] after each publish).
    Futex {
        /// How long to poll before sleeping, in ns (0: sleep at once; worth a few us only
        /// when the publisher runs on another CPU).
        spin_ns: u64,
    },
}

/// Failure to create a [`Waiter`].
#[derive(Debug, thiserror::Error)]
pub enum WaiterCreateError {
    /// The subscriber could not be created.
    #[error(transparent)]
    Subscriber(#[from] SubscriberCreateError),
    /// The listener of the event strategy could not be created.
    #[error(transparent)]
    Listener(#[from] EventPortCreateError),
    /// The doorbell of the futex strategy could not be opened.
    #[error(transparent)]
    Doorbell(#[from] DoorbellError),
    /// The event or futex strategy was chosen for a stream that has no event direction.
    #[error(
        "stream {stream} has no event service; the event and futex wait strategies are not available for it"
    )]
    NoEventService {
        /// The stream.
        stream: &'static str,
    },
}

/// Failure while waiting. Holds no heap data: it is built on the real-time path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum WaitError {
    /// Receiving failed.
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    /// Waiting on the listener failed.
    #[error(transparent)]
    Listen(#[from] ListenError),
}

/// A real-time subscriber together with its wait strategy.
#[derive(Debug)]
pub struct Waiter<T: StreamSample> {
    subscriber: Subscriber<T>,
    listener: Option<Listener>,
    doorbell: Option<Doorbell>,
    strategy: WaitStrategy,
}

impl<T: StreamSample> Waiter<T> {
    /// A real-time subscriber of `T`'s stream on `node` that waits with `strategy` (the
    /// event strategy also creates the listener of the stream's event direction, the futex
    /// strategy opens its doorbell).
    pub fn new(node: &IpcNode, strategy: WaitStrategy) -> Result<Self, WaiterCreateError> {
        let subscriber = node.subscriber::<T>(SubscriberRole::RealTime)?;
        let direction = || {
            T::STREAM
                .event_direction()
                .ok_or(WaiterCreateError::NoEventService {
                    stream: T::STREAM.name(),
                })
        };
        let (listener, doorbell) = match strategy {
            WaitStrategy::Event => (Some(node.listener(direction()?)?), None),
            WaitStrategy::Futex { .. } => (None, Some(Doorbell::open(node.names(), direction()?)?)),
            WaitStrategy::Spin | WaitStrategy::SleepThenSpin { .. } | WaitStrategy::Yield => {
                (None, None)
            }
        };
        Ok(Self {
            subscriber,
            listener,
            doorbell,
            strategy,
        })
    }

    /// The strategy.
    pub fn strategy(&self) -> WaitStrategy {
        self.strategy
    }

    /// The underlying subscriber.
    pub fn subscriber(&self) -> &Subscriber<T> {
        &self.subscriber
    }

    /// Waits for a sample until `timeout_at_ns` (CLOCK_MONOTONIC); `expected_at_ns` is when
    /// the sample is due (used by sleep-then-spin). Returns the newest waiting sample, or
    /// `None` at the timeout (futex: also when a signal interrupted the sleep, so that the
    /// caller checks for a stop request at once). Never allocates.
    pub fn wait(
        &self,
        expected_at_ns: u64,
        timeout_at_ns: u64,
    ) -> Result<Option<Latest<T>>, WaitError> {
        match self.strategy {
            WaitStrategy::Spin => self.spin_until(timeout_at_ns),
            WaitStrategy::SleepThenSpin { margin_ns } => {
                if let Some(latest) = self.subscriber.receive_latest()? {
                    return Ok(Some(latest));
                }
                sleep_until_ns(expected_at_ns.saturating_sub(margin_ns).min(timeout_at_ns));
                self.spin_until(timeout_at_ns)
            }
            WaitStrategy::Event => self.listen_until(timeout_at_ns),
            WaitStrategy::Yield => self.yield_until(timeout_at_ns),
            WaitStrategy::Futex { spin_ns } => self.futex_until(spin_ns, timeout_at_ns),
        }
    }

    fn yield_until(&self, timeout_at_ns: u64) -> Result<Option<Latest<T>>, WaitError> {
        loop {
            if let Some(latest) = self.subscriber.receive_latest()? {
                return Ok(Some(latest));
            }
            if monotonic_now_ns() >= timeout_at_ns {
                return Ok(None);
            }
            // SAFETY: sched_yield has no preconditions; it cannot fail on Linux.
            unsafe { libc::sched_yield() };
        }
    }

    fn futex_until(
        &self,
        spin_ns: u64,
        timeout_at_ns: u64,
    ) -> Result<Option<Latest<T>>, WaitError> {
        let spin_end_ns = monotonic_now_ns()
            .saturating_add(spin_ns)
            .min(timeout_at_ns);
        loop {
            if let Some(latest) = self.subscriber.receive_latest()? {
                return Ok(Some(latest));
            }
            let now = monotonic_now_ns();
            if now >= timeout_at_ns {
                return Ok(None);
            }
            if now < spin_end_ns {
                core::hint::spin_loop();
                continue;
            }
            let Some(doorbell) = &self.doorbell else {
                return self.spin_until(timeout_at_ns);
            };
            let observed = doorbell.enter();
            // A sample published before `enter` read the counter is found here; a later
            // one changes the counter (module documentation of `doorbell`).
            match self.subscriber.receive_latest() {
                Ok(None) => {}
                Ok(Some(latest)) => {
                    doorbell.leave();
                    return Ok(Some(latest));
                }
                Err(e) => {
                    doorbell.leave();
                    return Err(e.into());
                }
            }
            let slept = doorbell.sleep(observed, timeout_at_ns - now);
            doorbell.leave();
            if slept == Sleep::Interrupted {
                return Ok(self.subscriber.receive_latest()?);
            }
        }
    }

    fn spin_until(&self, timeout_at_ns: u64) -> Result<Option<Latest<T>>, WaitError> {
        loop {
            if let Some(latest) = self.subscriber.receive_latest()? {
                return Ok(Some(latest));
            }
            if monotonic_now_ns() >= timeout_at_ns {
                return Ok(None);
            }
            core::hint::spin_loop();
        }
    }

    fn listen_until(&self, timeout_at_ns: u64) -> Result<Option<Latest<T>>, WaitError> {
        loop {
            if let Some(latest) = self.subscriber.receive_latest()? {
                return Ok(Some(latest));
            }
            let now = monotonic_now_ns();
            if now >= timeout_at_ns {
                return Ok(None);
            }
            if let Some(listener) = &self.listener {
                listener.timed_wait(Duration::from_nanos(timeout_at_ns - now))?;
            }
        }
    }
}

/// The publishing side of a stream's wake-up: rings the doorbell (futex strategy) or
/// notifies iceoryx2's event (event strategy); for the yield strategy it hands the CPU
/// over at once (`sched_yield`), so that a reader on the same CPU takes the sample before
/// the publisher goes on with work that is not urgent (the controller's RTI preparation);
/// nothing for spin and sleep-then-spin.
#[derive(Debug)]
pub struct Wake {
    notifier: Option<Notifier>,
    doorbell: Option<Doorbell>,
    hand_over: bool,
}

/// Failure to create a [`Wake`].
#[derive(Debug, thiserror::Error)]
pub enum WakeCreateError {
    /// The notifier of the event strategy could not be created.
    #[error(transparent)]
    Notifier(#[from] EventPortCreateError),
    /// The doorbell of the futex strategy could not be opened.
    #[error(transparent)]
    Doorbell(#[from] DoorbellError),
}

impl Wake {
    /// The wake-up of `direction` on `node` for a reader that waits with `strategy`.
    pub fn new(
        node: &IpcNode,
        direction: EventDirection,
        strategy: WaitStrategy,
    ) -> Result<Self, WakeCreateError> {
        Ok(Self {
            notifier: match strategy {
                WaitStrategy::Event => Some(node.notifier(direction)?),
                _ => None,
            },
            doorbell: match strategy {
                WaitStrategy::Futex { .. } => Some(Doorbell::open(node.names(), direction)?),
                _ => None,
            },
            hand_over: strategy == WaitStrategy::Yield,
        })
    }

    /// Both wake-ups (a tool that does not know the reader's strategy: republish).
    pub fn both(node: &IpcNode, direction: EventDirection) -> Result<Self, WakeCreateError> {
        Ok(Self {
            notifier: Some(node.notifier(direction)?),
            doorbell: Some(Doorbell::open(node.names(), direction)?),
            hand_over: false,
        })
    }

    /// Wakes the reader after a publish. Never allocates; the futex path makes a system
    /// call only when the reader sleeps, the yield path one `sched_yield`.
    pub fn wake(&self) -> Result<(), NotifyError> {
        if let Some(doorbell) = &self.doorbell {
            doorbell.ring();
        }
        if let Some(notifier) = &self.notifier {
            notifier.notify()?;
        }
        if self.hand_over {
            // SAFETY: sched_yield has no preconditions; it cannot fail on Linux.
            unsafe { libc::sched_yield() };
        }
        Ok(())
    }
}
