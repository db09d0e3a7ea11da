//! The one place that creates iceoryx2 nodes, services and ports, with the QoS each stream
//! needs.
//!
//! # QoS
//!
//! Every publish-subscribe service of a run is created with the same settings:
//!
//! | setting | value | why |
//! |---|---|---|
//! | safe overflow | on | a full subscriber buffer drops its *oldest* sample: a publisher never waits for a subscriber, and a real-time reader always finds the newest sample |
//! | publisher backpressure | `DiscardData` | set explicitly, although it only acts without safe overflow: iceoryx2's default `RetryUntilDelivered` blocks the publisher |
//! | subscriber max buffer | [`RECORDER_BUFFER_SAMPLES`] = 8192 | the recorder's buffer: 2.0 s of samples at 4 kHz, 0.5 s at 16 kHz, against a few ms of chunk compression and host stalls |
//! | history | 0 | the launcher connects every port before the first sample; history would only cost chunks |
//! | max publishers / subscribers | [`MAX_PUBLISHERS`] / [`MAX_SUBSCRIBERS`] | one publisher per stream (a second one for a replay or bridge tool); plant, controller, recorder and one spare subscriber |
//! | publisher max loaned | [`MAX_LOANED_SAMPLES`] | a loan is written and sent at once |
//! | subscriber max borrowed | [`MAX_BORROWED_SAMPLES`] | samples are copied out of the shared memory at once |
//!
//! Subscribers choose their buffer by [`SubscriberRole`]: a real-time reader takes
//! [`REAL_TIME_BUFFER_SAMPLES`] = 1 (latest value: with safe overflow a new sample replaces
//! an unread one, and a skipped sample shows as a gap in `seq`), the recorder takes the
//! service maximum. A recorder that falls more than the buffer behind loses its oldest
//! samples, never blocks the publisher, and detects the loss as a gap in `seq`.
//!
//! Each publisher preallocates `MAX_SUBSCRIBERS * (8192 + 2) + 2` chunks of shared memory
//! (iceoryx2's worst case), about 7 MB for the largest sample type.
//!
//! Event services (one per [`EventDirection`]) carry the wake-up of the `event` wait
//! strategy; iceoryx2's defaults apply (16 notifiers, 16 listeners, no deadline).
//!
//! # Stale resources
//!
//! A process killed with `kill -9` leaves its node and ports in the shared memory. iceoryx2
//! removes the resources of dead nodes when a node is created (its default configuration:
//! `cleanup_dead_nodes_on_creation`) and when a service is opened; [`IpcNode::new`] relies
//! on that, and [`IpcNode::cleanup_dead_nodes`] runs it again on request.

use core::fmt::Debug;
use core::marker::PhantomData;
use core::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::node::{
    Node, NodeBuilder, NodeCreationFailure, NodeListFailure, NodeState, NodeView,
};
use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::listener::ListenerWaitError;
use iceoryx2::port::notifier::NotifierNotifyError;
use iceoryx2::port::{LoanError, ReceiveError as IoxReceiveError, SendError};
use iceoryx2::prelude::{
    CallbackProgression, MessagingPattern, NodeName, SemanticStringError, ServiceName, ipc,
};
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use iceoryx2::service::service_name::ServiceNameError;
use iceoryx2::service::{Service as _, ServiceDetailsError};

use crate::names::{EventDirection, ServiceNames, Stream, StreamSample};

/// Subscriber buffer of the recorder, and the service's maximum subscriber buffer.
pub const RECORDER_BUFFER_SAMPLES: usize = 8192;
/// Subscriber buffer of a real-time reader: the newest sample only.
pub const REAL_TIME_BUFFER_SAMPLES: usize = 1;
/// Publishers per stream: the process that owns the stream, plus one for a tool.
pub const MAX_PUBLISHERS: usize = 2;
/// Subscribers per stream: plant, controller, recorder and one spare.
pub const MAX_SUBSCRIBERS: usize = 4;
/// Samples a publisher may have loaned at once.
pub const MAX_LOANED_SAMPLES: usize = 2;
/// Samples a subscriber may hold at once.
pub const MAX_BORROWED_SAMPLES: usize = 2;
/// History a late subscriber receives on connection.
pub const HISTORY_SAMPLES: usize = 0;

