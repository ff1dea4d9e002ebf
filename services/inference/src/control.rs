//! The stage's control service: a client asks the running stage to load a model ("load the model
//! at PATH") or for its status. A load goes through the same side-thread load and validation as
//! a rename ([`ModelSlot::request_load`]) and swaps between two frames; the reply comes when
//! the verdict is in: accepted, with the new version and the last frame the old model answered,
//! or refused with the same refusal kind a rename would log. Bad requests get an error reply at
//! once, are counted and logged; nothing here panics on what a client sends.
//!
//! [`Control`] is the logic, free of iceoryx2 (unit-tested on its own); [`ControlService`] puts
//! it on an [`ipc_link::ControlServer`] that the stage polls between frames, never blocking.

use std::path::{Path, PathBuf};

use ipc_link::{ControlServer, HeldRequest, Ipc, LinkError};
use ipc_types::{
    ControlCommand, ControlErrorKind, ControlRequest, ControlRequestError, ControlResponse,
    ControlStatus, PlanCandidates, contract_hash, flags, validate_control_request,
};

use crate::error::LoadError;
use crate::hotswap::{LoadId, ModelSlot, SwapEvent};

/// Where the stage is in its stream of frames: the last frame it answered and how many.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameMark {
    pub last_frame_id: u64,
    pub frames: u64,
}

/// Writes the answer to a frame the stage does not run the model on (invalid input, past its
/// deadline, superseded by a newer frame): the input's header, flag
/// [`flags::INFERENCE_SKIPPED`], no candidates. `out` must be zeroed (a `loan_zeroed` sample).
pub fn mark_skipped(out: &mut PlanCandidates, input: &ipc_types::Header) {
    out.header = *input;
    out.header.flags |= flags::INFERENCE_SKIPPED;
    out.candidate_count = 0;
}

/// Why a control request was not carried out. [`ControlError::kind`] is the code its reply
/// carries; everything but [`ControlError::Refused`] is a bad request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    #[error("bad request: {0}")]
    BadRequest(#[from] ControlRequestError),
    #[error("no file at {path}")]
    NotFound { path: String },
    #[error("another requested load ({path}) is still being validated")]
    Busy { path: String },
    #[error("the model loader thread has stopped")]
    LoaderGone,
    #[error("{0}")]
    Refused(LoadError),
}

impl ControlError {
    pub fn kind(&self) -> ControlErrorKind {
        match self {
            ControlError::BadRequest(e) => e.kind(),
            ControlError::NotFound { .. } => ControlErrorKind::NotFound,
            ControlError::Busy { .. } => ControlErrorKind::Busy,
            ControlError::LoaderGone => ControlErrorKind::ModelRuntime,
            ControlError::Refused(e) => e.kind(),
        }
    }

    fn status(&self) -> ControlStatus {
        match self {
            ControlError::Refused(_) | ControlError::LoaderGone => ControlStatus::Refused,
            _ => ControlStatus::BadRequest,
        }
    }
}

/// What a request came to.
#[derive(Debug, Clone, PartialEq)]
pub enum ControlOutcome {
    Status,
    /// The model at `path` serves every frame after `last_old_frame_id`.
    Swapped {
        old_version: String,
        new_version: String,
        path: PathBuf,
        last_old_frame_id: u64,
    },
}

/// One reply, before it is written into a [`ControlResponse`].
#[derive(Debug, Clone, PartialEq)]
pub struct ControlReply {
    /// The request's kind as received (echoed).
    pub kind: u32,
    pub result: Result<ControlOutcome, ControlError>,
}

#[derive(Debug)]
struct PendingLoad {
    id: LoadId,
    kind: u32,
    path: String,
}

/// The control logic: turns requests into replies or model loads, and swap events into the
/// replies of the loads. One requested load at a time (another request meanwhile is `Busy`);
/// renames go on as before and are only counted.
#[derive(Debug, Default)]
pub struct Control {
    pending: Option<PendingLoad>,
    bad_requests: u64,
}

impl Control {
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether a requested load is being validated (its reply is still to come).
    pub fn load_in_flight(&self) -> bool {
        self.pending.is_some()
    }

    /// Bad requests since start.
    pub fn bad_requests(&self) -> u64 {
        self.bad_requests
    }

    fn bad(&mut self, kind: u32, error: ControlError) -> Option<ControlReply> {
        self.bad_requests += 1;
        tracing::warn!(
            stage = "inference",
            kind,
            error_kind = %error.kind(),
            %error,
            bad_requests = self.bad_requests,
            "control request refused"
        );
        Some(ControlReply {
            kind,
            result: Err(error),
        })
    }

