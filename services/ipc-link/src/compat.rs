//! What a link's services must offer, and the one-line explanation when a service of the same
//! name already exists with less (another process created it first, with other settings).
//!
//! iceoryx2 lets the first process that opens a service name create it with its settings;
//! everyone after opens it and, for each setting it names explicitly, checks that the service
//! offers at least that much (buffer size, borrowed samples, history, publishers, subscribers,
//! nodes) or exactly that (safe overflow). A setting the opener leaves unnamed is not checked.
//! So a foreign client that opens `emoe/safe_trajectory` first with smaller values decides the
//! service for everybody, and the stages' open fails with `DoesNotSupportRequested...`. The
//! link layer turns that into [`LinkError::Incompatible`]: which values differ, which live
//! processes hold the service, and the settings to open it with.

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::static_config::publish_subscribe::StaticConfig as PubSubConfig;

use crate::error::LinkError;

type Srv = ipc::Service;

/// The settings every opener of one publish-subscribe link names (ipc-link's own ports and the
/// recipe in `docs/outside-clients.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct PubSubNeeds {
    pub buffer: usize,
    pub borrowed: usize,
    pub history: usize,
    pub subscribers: usize,
    pub publishers: usize,
    pub nodes: usize,
}

impl PubSubNeeds {
    /// The values of `existing` that fall short of these needs, as `key found (needs ..)`.
    pub(crate) fn shortfalls(&self, existing: &PubSubConfig) -> Vec<String> {
        let mut out = Vec::new();
        if existing.has_safe_overflow() {
            out.push("enable_safe_overflow true (needs false: no frame may be overwritten)".into());
        }
        for (key, found, needed) in [
            (
                "subscriber_max_buffer_size",
                existing.subscriber_max_buffer_size(),
                self.buffer,
            ),
            (
                "subscriber_max_borrowed_samples",
                existing.subscriber_max_borrowed_samples(),
                self.borrowed,
            ),
            ("history_size", existing.history_size(), self.history),
            (
                "max_subscribers",
                existing.max_subscribers(),
                self.subscribers,
            ),
            ("max_publishers", existing.max_publishers(), self.publishers),
            ("max_nodes", existing.max_nodes(), self.nodes),
        ] {
            if found < needed {
                out.push(format!("{key} {found} (needs >= {needed})"));
            }
        }
        out
    }

    /// The builder calls that open the link compatibly, for the error's remedy.
    pub(crate) fn recipe(&self) -> String {
        format!(
            "enable_safe_overflow(false), subscriber_max_buffer_size({}), \
             subscriber_max_borrowed_samples({}), history_size({}), max_subscribers({}), \
             max_publishers({}), max_nodes({})",
            self.buffer, self.borrowed, self.history, self.subscribers, self.publishers, self.nodes
        )
    }
}

/// Whether an open-or-create failure means "the service exists with other settings or another
/// payload type" (as opposed to a missing permission, a corrupt segment, ...).
pub(crate) fn is_pubsub_mismatch(e: &PublishSubscribeOpenOrCreateError) -> bool {
    use PublishSubscribeOpenError as E;
    matches!(
        e,
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            E::DoesNotSupportRequestedMinBufferSize
                | E::DoesNotSupportRequestedMinHistorySize
                | E::DoesNotSupportRequestedMinSubscriberBorrowedSamples
                | E::DoesNotSupportRequestedAmountOfPublishers
                | E::DoesNotSupportRequestedAmountOfSubscribers
                | E::DoesNotSupportRequestedAmountOfNodes
                | E::IncompatibleOverflowBehavior
                | E::IncompatibleTypes
                | E::IncompatibleAttributes
                | E::IncompatibleMessagingPattern
        )
    )
}

/// Whether an event open-or-create failure means "the event service exists with less".
pub(crate) fn is_event_mismatch(e: &EventOpenOrCreateError) -> bool {
    use EventOpenError as E;
    matches!(
        e,
        EventOpenOrCreateError::EventOpenError(
            E::DoesNotSupportRequestedAmountOfNotifiers
                | E::DoesNotSupportRequestedAmountOfListeners
                | E::DoesNotSupportRequestedAmountOfNodes
                | E::DoesNotSupportRequestedMaxEventId
                | E::IncompatibleMessagingPattern
                | E::IncompatibleAttributes
                | E::IncompatibleDeadline
                | E::IncompatibleNotifierCreatedEvent
                | E::IncompatibleNotifierDroppedEvent
                | E::IncompatibleNotifierDeadEvent
        )
    )
}

/// The processes other than `own` that hold a service open, as `"name" (executable)`, dead
/// ones marked.
pub(crate) fn holders<F: PortFactory<Service = Srv>>(
    service: &F,
    own: &iceoryx2::identifiers::UniqueNodeId,
) -> String {
    let mut names = Vec::new();
    let _ = service.nodes(|state| {
        let describe = |details: &Option<iceoryx2::node::NodeDetails>| match details {
            Some(d) if d.name().as_str().is_empty() => {
                format!("an unnamed node ({})", d.executable())
            }
            Some(d) => format!("node \"{}\" ({})", d.name().as_str(), d.executable()),
            None => "a node without details".to_string(),
        };
        match state {
            NodeState::Alive(view) if view.id() == own => {}
            NodeState::Alive(view) => names.push(describe(view.details())),
            NodeState::Dead(view) => names.push(format!("{} (dead)", describe(view.details()))),
            NodeState::Inaccessible(id) | NodeState::Undefined(id) => {
                names.push(format!("node {id:?} (not inspectable)"))
            }
        }
        CallbackProgression::Continue
    });
    if names.is_empty() {
        "no live process".into()
    } else {
        names.join(", ")
    }
}

/// The one-line refusal for a publish-subscribe link whose existing service cannot be used.
pub(crate) fn incompatible_pubsub(
    name: &str,
    shortfalls: Vec<String>,
    holders: String,
    needs: &PubSubNeeds,
    iceoryx2_error: String,
) -> LinkError {
    let found = if shortfalls.is_empty() {
        // the settings were fine: another payload type (a client built for another contract)
        // or other attributes
        iceoryx2_error
    } else {
        shortfalls.join(", ")
    };
    LinkError::Incompatible {
        service: name.to_string(),
        found,
        holders,
        remedy: format!(
            "stop them and open the service with {} and the contract's payload type \
             (docs/outside-clients.md; config/iceoryx2.toml's defaults are these values)",
            needs.recipe()
        ),
    }
}