/// Attempts at opening or creating a service while another process creates, removes or
/// cleans it up at the same time, and the pause between attempts.
const SERVICE_ATTEMPTS: u32 = 20;
const SERVICE_RETRY_PAUSE: Duration = Duration::from_millis(5);

/// How a subscriber consumes its stream; sets its buffer size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SubscriberRole {
    /// A real-time loop that needs the newest sample: buffer [`REAL_TIME_BUFFER_SAMPLES`].
    RealTime,
    /// The recorder, which needs every sample: buffer [`RECORDER_BUFFER_SAMPLES`].
    Recorder,
}

impl SubscriberRole {
    /// The subscriber buffer of this role, in samples.
    pub const fn buffer_samples(self) -> usize {
        match self {
            SubscriberRole::RealTime => REAL_TIME_BUFFER_SAMPLES,
            SubscriberRole::Recorder => RECORDER_BUFFER_SAMPLES,
        }
    }
}

/// Failure to create an [`IpcNode`].
#[derive(Debug, thiserror::Error)]
pub enum NodeCreateError {
    /// The node name is not a valid iceoryx2 node name.
    #[error("invalid iceoryx2 node name `{name}`: {source}")]
    InvalidName {
        /// The rejected name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: SemanticStringError,
    },
    /// iceoryx2 could not create the node.
    #[error("cannot create iceoryx2 node `{name}`: {source}")]
    Node {
        /// The node name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: NodeCreationFailure,
    },
}

/// Failure to open or create a publish-subscribe service.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// The service name is not a valid iceoryx2 service name.
    #[error("invalid iceoryx2 service name `{service}`: {source}")]
    InvalidName {
        /// The rejected name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        source: ServiceNameError,
    },
    /// iceoryx2 could not open or create the publish-subscribe service.
    #[error("cannot open or create service `{service}` for {type_name}: {source}")]
    PublishSubscribe {
        /// The service name.
        service: String,
        /// The sample type of the service.
        type_name: &'static str,
        /// iceoryx2's reason.
        #[source]
        source: PublishSubscribeOpenOrCreateError,
    },
    /// iceoryx2 could not open or create the event service.
    #[error("cannot open or create event service `{service}`: {source}")]
    Event {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        source: EventOpenOrCreateError,
    },
}

/// Failure to create a [`Publisher`].
#[derive(Debug, thiserror::Error)]
pub enum PublisherCreateError {
    /// The service could not be opened or created.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// The port could not be created.
    #[error("cannot create a publisher on `{service}`: {source}")]
    Port {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        source: iceoryx2::port::publisher::PublisherCreateError,
    },
}

/// Failure to create a [`Subscriber`].
#[derive(Debug, thiserror::Error)]
pub enum SubscriberCreateError {
    /// The service could not be opened or created.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// The port could not be created.
    #[error("cannot create a subscriber on `{service}`: {source}")]
    Port {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        source: iceoryx2::port::subscriber::SubscriberCreateError,
    },
}

/// Failure to create a [`Notifier`] or a [`Listener`].
#[derive(Debug, thiserror::Error)]
pub enum EventPortCreateError {
    /// The event service could not be opened or created.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// The notifier could not be created.
    #[error("cannot create a notifier on `{service}`: {source}")]
    Notifier {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        source: iceoryx2::port::notifier::NotifierCreateError,
    },
    /// The listener could not be created.
    #[error("cannot create a listener on `{service}`: {source}")]
    Listener {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        source: iceoryx2::port::listener::ListenerCreateError,
    },
}

/// Failure to publish a sample. Holds no heap data: it is built on the real-time path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PublishError {
    /// No shared-memory chunk could be loaned.
    #[error("cannot loan a sample on stream {}: {source}", stream.name())]
    Loan {
        /// The stream.
        stream: Stream,
        /// iceoryx2's reason.
        #[source]
        source: LoanError,
    },
    /// The sample could not be delivered.
    #[error("cannot send a sample on stream {}: {source}", stream.name())]
    Send {
        /// The stream.
        stream: Stream,
        /// iceoryx2's reason.
        #[source]
        source: SendError,
    },
}

