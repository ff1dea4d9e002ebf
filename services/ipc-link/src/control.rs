//! Control services: an iceoryx2 request-response service plus two event services, so the
//! server sleeps in its stage's WaitSet until a request arrives (event service `<name>`) and a
//! client sleeps until a reply is there (event service `<name>/reply`): no polling on either
//! side. A request is held (no copy, in shared memory) until the server replies, which may be
//! many frames later (a model load); the server never blocks on a client.

use core::fmt::Debug;
use core::ops::Deref;
use core::time::Duration;

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, request_response};
use ipc_types::{ZeroCopySend, Zeroable};

use crate::error::LinkError;
use crate::event_loop::Wakeable;
use crate::link::Ipc;

type Srv = ipc::Service;

/// Requests one client may have outstanding; a client that sends more gets a loan error.
pub const MAX_ACTIVE_REQUESTS_PER_CLIENT: usize = 4;
/// Control clients at the same time (a test or tool each).
pub const MAX_CONTROL_CLIENTS: usize = 4;

/// What a control message must be: plain `repr(C)` data, zeroable in place, copyable out.
pub trait ControlMessage: Debug + ZeroCopySend + Zeroable + Copy + 'static {}
impl<T: Debug + ZeroCopySend + Zeroable + Copy + 'static> ControlMessage for T {}

fn reply_event_name(name: &str) -> String {
    format!("{name}/reply")
}

impl Ipc {
    fn request_response<Req: ControlMessage, Resp: ControlMessage>(
        &self,
        name: &str,
    ) -> Result<request_response::PortFactory<Srv, Req, (), Resp, ()>, LinkError> {
        let s = self.settings();
        self.node()
            .service_builder(&Self::service_name(name)?)
            .request_response::<Req, Resp>()
            // a request or a reply is never overwritten: a full queue is an error the sender sees
            .enable_safe_overflow_for_requests(false)
            .enable_safe_overflow_for_responses(false)
            .max_active_requests_per_client(MAX_ACTIVE_REQUESTS_PER_CLIENT)
            .max_response_buffer_size(1)
            .max_servers(1)
            .max_clients(MAX_CONTROL_CLIENTS)
            .max_nodes(s.max_nodes)
            .open_or_create()
            .map_err(|e| LinkError::service(name, "open request-response service", e))
    }

    fn control_event(&self, name: &str) -> Result<event::PortFactory<Srv>, LinkError> {
        self.node()
            .service_builder(&Self::service_name(name)?)
            .event()
            .max_notifiers(MAX_CONTROL_CLIENTS + 1)
            .max_listeners(MAX_CONTROL_CLIENTS + 1)
            .max_nodes(self.settings().max_nodes)
            .open_or_create()
            .map_err(|e| LinkError::service(name, "open event service", e))
    }

    /// The serving end of control service `name` (one per service).
    pub fn control_server<Req: ControlMessage, Resp: ControlMessage>(
        &self,
        name: &str,
    ) -> Result<ControlServer<Req, Resp>, LinkError> {
        let service = self.request_response::<Req, Resp>(name)?;
        let server = service
            .server_builder()
            .max_loaned_responses_per_request(1)
            .create()
            .map_err(|e| LinkError::service(name, "create server", e))?;
        let requests = self.control_event(name)?;
        let listener = requests
            .listener_builder()
            .create()
            .map_err(|e| LinkError::service(name, "create listener", e))?;
        let reply_name = reply_event_name(name);
        let replies = self.control_event(&reply_name)?;
        let notifier = replies
            .notifier_builder()
            .create()
            .map_err(|e| LinkError::service(&reply_name, "create notifier", e))?;
        Ok(ControlServer {
            name: name.to_string(),
            _service: service,
            server,
            _requests: requests,
            listener,
            _replies: replies,
            notifier,
        })
    }

