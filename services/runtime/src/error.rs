//! What can fail in the runtime: one variant per iceoryx2 operation, each
//! carrying iceoryx2's own error as its source.

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::ListenerCreateError;
use iceoryx2::port::notifier::NotifierCreateError;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::{LoanError, SendError};
use iceoryx2::prelude::SemanticStringError;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::service_name::ServiceNameError;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError};

/// Failures of the runtime.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RuntimeError {
    /// The pipeline instance name is missing or unusable.
    #[error("{0}")]
    Instance(String),
    /// A setting is out of its range.
    #[error("{0}")]
    Config(String),
    /// A node name (`<instance>-<service>`) is not a valid iceoryx2 node name.
    #[error("`{name}` is not a valid iceoryx2 node name")]
    NodeName {
        /// The name.
        name: String,
        /// Why iceoryx2 refused it.
        #[source]
        source: SemanticStringError,
    },
    /// The node could not be created.
    #[error("creating the iceoryx2 node `{name}`")]
    Node {
        /// Node name.
        name: String,
        /// iceoryx2's error.
        #[source]
        source: NodeCreationFailure,
    },
    /// A port name is not a valid iceoryx2 port name.
    #[error("`{name}` is not a valid iceoryx2 port name")]
    PortName {
        /// The name.
        name: String,
        /// Why iceoryx2 refused it.
        #[source]
        source: SemanticStringError,
    },
    /// A topic's service name (`<instance>/<topic>`) is not a valid iceoryx2 service name.
    #[error("`{name}` is not a valid iceoryx2 service name")]
    ServiceName {
        /// The name.
        name: String,
        /// Why iceoryx2 refused it.
        #[source]
        source: ServiceNameError,
    },
    /// A topic's publish-subscribe service could not be opened or created
    /// (for instance, another pipeline built with other payload types holds
    /// the name).
    #[error("opening the publish-subscribe service `{name}`")]
    PubSubService {
        /// Service name.
        name: String,
        /// iceoryx2's error.
        #[source]
        source: PublishSubscribeOpenOrCreateError,
    },
    /// A topic's event service (its wake-ups) could not be opened or created.
    #[error("opening the event service `{name}`")]
    EventService {
        /// Service name.
        name: String,
        /// iceoryx2's error.
        #[source]
        source: EventOpenOrCreateError,
    },
    /// A topic's publisher could not be created.
    #[error("creating a publisher on `{topic}`")]
    Publisher {
        /// Topic.
        topic: &'static str,
        /// iceoryx2's error.
        #[source]
        source: PublisherCreateError,
    },
    /// A topic's notifier (the publisher's wake-up end) could not be created.
    #[error("creating a notifier on `{topic}`")]
    Notifier {
        /// Topic.
        topic: &'static str,
        /// iceoryx2's error.
        #[source]
        source: NotifierCreateError,
    },
    /// A topic's subscriber could not be created.
    #[error("creating a subscriber on `{topic}`")]
    Subscriber {
        /// Topic.
        topic: &'static str,
        /// iceoryx2's error.
        #[source]
        source: SubscriberCreateError,
    },
    /// A topic's listener (the subscriber's wake-up end) could not be created.
    #[error("creating a listener on `{topic}`")]
    Listener {
        /// Topic.
        topic: &'static str,
        /// iceoryx2's error.
        #[source]
        source: ListenerCreateError,
    },
    /// No sample could be loaned to write the next one in.
    #[error("loaning sample {seq} on `{topic}`")]
    Loan {
        /// Topic.
        topic: &'static str,
        /// The sample's sequence number.
        seq: u64,
        /// iceoryx2's error.
        #[source]
        source: LoanError,
    },
    /// A written sample could not be sent.
    #[error("sending sample {seq} on `{topic}`")]
    Send {
        /// Topic.
        topic: &'static str,
        /// The sample's sequence number.
        seq: u64,
        /// iceoryx2's error.
        #[source]
        source: SendError,
    },
    /// The WaitSet of the service loop could not be created.
    #[error("creating the waitset")]
    WaitSetCreate {
        /// iceoryx2's error.
        #[source]
        source: WaitSetCreateError,
    },
    /// A listener or the loop's tick could not be attached to the WaitSet.
    #[error("attaching to the waitset")]
    WaitSetAttach {
        /// iceoryx2's error.
        #[source]
        source: WaitSetAttachmentError,
    },
    /// Waiting in the WaitSet failed.
    #[error("waiting in the waitset")]
    WaitSet {
        /// iceoryx2's error.
        #[source]
        source: WaitSetRunError,
    },
    /// A service's downstream did not subscribe to one of its output topics
    /// in time (or a signal arrived first), so nothing was sent.
    #[error(
        "the subscribers of `{topic}` did not appear within {waited_s} s ({found} of {wanted}, or a signal arrived)"
    )]
    NoSubscribers {
        /// Topic.
        topic: &'static str,
        /// Subscribers waited for.
        wanted: usize,
        /// Subscribers there when the wait ended.
        found: usize,
        /// How long it waited, seconds.
        waited_s: u64,
    },
    /// The service's report could not be written.
    #[error("writing the report {path}")]
    Report {
        /// Where it was to go.
        path: std::path::PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
}