/// Failure to receive a sample. Holds no heap data: it is built on the real-time path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("cannot receive on stream {}: {source}", stream.name())]
pub struct ReceiveError {
    /// The stream.
    pub stream: Stream,
    /// iceoryx2's reason.
    #[source]
    pub source: IoxReceiveError,
}

/// Failure to notify. Holds no heap data: it is built on the real-time path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("cannot notify on event {}: {source}", direction.name())]
pub struct NotifyError {
    /// The event direction.
    pub direction: EventDirection,
    /// iceoryx2's reason.
    #[source]
    pub source: NotifierNotifyError,
}

/// Failure to wait on a listener. Holds no heap data: it is built on the real-time path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("cannot wait on event {}: {source:?}", direction.name())]
pub struct ListenError {
    /// The event direction.
    pub direction: EventDirection,
    /// iceoryx2's reason.
    pub source: ListenerWaitError,
}

/// Outcome of [`IpcNode::cleanup_dead_nodes`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed.
    pub cleaned: u64,
    /// Dead nodes whose resources could not be removed (permissions, or being removed by
    /// another process).
    pub failed: u64,
}

/// Failure to list the nodes on this machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("cannot list the iceoryx2 nodes: {source}")]
pub struct NodeListError {
    /// iceoryx2's reason.
    #[source]
    pub source: NodeListFailure,
}

/// A live process attached to a service of a run: its iceoryx2 node's name and pid.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct RunParticipant {
    /// The node name (the process's role: `plant`, `controller`, `recorder`, ...).
    pub node: String,
    /// The process id (0 when iceoryx2 cannot read the node's details).
    pub pid: i32,
}

impl core::fmt::Display for RunParticipant {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "node `{}` (pid {})", self.node, self.pid)
    }
}

/// Failure to look up the services of a run.
#[derive(Debug, Clone, thiserror::Error)]
#[error("cannot read the iceoryx2 service `{service}`: {source:?}")]
pub struct ServiceLookupError {
    /// The service name.
    pub service: String,
    /// iceoryx2's reason.
    pub source: ServiceDetailsError,
}

/// The live processes attached to any service of the run `names` (every stream and event
/// service), sorted, each once. Reads iceoryx2's service details: the caller needs no node
/// and creates nothing. Dead nodes (processes killed with their resources left behind) are
/// not listed: iceoryx2 removes them at the next node creation.
pub fn run_participants(names: &ServiceNames) -> Result<Vec<RunParticipant>, ServiceLookupError> {
    let config = Config::default();
    let services = Stream::ALL
        .iter()
        .map(|s| (names.stream(*s), MessagingPattern::PublishSubscribe))
        .chain(
            [
                EventDirection::PlantToController,
                EventDirection::ControllerToPlant,
            ]
            .iter()
            .map(|d| (names.event(*d), MessagingPattern::Event)),
        );
    let mut participants = Vec::new();
    for (service, pattern) in services {
        let lookup = |source| ServiceLookupError {
            service: service.clone(),
            source,
        };
        let Ok(name) = ServiceName::new(&service) else {
            continue;
        };
        let Some(details) = ipc::Service::details(&name, &config, pattern).map_err(lookup)? else {
            continue;
        };
        for state in details.dynamic_details.iter().flat_map(|d| &d.nodes) {
            if let NodeState::Alive(view) = state {
                participants.push(match view.details() {
                    Some(d) => RunParticipant {
                        node: d.name().as_str().to_owned(),
                        pid: d.process_id().value(),
                    },
                    None => RunParticipant {
                        node: String::from("?"),
                        pid: 0,
                    },
                });
            }
        }
    }
    participants.sort_unstable();
    participants.dedup();
    Ok(participants)
}

/// An iceoryx2 node of one process of a run, and the factory of its ports.
#[derive(Debug)]
pub struct IpcNode {
    node: Node<ipc::Service>,
    names: ServiceNames,
}