    /// A client of control service `name`.
    pub fn control_client<Req: ControlMessage, Resp: ControlMessage>(
        &self,
        name: &str,
    ) -> Result<ControlClient<Req, Resp>, LinkError> {
        let service = self.request_response::<Req, Resp>(name)?;
        let client = service
            .client_builder()
            .max_active_requests(MAX_ACTIVE_REQUESTS_PER_CLIENT)
            .create()
            .map_err(|e| LinkError::service(name, "create client", e))?;
        let requests = self.control_event(name)?;
        let notifier = requests
            .notifier_builder()
            .create()
            .map_err(|e| LinkError::service(name, "create notifier", e))?;
        let reply_name = reply_event_name(name);
        let replies = self.control_event(&reply_name)?;
        let listener = replies
            .listener_builder()
            .create()
            .map_err(|e| LinkError::service(&reply_name, "create listener", e))?;
        Ok(ControlClient {
            name: name.to_string(),
            service,
            client,
            _requests: requests,
            notifier,
            _replies: replies,
            listener,
        })
    }
}

/// The serving end of a control service. Attach it to [`crate::run_event_loop`] to wake on
/// requests; take them with [`ControlServer::take`], answer with [`ControlServer::reply`].
pub struct ControlServer<Req: ControlMessage, Resp: ControlMessage> {
    name: String,
    _service: request_response::PortFactory<Srv, Req, (), Resp, ()>,
    server: Server<Srv, Req, (), Resp, ()>,
    _requests: event::PortFactory<Srv>,
    listener: Listener<Srv>,
    _replies: event::PortFactory<Srv>,
    notifier: Notifier<Srv>,
}

/// A received request, held in shared memory until it is answered (or dropped: the client
/// then sees no reply and that the server let go).
pub struct HeldRequest<Req: ControlMessage, Resp: ControlMessage> {
    active: ActiveRequest<Srv, Req, (), Resp, ()>,
}

impl<Req: ControlMessage, Resp: ControlMessage> Deref for HeldRequest<Req, Resp> {
    type Target = Req;
    fn deref(&self) -> &Req {
        self.active.payload()
    }
}

impl<Req: ControlMessage, Resp: ControlMessage> HeldRequest<Req, Resp> {
    /// Whether the client still waits for the reply.
    pub fn client_connected(&self) -> bool {
        self.active.is_connected()
    }
}

impl<Req: ControlMessage, Resp: ControlMessage> ControlServer<Req, Resp> {
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Consumes the pending wake-ups (before taking requests).
    pub fn consume_events(&self) -> Result<(), LinkError> {
        self.listener
            .try_wait(|_| {})
            .map_err(|e| LinkError::service(&self.name, "consume events", e))?;
        Ok(())
    }

    /// The next waiting request, if any. Never blocks.
    pub fn take(&self) -> Result<Option<HeldRequest<Req, Resp>>, LinkError> {
        let active = self
            .server
            .receive()
            .map_err(|e| LinkError::service(&self.name, "receive request", e))?;
        Ok(active.map(|active| HeldRequest { active }))
    }

    /// Answers `request`: a zeroed response in shared memory, filled by `fill`, sent, and the
    /// clients woken. A client that has gone is not an error (`Ok(false)`).
    pub fn reply(
        &self,
        request: HeldRequest<Req, Resp>,
        fill: impl FnOnce(&mut Resp),
    ) -> Result<bool, LinkError> {
        if !request.active.is_connected() {
            return Ok(false);
        }
        let mut uninit = request
            .active
            .loan_uninit()
            .map_err(|e| LinkError::service(&self.name, "loan response", e))?;
        fill(ipc_types::zeroed_in_place(uninit.payload_mut()));
        // SAFETY: zeroed_in_place initialised every byte, and all-zero is a valid Resp.
        let response = unsafe { uninit.assume_init() };
        response
            .send()
            .map_err(|e| LinkError::service(&self.name, "send response", e))?;
        self.notifier
            .notify()
            .map_err(|e| LinkError::service(&self.name, "notify reply", e))?;
        Ok(true)
    }
}

impl<Req: ControlMessage, Resp: ControlMessage> Wakeable for ControlServer<Req, Resp> {
    fn wake_listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }
}