    /// Handles one request. `Some`: the reply to send now. `None`: a load was started; its reply
    /// comes from [`Control::on_event`] once the slot reports the verdict.
    pub fn on_request(
        &mut self,
        request: &ControlRequest,
        slot: &mut ModelSlot,
    ) -> Option<ControlReply> {
        let kind = request.kind;
        let path = match validate_control_request(request) {
            Err(e) => return self.bad(kind, e.into()),
            Ok(ControlCommand::Status) => {
                return Some(ControlReply {
                    kind,
                    result: Ok(ControlOutcome::Status),
                });
            }
            Ok(ControlCommand::LoadModel { path }) => path,
        };
        if let Some(p) = &self.pending {
            let busy = ControlError::Busy {
                path: p.path.clone(),
            };
            return self.bad(kind, busy);
        }
        // symlink_metadata: a dangling link is "not found" too; a directory is left to the
        // loader, which refuses it as not a file (the same refusal as a rename)
        if std::fs::symlink_metadata(path).is_err() || !Path::new(path).exists() {
            return self.bad(
                kind,
                ControlError::NotFound {
                    path: path.to_string(),
                },
            );
        }
        match slot.request_load(Some(PathBuf::from(path))) {
            Ok(id) => {
                tracing::info!(
                    stage = "inference",
                    path,
                    "control: loading the requested model"
                );
                self.pending = Some(PendingLoad {
                    id,
                    kind,
                    path: path.to_string(),
                });
                None
            }
            Err(_) => Some(ControlReply {
                kind,
                result: Err(ControlError::LoaderGone),
            }),
        }
    }

    /// Looks at one event of [`ModelSlot::drain_events`]; `Some` when it answers the pending
    /// request. `mark` is where the stage was when the slot swapped (the swap happened after
    /// `mark.last_frame_id`).
    pub fn on_event(&mut self, event: &SwapEvent, mark: FrameMark) -> Option<ControlReply> {
        let id = match event {
            SwapEvent::Swapped { request, .. } | SwapEvent::Refused { request, .. } => *request,
        };
        let pending = self.pending.take_if(|p| Some(p.id) == id)?;
        let result = match event {
            SwapEvent::Swapped {
                old_version,
                new_version,
                path,
                ..
            } => Ok(ControlOutcome::Swapped {
                old_version: old_version.clone(),
                new_version: new_version.clone(),
                path: path.clone(),
                last_old_frame_id: mark.last_frame_id,
            }),
            SwapEvent::Refused { error, .. } => Err(ControlError::Refused(error.clone())),
        };
        Some(ControlReply {
            kind: pending.kind,
            result,
        })
    }

    /// Writes `reply` into `out` (zeroed) with the stage's status: the serving model, the
    /// counters, where the stream of frames is.
    pub fn write(
        &self,
        reply: &ControlReply,
        slot: &ModelSlot,
        mark: FrameMark,
        out: &mut ControlResponse,
    ) {
        out.contract_hash = contract_hash();
        out.kind = reply.kind;
        out.provider_flags = slot.model().provider().header_flag();
        out.last_frame_id = mark.last_frame_id;
        out.frames = mark.frames;
        out.swaps = slot.swap_count();
        out.refusals = slot.refusal_count();
        out.bad_requests = self.bad_requests;
        out.set_model_version(slot.model().version());
        match &reply.result {
            Ok(ControlOutcome::Status) => {
                out.status = ControlStatus::Ok as u32;
                out.error = ControlErrorKind::None as u32;
                out.set_message(&format!(
                    "serving {} on {}",
                    slot.model().version(),
                    slot.model().provider()
                ));
            }
            Ok(ControlOutcome::Swapped {
                old_version,
                new_version,
                path,
                last_old_frame_id,
            }) => {
                out.status = ControlStatus::Ok as u32;
                out.error = ControlErrorKind::None as u32;
                out.last_frame_id = *last_old_frame_id;
                out.set_model_version(new_version);
                out.set_message(&format!(
                    "swapped {old_version} -> {new_version} ({}) after frame {last_old_frame_id}",
                    path.display()
                ));
            }
            Err(e) => {
                out.status = e.status() as u32;
                out.error = e.kind() as u32;
                out.set_message(&e.to_string());
            }
        }
    }
}

/// How often the stage looks for the verdict of a requested load while one is in flight and
/// no frame wakes it (an idle pipeline): a timer wake, not a busy poll.
pub const CONTROL_VERDICT_POLL_NS: u64 = 20_000_000;

/// The serving end of the inference control service.
pub type InferenceControlServer = ControlServer<ControlRequest, ControlResponse>;

/// Serves the control service `name` on `ipc`'s node; attach it to the stage's event loop (it
/// wakes on requests).
pub fn open_control_server(ipc: &Ipc, name: &str) -> Result<InferenceControlServer, LinkError> {
    ipc.control_server(name)
}