impl IpcNode {
    /// Creates the node `name` (e.g. `plant`) for the run `names`. iceoryx2 removes the
    /// resources of dead nodes (earlier runs killed with `kill -9`) while it creates the
    /// node. SIGINT and SIGTERM are caught by iceoryx2 and reported by
    /// [`IpcNode::termination_requested`].
    ///
    /// The node uses iceoryx2's built-in default configuration, never an `iceoryx2.toml` found
    /// on the machine: the QoS of this module is the only one in force.
    pub fn new(name: &str, names: ServiceNames) -> Result<Self, NodeCreateError> {
        let node_name = NodeName::new(name).map_err(|source| NodeCreateError::InvalidName {
            name: name.to_owned(),
            source,
        })?;
        let node = NodeBuilder::new()
            .config(&Config::default())
            .name(&node_name)
            .create::<ipc::Service>()
            .map_err(|source| NodeCreateError::Node {
                name: name.to_owned(),
                source,
            })?;
        Ok(Self { node, names })
    }

    /// The service names of the node's run.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// Whether SIGINT or SIGTERM was received. Reads a flag; no system call.
    pub fn termination_requested(&self) -> bool {
        self.node.wait(Duration::ZERO).is_err()
    }

    /// Removes the resources of every dead node on this machine now.
    pub fn cleanup_dead_nodes(&self) -> CleanupReport {
        let state = self.node.try_cleanup_dead_nodes();
        CleanupReport {
            cleaned: state.cleanups,
            failed: state.failed_cleanups,
        }
    }

    /// Process ids of the nodes on this machine that died without removing their resources
    /// (0 for a dead node whose details are unreadable).
    pub fn dead_node_pids(&self) -> Result<Vec<i32>, NodeListError> {
        let mut pids = Vec::new();
        Node::<ipc::Service>::list(self.node.config(), |state| {
            if let NodeState::Dead(view) = &state {
                pids.push(
                    view.details()
                        .as_ref()
                        .map_or(0, |d| d.process_id().value()),
                );
            }
            CallbackProgression::Continue
        })
        .map_err(|source| NodeListError { source })?;
        Ok(pids)
    }

    /// Opens or creates the service of `T`'s stream with the project's QoS.
    fn pub_sub_service<T: StreamSample>(
        &self,
    ) -> Result<(String, publish_subscribe::PortFactory<ipc::Service, T, ()>), ServiceError> {
        let service = self.names.stream(T::STREAM);
        let service_name =
            ServiceName::new(&service).map_err(|source| ServiceError::InvalidName {
                service: service.clone(),
                source,
            })?;
        let factory = retry_transient(
            || {
                self.node
                    .service_builder(&service_name)
                    .publish_subscribe::<T>()
                    .enable_safe_overflow(true)
                    .subscriber_max_buffer_size(RECORDER_BUFFER_SAMPLES)
                    .history_size(HISTORY_SAMPLES)
                    .max_publishers(MAX_PUBLISHERS)
                    .max_subscribers(MAX_SUBSCRIBERS)
                    .subscriber_max_borrowed_samples(MAX_BORROWED_SAMPLES)
                    .open_or_create()
            },
            is_transient_pub_sub,
        )
        .map_err(|source| ServiceError::PublishSubscribe {
            service: service.clone(),
            type_name: T::TYPE_NAME,
            source,
        })?;
        Ok((service, factory))
    }

    /// Opens or creates an event service.
    fn event_service(
        &self,
        direction: EventDirection,
    ) -> Result<(String, event::PortFactory<ipc::Service>), ServiceError> {
        let service = self.names.event(direction);
        let service_name =
            ServiceName::new(&service).map_err(|source| ServiceError::InvalidName {
                service: service.clone(),
                source,
            })?;
        let factory = retry_transient(
            || {
                self.node
                    .service_builder(&service_name)
                    .event()
                    .open_or_create()
            },
            is_transient_event,
        )
        .map_err(|source| ServiceError::Event {
            service: service.clone(),
            source,
        })?;
        Ok((service, factory))
    }