/// A client of a control service.
pub struct ControlClient<Req: ControlMessage, Resp: ControlMessage> {
    name: String,
    service: request_response::PortFactory<Srv, Req, (), Resp, ()>,
    client: Client<Srv, Req, (), Resp, ()>,
    _requests: event::PortFactory<Srv>,
    notifier: Notifier<Srv>,
    _replies: event::PortFactory<Srv>,
    listener: Listener<Srv>,
}

/// A sent request whose reply has not been taken yet.
pub struct PendingReply<Req: ControlMessage, Resp: ControlMessage> {
    pending: PendingResponse<Srv, Req, (), Resp, ()>,
    name: String,
}

impl<Req: ControlMessage, Resp: ControlMessage> PendingReply<Req, Resp> {
    /// The reply, copied out, once it is there. Never blocks.
    pub fn try_take(&self) -> Result<Option<Resp>, LinkError> {
        let response = self
            .pending
            .receive()
            .map_err(|e| LinkError::service(&self.name, "receive response", e))?;
        Ok(response.map(|r| *r.payload()))
    }

    /// Whether a server still holds the request (false: no reply will come).
    pub fn server_connected(&self) -> bool {
        self.pending.is_connected()
    }
}

impl<Req: ControlMessage, Resp: ControlMessage> ControlClient<Req, Resp> {
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Servers of this service now (0: the stage is not up).
    pub fn server_count(&self) -> usize {
        self.service.dynamic_config().number_of_servers()
    }

    /// Sends a request written in place (zeroed, then `fill`) and wakes the server.
    pub fn send(&self, fill: impl FnOnce(&mut Req)) -> Result<PendingReply<Req, Resp>, LinkError> {
        let mut uninit = self
            .client
            .loan_uninit()
            .map_err(|e| LinkError::service(&self.name, "loan request", e))?;
        fill(ipc_types::zeroed_in_place(uninit.payload_mut()));
        // SAFETY: zeroed_in_place initialised every byte, and all-zero is a valid Req.
        let request = unsafe { uninit.assume_init() };
        let pending = request
            .send()
            .map_err(|e| LinkError::service(&self.name, "send request", e))?;
        self.notifier
            .notify()
            .map_err(|e| LinkError::service(&self.name, "notify request", e))?;
        Ok(PendingReply {
            pending,
            name: self.name.clone(),
        })
    }

    /// Waits (sleeping on the reply event) at most `timeout` for the reply to `pending`.
    pub fn wait(
        &self,
        pending: &PendingReply<Req, Resp>,
        timeout: Duration,
    ) -> Result<Resp, LinkError> {
        let give_up = std::time::Instant::now() + timeout;
        loop {
            if let Some(r) = pending.try_take()? {
                return Ok(r);
            }
            if !pending.server_connected() {
                return Err(LinkError::service_stated(
                    &self.name,
                    "wait for reply",
                    "the server let go of the request without a reply",
                ));
            }
            let left = give_up.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return Err(LinkError::service_stated(
                    &self.name,
                    "wait for reply",
                    format!("no reply within {timeout:?}"),
                ));
            }
            // other clients' replies wake this listener too; the loop checks ours again
            self.listener
                .timed_wait(|_| {}, left)
                .map_err(|e| LinkError::service(&self.name, "wait for reply", e))?;
        }
    }

    /// [`ControlClient::send`] then [`ControlClient::wait`].
    pub fn call(&self, fill: impl FnOnce(&mut Req), timeout: Duration) -> Result<Resp, LinkError> {
        let pending = self.send(fill)?;
        self.wait(&pending, timeout)
    }

    /// Consumes the pending reply wake-ups (a client in a [`crate::run_event_loop`]).
    pub fn consume_events(&self) -> Result<(), LinkError> {
        self.listener
            .try_wait(|_| {})
            .map_err(|e| LinkError::service(&self.name, "consume events", e))?;
        Ok(())
    }
}

impl<Req: ControlMessage, Resp: ControlMessage> Wakeable for ControlClient<Req, Resp> {
    fn wake_listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }
}
