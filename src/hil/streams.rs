//! The streams of a run as data: one list of the sample types ([`for_each_stream`]), one
//! sink interface ([`SampleSink::on`]) and one set of subscriptions drained into a sink
//! ([`Subscriptions`]).
//!
//! The recorder (its MCAP file and its [`crate::hil::recorder::RunStats`]), the live view
//! ([`crate::hil::live::LiveServer`]) and the recorder of a republish
//! ([`crate::replay::republish`]) are sinks; each subscribes to a set of [`Stream`]s and
//! drains it through the one list, so a new stream is added in [`for_each_stream`] (and
//! where its type is defined) only.

use std::time::{Duration, Instant};

use rsm_ipc::services::{ReceiveError, SubscriberCreateError};
use rsm_ipc::{
    Actuation, ControllerState, CycleTiming, IpcNode, Measurement, PlantTruth, Publisher, Setpoint,
    Stream, Subscriber, SubscriberRole, Wake, monotonic_now_ns,
};

use crate::hil::setup::IpcError;
use rsm_recordings::RecordedSample;

/// The ports a plant side publishes sample k on, and the one order of a sample's
/// publication: setpoint k, the true state k (if the side has one), measurement k, then the
/// wake-up of the controller side. The `plant` process and the `bridge`
/// ([`crate::hil::plant::IpcLink`]) and a republish ([`crate::replay::republish`]) publish
/// through it, so a controller always finds setpoint k when measurement k arrives
/// (deterministic in lockstep), whoever stands in for the plant.
pub struct SamplePorts {
    setpoints: Publisher<Setpoint>,
    measurements: Publisher<Measurement>,
    /// `None` for a side that never has a true state (a republish).
    truths: Option<Publisher<PlantTruth>>,
    wake: Wake,
}

impl SamplePorts {
    /// The ports on `node`; `wake` wakes the controller side; `with_truths`: whether the side
    /// may publish true states.
    pub fn new(node: &IpcNode, wake: Wake, with_truths: bool) -> Result<Self, IpcError> {
        Ok(Self {
            setpoints: node.publisher()?,
            measurements: node.publisher()?,
            truths: with_truths.then(|| node.publisher()).transpose()?,
            wake,
        })
    }

    /// Publishes sample k: `setpoint` (a replayed recording may lack it), `truth`, then
    /// `measurement`, and wakes the controller side. No allocation.
    pub fn publish(
        &self,
        setpoint: Option<&Setpoint>,
        truth: Option<&PlantTruth>,
        measurement: &Measurement,
    ) -> Result<(), IpcError> {
        if let Some(setpoint) = setpoint {
            self.setpoints.publish(setpoint)?;
        }
        if let (Some(truths), Some(truth)) = (&self.truths, truth) {
            truths.publish(truth)?;
        }
        self.measurements.publish(measurement)?;
        self.wake.wake()?;
        Ok(())
    }

    /// Publishes a true state alone (the safe state's, which no measurement goes with).
    pub fn publish_truth(&self, truth: &PlantTruth) -> Result<(), IpcError> {
        if let Some(truths) = &self.truths {
            truths.publish(truth)?;
        }
        Ok(())
    }

    /// Processes subscribed to the measurements.
    pub fn measurement_subscribers(&self) -> usize {
        self.measurements.subscriber_count()
    }

    /// Processes subscribed to the true states (0 without truth publisher).
    pub fn truth_subscribers(&self) -> usize {
        self.truths.as_ref().map_or(0, Publisher::subscriber_count)
    }
}

/// The sequence number of a sample (the live view decimates by it, the run's statistics
/// count gaps in it): defined with each sample type by `rsm_ipc::sample_type!`.
pub use rsm_ipc::Sequenced;

/// A sample of one of the run's streams: what a [`SampleSink`] takes.
pub trait RunSample: RecordedSample + Sequenced {}

impl<T: RecordedSample + Sequenced> RunSample for T {}

/// Takes the samples of a run one at a time, each with its log time (when it was received,
/// CLOCK_MONOTONIC in ns, or the recorded log time of a replayed recording).
pub trait SampleSink {
    /// One sample.
    fn on<T: RunSample>(&mut self, sample: &T, log_time_ns: u64);
}

/// Both sinks, the first one first.
impl<A: SampleSink, B: SampleSink> SampleSink for (A, B) {
    fn on<T: RunSample>(&mut self, sample: &T, log_time_ns: u64) {
        self.0.on(sample, log_time_ns);
        self.1.on(sample, log_time_ns);
    }
}

/// A sink that may be absent (a recorder without a file).
impl<S: SampleSink> SampleSink for Option<S> {
    fn on<T: RunSample>(&mut self, sample: &T, log_time_ns: u64) {
        if let Some(sink) = self {
            sink.on(sample, log_time_ns);
        }
    }
}

/// Something done once per stream type (see [`for_each_stream`]).
pub trait StreamVisitor {
    /// Why a visit failed.
    type Error;
    /// The visit of stream `T`.
    fn visit<T: RunSample>(&mut self) -> Result<(), Self::Error>;
}

/// The list of the run's streams: visits each sample type in the order the streams are
/// drained: the plant's inputs, the controller's answers, the plant's truth, and the
/// deadline monitor's timings last (a drain pass then holds every sample of the cycles
/// whose timing it took, which the lockstep's recorder progress relies on). Stops at the
/// first failed visit.
pub fn for_each_stream<V: StreamVisitor>(visitor: &mut V) -> Result<(), V::Error> {
    visitor.visit::<Setpoint>()?;
    visitor.visit::<Measurement>()?;
    visitor.visit::<Actuation>()?;
    visitor.visit::<ControllerState>()?;
    visitor.visit::<PlantTruth>()?;
    visitor.visit::<CycleTiming>()
}