/// [`Control`] on the stage's iceoryx2 control service. The stage calls
/// [`ControlService::poll`] on every wake, between frames, and [`ControlService::begin_frame`]
/// instead of [`ModelSlot::begin_frame`] before each model run; while
/// [`Control::load_in_flight`] it also wakes every [`CONTROL_VERDICT_POLL_NS`].
#[derive(Default)]
pub struct ControlService {
    control: Control,
    held: Option<HeldRequest<ControlRequest, ControlResponse>>,
}

impl ControlService {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn control(&self) -> &Control {
        &self.control
    }

    /// Between frames: answers every waiting request (or starts its load), then swaps in a
    /// validated model if one is waiting and answers its request. Never blocks, never fails:
    /// a broken control link is logged and the frames go on.
    pub fn poll(&mut self, server: &InferenceControlServer, slot: &mut ModelSlot, mark: FrameMark) {
        if let Err(e) = server.consume_events() {
            tracing::warn!(stage = "inference", "control: {}", e.chain());
        }
        loop {
            let request = match server.take() {
                Ok(Some(r)) => r,
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(stage = "inference", "control: {}", e.chain());
                    break;
                }
            };
            match self.control.on_request(&request, slot) {
                Some(reply) => self.send(server, request, &reply, slot, mark),
                // a second load is answered Busy, so at most one request is held
                None => self.held = Some(request),
            }
        }
        self.begin_frame(server, slot, mark);
    }

    /// [`ModelSlot::begin_frame`] plus what follows from its events: refusals logged, the
    /// held request answered. Returns true when the serving model changed.
    pub fn begin_frame(
        &mut self,
        server: &InferenceControlServer,
        slot: &mut ModelSlot,
        mark: FrameMark,
    ) -> bool {
        let swapped = slot.begin_frame();
        // events are rare (a swap or a refusal); collecting them lets the reply read the slot
        let events: Vec<SwapEvent> = slot.drain_events().collect();
        for event in &events {
            if let SwapEvent::Refused { path, error, .. } = event {
                tracing::warn!(
                    stage = "inference",
                    path = %path.display(),
                    %error,
                    "new model file refused; the old model keeps serving"
                );
            }
            if let Some(reply) = self.control.on_event(event, mark) {
                match self.held.take() {
                    Some(request) => self.send(server, request, &reply, slot, mark),
                    None => tracing::warn!(
                        stage = "inference",
                        "control: a load finished whose request is gone"
                    ),
                }
            }
        }
        swapped
    }

    fn send(
        &self,
        server: &InferenceControlServer,
        request: HeldRequest<ControlRequest, ControlResponse>,
        reply: &ControlReply,
        slot: &ModelSlot,
        mark: FrameMark,
    ) {
        match server.reply(request, |out| self.control.write(reply, slot, mark, out)) {
            Ok(true) => {}
            Ok(false) => tracing::warn!(
                stage = "inference",
                "control: the client left before its reply"
            ),
            Err(e) => tracing::warn!(
                stage = "inference",
                "control: reply not sent: {}",
                e.chain()
            ),
        }
    }
}

/// Why a control call gave no usable reply.
#[derive(Debug, thiserror::Error)]
pub enum ControlCallError {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("no inference stage serves {service} (is the pipeline running with this prefix?)")]
    NoServer { service: String },
    #[error("the reply is malformed: {0}")]
    InvalidReply(ipc_types::ValidationError),
}

/// One request to the control service `service` and its validated reply, waiting at most
/// `timeout` (a load validates the model first: seconds). What the thin client binary and the
/// tests call.
pub fn call_control(
    ipc: &Ipc,
    service: &str,
    request: &ControlRequest,
    timeout: std::time::Duration,
) -> Result<ControlResponse, ControlCallError> {
    let client = ipc.control_client::<ControlRequest, ControlResponse>(service)?;
    if client.server_count() == 0 {
        return Err(ControlCallError::NoServer {
            service: service.to_string(),
        });
    }
    let reply = client.call(|r| *r = *request, timeout)?;
    ipc_types::validate_control_response(&reply).map_err(ControlCallError::InvalidReply)?;
    Ok(reply)
}

/// One line for people: status, error kind, version, counters, message.
pub fn describe_reply(r: &ControlResponse) -> String {
    let status = match r.status_kind() {
        Some(ControlStatus::Ok) => "ok",
        Some(ControlStatus::Refused) => "refused",
        Some(ControlStatus::BadRequest) => "bad request",
        None => "?",
    };
    let error = r.error_kind().map_or("?", |k| k.name());
    let provider = if r.provider_flags & flags::PROVIDER_CUDA != 0 {
        "cuda"
    } else {
        "cpu"
    };
    format!(
        "{status}{}: model {} on {provider}; frames {} (last {}), swaps {}, refusals {}, bad requests {}; {}",
        if r.error == 0 {
            String::new()
        } else {
            format!(" ({error})")
        },
        r.model_version_str().unwrap_or("?"),
        r.frames,
        r.last_frame_id,
        r.swaps,
        r.refusals,
        r.bad_requests,
        r.message_str()
    )
}
