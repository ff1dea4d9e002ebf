//! Errors of the link layer: one enum, each variant naming the service and the iceoryx2
//! operation that failed, so a stage's log line says which link broke and why.

use std::error::Error;

/// What lies under a [`LinkError`]: the iceoryx2 error itself (its type kept: a caller can
/// downcast it, and its own sources follow), or the link layer's own account where it decided
/// ([`Stated`]: a timeout, a count, a limit).
pub type Cause = Box<dyn Error + Send + Sync + 'static>;

/// A cause the link layer states itself rather than one iceoryx2 returned.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Stated(pub String);

/// What went wrong on a link. The message names the service and the operation; the cause is the
/// error's [`source`](Error::source), so `{e}` is one short line and a report of the chain
/// (anyhow's, or [`LinkError::chain`]) adds why.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// planner.toml's `[ipc]` or the iceoryx2 config file: our own reading of them.
    #[error("iceoryx2 config {path}: {reason}")]
    Config { path: String, reason: String },
    #[error("invalid {what} {value:?}")]
    InvalidName {
        what: &'static str,
        value: String,
        #[source]
        source: Cause,
    },
    #[error("iceoryx2 node {node:?}: {op} failed")]
    Node {
        node: String,
        op: &'static str,
        #[source]
        source: Cause,
    },
    #[error("service {service:?}: {op} failed")]
    Service {
        service: String,
        op: &'static str,
        #[source]
        source: Cause,
    },
    /// A service of this name exists with settings (or a payload type) the link cannot use,
    /// held by a live process: one line with what differs, who holds it and what to do.
    #[error(
        "service {service:?} exists with settings the pipeline cannot use: {found}; it is held \
         by {holders}: {remedy}"
    )]
    Incompatible {
        service: String,
        found: String,
        holders: String,
        remedy: String,
    },
    #[error("WaitSet: {op} failed")]
    WaitSet {
        op: &'static str,
        #[source]
        source: Cause,
    },
    #[error("{0}")]
    Handler(String),
}

impl LinkError {
    /// `op` on `service` failed with the iceoryx2 error `e`.
    pub(crate) fn service(
        service: &str,
        op: &'static str,
        e: impl Error + Send + Sync + 'static,
    ) -> Self {
        LinkError::Service {
            service: service.to_string(),
            op,
            source: Box::new(e),
        }
    }

    /// `op` on `service` failed for a reason the link layer states itself.
    pub(crate) fn service_stated(
        service: &str,
        op: &'static str,
        why: impl core::fmt::Display,
    ) -> Self {
        LinkError::Service {
            service: service.to_string(),
            op,
            source: Box::new(Stated(why.to_string())),
        }
    }

    /// `op` on the node (or domain) `node` failed with `e`.
    pub(crate) fn node(
        node: impl Into<String>,
        op: &'static str,
        e: impl Error + Send + Sync + 'static,
    ) -> Self {
        LinkError::Node {
            node: node.into(),
            op,
            source: Box::new(e),
        }
    }

    /// The WaitSet's `op` failed with `e`.
    pub(crate) fn waitset(op: &'static str, e: impl Error + Send + Sync + 'static) -> Self {
        LinkError::WaitSet {
            op,
            source: Box::new(e),
        }
    }

    /// An error raised by a caller's handler inside [`crate::run_event_loop`].
    pub fn handler(message: impl core::fmt::Display) -> Self {
        LinkError::Handler(message.to_string())
    }

    /// The message and every cause under it, `": "`-separated: what a log line should carry.
    pub fn chain(&self) -> String {
        let mut out = self.to_string();
        let mut next = self.source();
        while let Some(e) = next {
            out.push_str(": ");
            out.push_str(&e.to_string());
            next = e.source();
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("the shared memory is full")]
    struct Full;

    #[test]
    fn the_cause_is_kept_typed_and_in_the_chain() {
        let e = LinkError::service("emoe/plan", "loan", Full);
        assert_eq!(e.to_string(), "service \"emoe/plan\": loan failed");
        assert_eq!(
            e.chain(),
            "service \"emoe/plan\": loan failed: the shared memory is full"
        );
        let cause = e.source().expect("a source");
        assert!(cause.downcast_ref::<Full>().is_some());
        let stated = LinkError::service_stated("emoe/plan", "send", "reached 1 of 2");
        assert!(
            stated
                .source()
                .is_some_and(|c| c.downcast_ref::<Stated>().is_some())
        );
        assert_eq!(
            stated.chain(),
            "service \"emoe/plan\": send failed: reached 1 of 2"
        );
    }
}