/// Pause of a drain loop when every buffer is empty.
pub const IDLE_PAUSE: Duration = Duration::from_micros(500);
/// Idle time after which a drain loop checks whether every publisher is gone.
pub const IDLE_CHECK: Duration = Duration::from_millis(100);

/// One subscription, drained into sinks of type `S`.
trait Input<S> {
    /// Takes every waiting sample into `sink`; returns how many.
    fn drain(&self, sink: &mut S) -> Result<usize, ReceiveError>;
    /// Publishers connected to the stream.
    fn publishers(&self) -> usize;
}

impl<T: RunSample, S: SampleSink> Input<S> for Subscriber<T> {
    fn drain(&self, sink: &mut S) -> Result<usize, ReceiveError> {
        let mut n = 0;
        while let Some(sample) = self.receive()? {
            sink.on(&sample, monotonic_now_ns());
            n += 1;
        }
        Ok(n)
    }

    fn publishers(&self) -> usize {
        self.publisher_count()
    }
}

/// Subscriptions to a set of streams, in the order of [`for_each_stream`], drained into a
/// sink of type `S`.
pub struct Subscriptions<S> {
    inputs: Vec<Box<dyn Input<S>>>,
}

impl<S: SampleSink + 'static> Subscriptions<S> {
    /// Subscribes `node` with `role` to each stream of `streams`.
    pub fn new(
        node: &IpcNode,
        role: SubscriberRole,
        streams: &[Stream],
    ) -> Result<Self, SubscriberCreateError> {
        struct Subscribe<'a, S> {
            node: &'a IpcNode,
            role: SubscriberRole,
            streams: &'a [Stream],
            inputs: Vec<Box<dyn Input<S>>>,
        }
        impl<S: SampleSink + 'static> StreamVisitor for Subscribe<'_, S> {
            type Error = SubscriberCreateError;
            fn visit<T: RunSample>(&mut self) -> Result<(), Self::Error> {
                if self.streams.contains(&T::STREAM) {
                    let subscriber: Subscriber<T> = self.node.subscriber(self.role)?;
                    self.inputs.push(Box::new(subscriber));
                }
                Ok(())
            }
        }
        let mut subscribe = Subscribe {
            node,
            role,
            streams,
            inputs: Vec::with_capacity(streams.len()),
        };
        for_each_stream(&mut subscribe)?;
        Ok(Self {
            inputs: subscribe.inputs,
        })
    }
}

impl<S> Subscriptions<S> {
    /// Takes every waiting sample of every stream into `sink`, stream after stream; returns
    /// how many.
    pub fn drain_into(&self, sink: &mut S) -> Result<usize, ReceiveError> {
        let mut n = 0;
        for input in &self.inputs {
            n += input.drain(sink)?;
        }
        Ok(n)
    }

    /// Publishers connected to the streams.
    pub fn publishers(&self) -> usize {
        self.inputs.iter().map(|i| i.publishers()).sum()
    }

    /// Drains the streams into `sink`, calling `after_pass` after each pass, until `node`
    /// is asked to terminate (SIGINT/SIGTERM) or, once samples have come, every publisher
    /// is gone (checked after [`IDLE_CHECK`] without a sample, dead nodes cleaned up
    /// first); then drains what is left in the buffers (everything published before the
    /// stop). Sleeps [`IDLE_PAUSE`] after a pass that found nothing.
    pub fn drain_until_done(
        &self,
        node: &IpcNode,
        sink: &mut S,
        mut after_pass: impl FnMut(&mut S),
    ) -> Result<(), ReceiveError> {
        let mut seen_any = false;
        let mut idle_since = Instant::now();
        loop {
            let n = self.drain_into(sink)?;
            after_pass(sink);
            if n > 0 {
                seen_any = true;
                idle_since = Instant::now();
            }
            if node.termination_requested() {
                break;
            }
            if n == 0 {
                if seen_any && idle_since.elapsed() > IDLE_CHECK {
                    if self.publishers() > 0 {
                        node.cleanup_dead_nodes();
                    }
                    if self.publishers() == 0 {
                        break;
                    }
                    idle_since = Instant::now();
                }
                std::thread::sleep(IDLE_PAUSE);
            }
        }
        while self.drain_into(sink)? > 0 {}
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The streams of the list.
    struct Names(Vec<Stream>);

    impl StreamVisitor for Names {
        type Error = std::convert::Infallible;
        fn visit<T: RunSample>(&mut self) -> Result<(), Self::Error> {
            self.0.push(T::STREAM);
            Ok(())
        }
    }

    /// The list holds every stream exactly once, and the timings come last (a drain pass
    /// holds every sample of the cycles whose timing it took).
    #[test]
    fn the_list_has_every_stream_once_and_the_timings_last() {
        let mut names = Names(Vec::new());
        let Ok(()) = for_each_stream(&mut names);
        let mut sorted = names.0.clone();
        sorted.sort();
        let mut all = Stream::ALL.to_vec();
        all.sort();
        assert_eq!(sorted, all);
        assert_eq!(names.0.last(), Some(&Stream::CycleTiming));
    }
}