    /// A publisher of `T`'s stream. It never blocks: see the module's QoS table.
    pub fn publisher<T: StreamSample>(&self) -> Result<Publisher<T>, PublisherCreateError> {
        let (service, factory) = self.pub_sub_service::<T>()?;
        let port = factory
            .publisher_builder()
            .max_loaned_samples(MAX_LOANED_SAMPLES)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|source| PublisherCreateError::Port {
                service: service.clone(),
                source,
            })?;
        Ok(Publisher {
            port,
            factory,
            _sample: PhantomData,
        })
    }

    /// A subscriber of `T`'s stream with the buffer of `role`.
    pub fn subscriber<T: StreamSample>(
        &self,
        role: SubscriberRole,
    ) -> Result<Subscriber<T>, SubscriberCreateError> {
        let (service, factory) = self.pub_sub_service::<T>()?;
        let port = factory
            .subscriber_builder()
            .buffer_size(role.buffer_samples())
            .create()
            .map_err(|source| SubscriberCreateError::Port {
                service: service.clone(),
                source,
            })?;
        Ok(Subscriber { port, factory })
    }

    /// A notifier of the event service of `direction`.
    pub fn notifier(&self, direction: EventDirection) -> Result<Notifier, EventPortCreateError> {
        let (service, factory) = self.event_service(direction)?;
        let port = factory.notifier_builder().create().map_err(|source| {
            EventPortCreateError::Notifier {
                service: service.clone(),
                source,
            }
        })?;
        Ok(Notifier {
            port,
            factory,
            direction,
        })
    }

    /// A listener of the event service of `direction`.
    pub fn listener(&self, direction: EventDirection) -> Result<Listener, EventPortCreateError> {
        let (service, factory) = self.event_service(direction)?;
        let port = factory.listener_builder().create().map_err(|source| {
            EventPortCreateError::Listener {
                service: service.clone(),
                source,
            }
        })?;
        Ok(Listener {
            port,
            _factory: factory,
            direction,
        })
    }
}

fn is_transient_pub_sub(e: &PublishSubscribeOpenOrCreateError) -> bool {
    matches!(
        e,
        PublishSubscribeOpenOrCreateError::SystemInFlux
            | PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::IsMarkedForDestruction
            )
            | PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(
                PublishSubscribeCreateError::IsBeingCreatedByAnotherInstance
            )
    )
}

fn is_transient_event(e: &EventOpenOrCreateError) -> bool {
    matches!(
        e,
        EventOpenOrCreateError::SystemInFlux
            | EventOpenOrCreateError::EventOpenError(EventOpenError::IsMarkedForDestruction)
            | EventOpenOrCreateError::EventCreateError(
                EventCreateError::IsBeingCreatedByAnotherInstance
            )
    )
}

/// Calls `attempt` until it succeeds, fails with an error that `is_transient` rejects, or
/// [`SERVICE_ATTEMPTS`] attempts have failed.
fn retry_transient<V, E>(
    mut attempt: impl FnMut() -> Result<V, E>,
    is_transient: impl Fn(&E) -> bool,
) -> Result<V, E> {
    let mut attempts = 1;
    loop {
        match attempt() {
            Err(e) if attempts < SERVICE_ATTEMPTS && is_transient(&e) => {
                attempts += 1;
                std::thread::sleep(SERVICE_RETRY_PAUSE);
            }
            result => return result,
        }
    }
}

/// Publishes samples of `T` on its stream. Never blocks, never allocates after creation.
#[derive(Debug)]
pub struct Publisher<T: StreamSample> {
    port: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    factory: publish_subscribe::PortFactory<ipc::Service, T, ()>,
    _sample: PhantomData<T>,
}

impl<T: StreamSample> Publisher<T> {
    /// Writes `sample` into a loaned shared-memory chunk and delivers it to every connected
    /// subscriber. Returns the number of subscribers it was delivered to (a full buffer drops
    /// its oldest sample to take this one).
    pub fn publish(&self, sample: &T) -> Result<usize, PublishError> {
        let loan = self
            .port
            .loan_uninit()
            .map_err(|source| PublishError::Loan {
                stream: T::STREAM,
                source,
            })?;
        loan.write_payload(*sample)
            .send()
            .map_err(|source| PublishError::Send {
                stream: T::STREAM,
                source,
            })
    }

