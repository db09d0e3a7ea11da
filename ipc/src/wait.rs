//! How a real-time subscriber waits for its next sample.
//!
//! Measured on these VMs (architecture notes): a busy-poll round trip is about 1.4 us, an
//! event wake-up 8-9 us on the same vCPU and 35-60 us across vCPUs, and a 4 kHz sleep wakes
//! 20-90 us late at the median with millisecond tails. Hence three strategies: spin (lowest
//! latency, burns a core), event (frees the core, costs a wake-up), and sleep-then-spin
//! (sleeps until shortly before the sample is due, then spins).

use core::time::Duration;

use crate::clock::{monotonic_now_ns, sleep_until_ns};
use crate::names::StreamSample;
use crate::services::{
    EventPortCreateError, IpcNode, Latest, ListenError, Listener, ReceiveError, Subscriber,
    SubscriberCreateError, SubscriberRole,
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
    /// The event strategy was chosen for a stream that has no event service.
    #[error(
        "stream {stream} has no event service; the event wait strategy is not available for it"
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
    strategy: WaitStrategy,
}

impl<T: StreamSample> Waiter<T> {
    /// A real-time subscriber of `T`'s stream on `node` that waits with `strategy` (the
    /// event strategy also creates the listener of the stream's event direction).
    pub fn new(node: &IpcNode, strategy: WaitStrategy) -> Result<Self, WaiterCreateError> {
        let subscriber = node.subscriber::<T>(SubscriberRole::RealTime)?;
        let listener = match strategy {
            WaitStrategy::Event => {
                let direction =
                    T::STREAM
                        .event_direction()
                        .ok_or(WaiterCreateError::NoEventService {
                            stream: T::STREAM.name(),
                        })?;
                Some(node.listener(direction)?)
            }
            WaitStrategy::Spin | WaitStrategy::SleepThenSpin { .. } => None,
        };
        Ok(Self {
            subscriber,
            listener,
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
    /// `None` at the timeout. Never allocates.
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
