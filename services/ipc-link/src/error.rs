//! Errors of the link layer: one enum, each variant naming the service and the iceoryx2
//! operation that failed, so a stage's log line says which link broke and why.

/// What went wrong on a link. The iceoryx2 error is kept as text: its types are many and
/// differ per operation, and no caller here recovers from them differently.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("iceoryx2 config {path}: {reason}")]
    Config { path: String, reason: String },
    #[error("invalid {what} {value:?}: {reason}")]
    InvalidName {
        what: &'static str,
        value: String,
        reason: String,
    },
    #[error("creating the iceoryx2 node {node:?} failed: {reason}")]
    Node { node: String, reason: String },
    #[error("service {service:?}: {op} failed: {reason}")]
    Service {
        service: String,
        op: &'static str,
        reason: String,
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
    #[error("WaitSet: {op} failed: {reason}")]
    WaitSet { op: &'static str, reason: String },
    #[error("{0}")]
    Handler(String),
}

impl LinkError {
    pub(crate) fn service(service: &str, op: &'static str, reason: impl core::fmt::Debug) -> Self {
        LinkError::Service {
            service: service.to_string(),
            op,
            reason: format!("{reason:?}"),
        }
    }

    /// An error raised by a caller's handler inside [`crate::run_event_loop`].
    pub fn handler(message: impl core::fmt::Display) -> Self {
        LinkError::Handler(message.to_string())
    }
}