    /// Subscribers currently connected to the stream (all processes).
    pub fn subscriber_count(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }
}

/// A sample taken by [`Subscriber::receive_latest`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latest<T> {
    /// The newest sample that was waiting.
    pub sample: T,
    /// Older samples that were waiting too and were discarded.
    pub skipped: u64,
}

/// Receives samples of `T` from its stream, copying each out of the shared memory.
#[derive(Debug)]
pub struct Subscriber<T: StreamSample> {
    port: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    factory: publish_subscribe::PortFactory<ipc::Service, T, ()>,
}

impl<T: StreamSample> Subscriber<T> {
    /// The oldest waiting sample, if any.
    pub fn receive(&self) -> Result<Option<T>, ReceiveError> {
        match self.port.receive() {
            Ok(Some(sample)) => Ok(Some(*sample.payload())),
            Ok(None) => Ok(None),
            Err(source) => Err(ReceiveError {
                stream: T::STREAM,
                source,
            }),
        }
    }

    /// The newest waiting sample, if any, discarding (and counting) older ones.
    pub fn receive_latest(&self) -> Result<Option<Latest<T>>, ReceiveError> {
        let mut latest: Option<Latest<T>> = None;
        while let Some(sample) = self.receive()? {
            latest = Some(match latest {
                None => Latest { sample, skipped: 0 },
                Some(older) => Latest {
                    sample,
                    skipped: older.skipped + 1,
                },
            });
        }
        Ok(latest)
    }

    /// Publishers currently connected to the stream (all processes). Reads a counter in the
    /// service's shared memory: no system call, no allocation (6-16 ns on the 2-vCPU VM,
    /// where `getppid` costs 530-650 ns: `examples/event_variants.rs`).
    pub fn publisher_count(&self) -> usize {
        self.factory.dynamic_config().number_of_publishers()
    }

    /// The process ids of the stream's publishers (from their node ids), in iceoryx2's
    /// order; 0 for an id whose pid cannot be read. Allocates: not for the real-time path.
    pub fn publisher_pids(&self) -> Vec<i32> {
        let mut pids = Vec::new();
        self.factory.dynamic_config().list_publishers(|p| {
            pids.push(p.node_id.pid::<ipc::Service>().map_or(0, |pid| pid.value()));
            CallbackProgression::Continue
        });
        pids
    }
}

/// Signals an [`EventDirection`] (wakes the listeners of the `event` wait strategy).
#[derive(Debug)]
pub struct Notifier {
    port: iceoryx2::port::notifier::Notifier<ipc::Service>,
    factory: event::PortFactory<ipc::Service>,
    direction: EventDirection,
}

impl Notifier {
    /// Wakes every listener; returns how many were notified.
    pub fn notify(&self) -> Result<usize, NotifyError> {
        self.port.notify().map_err(|source| NotifyError {
            direction: self.direction,
            source,
        })
    }

    /// Listeners currently connected to the event service.
    pub fn listener_count(&self) -> usize {
        self.factory.dynamic_config().number_of_listeners()
    }
}

/// Waits for notifications of an [`EventDirection`].
#[derive(Debug)]
pub struct Listener {
    port: iceoryx2::port::listener::Listener<ipc::Service>,
    _factory: event::PortFactory<ipc::Service>,
    direction: EventDirection,
}

impl Listener {
    /// Blocks until a notification arrives or `timeout` has passed; consumes every pending
    /// notification. Returns whether one had arrived.
    pub fn timed_wait(&self, timeout: Duration) -> Result<bool, ListenError> {
        self.port
            .timed_wait(|_| {}, timeout)
            .map(|count| count > 0)
            .map_err(|source| ListenError {
                direction: self.direction,
                source,
            })
    }

    /// Consumes every pending notification without blocking. Returns whether there was one.
    pub fn try_wait(&self) -> Result<bool, ListenError> {
        self.port
            .try_wait(|_| {})
            .map(|count| count > 0)
            .map_err(|source| ListenError {
                direction: self.direction,
                source,
            })
    }
}
