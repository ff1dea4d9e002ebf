//! The inference stage's control service (iceoryx2 request-response): a client asks the running
//! stage to load a model file (the same side-thread load and validation as a file rename, then
//! a swap between two frames) or for its status. Fixed layout like every other message: a path
//! of at most [`CONTROL_PATH_CAP`] bytes with an explicit length, a reply with a status, a typed
//! error code and a short human-readable message.
//!
//! ```
//! use ipc_types::prelude::*;
//! let request = ControlRequest::load_model("models/build/emoe-untrained.onnx")?;
//! assert_eq!(
//!     validate_control_request(&request)?,
//!     ControlCommand::LoadModel { path: "models/build/emoe-untrained.onnx" }
//! );
//! assert!(matches!(
//!     ControlRequest::load_model(""),
//!     Err(ControlRequestError::EmptyPath)
//! ));
//! # Ok::<(), ControlRequestError>(())
//! ```

use crate::messages::{MODEL_VERSION_LEN, Zeroable, nul_padded_str, write_nul_padded};
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Bytes of a model path in a [`ControlRequest`] (UTF-8, no NUL).
pub const CONTROL_PATH_CAP: usize = 1024;
/// Bytes of the human-readable message in a [`ControlResponse`].
pub const CONTROL_MESSAGE_CAP: usize = 256;

/// Request kinds (`ControlRequest::kind`). 0 is not a kind: a zeroed request is refused.
pub mod control_kind {
    /// The serving model's version and provider, the swap/refusal/bad-request counters.
    pub const STATUS: u32 = 1;
    /// Load, validate and (when it passes) swap in the model at `path`.
    pub const LOAD_MODEL: u32 = 2;
    pub const MAX: u32 = LOAD_MODEL;
}

/// Reply status (`ControlResponse::status`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum ControlStatus {
    /// STATUS answered, or LOAD_MODEL accepted: the new model serves every frame after
    /// `last_frame_id`.
    Ok = 0,
    /// LOAD_MODEL: the file was refused by the model checks (`error` says which, as for a
    /// refused rename); the old model keeps serving.
    Refused = 1,
    /// The request itself was bad (`error` says why); nothing was loaded.
    BadRequest = 2,
}

impl ControlStatus {
    pub fn from_code(code: u32) -> Option<Self> {
        Some(match code {
            0 => ControlStatus::Ok,
            1 => ControlStatus::Refused,
            2 => ControlStatus::BadRequest,
            _ => return None,
        })
    }
}

/// What went wrong, in a reply (`ControlResponse::error`). Codes below 32 are bad requests,
/// from 32 on the model refusals, one per refusal kind of a model file (the same kinds a
/// refused rename logs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum ControlErrorKind {
    None = 0,
    UnknownKind = 1,
    ContractHash = 2,
    EmptyPath = 3,
    /// `path_len` over [`CONTROL_PATH_CAP`].
    PathTooLong = 4,
    PathNotUtf8 = 5,
    /// A NUL byte inside the path.
    PathHasNul = 6,
    /// Non-zero bytes where the request has none (after `path_len`, or a path in STATUS).
    TrailingBytes = 7,
    /// No file at the path.
    NotFound = 8,
    /// Another requested load is still being validated.
    Busy = 9,
    /// The ONNX Runtime library could not be used.
    ModelRuntime = 32,
    ModelNotAFile = 33,
    ModelRead = 34,
    ModelNotOnnx = 35,
    ModelTruncated = 36,
    ModelUnsupportedFormat = 37,
    ModelMissingMetadata = 38,
    ModelContractHash = 39,
    ModelBadVersion = 40,
    ModelWrongIo = 41,
    ModelNonFiniteOutput = 42,
    ModelOrt = 43,
}

impl ControlErrorKind {
    pub const ALL: [ControlErrorKind; 22] = [
        ControlErrorKind::None,
        ControlErrorKind::UnknownKind,
        ControlErrorKind::ContractHash,
        ControlErrorKind::EmptyPath,
        ControlErrorKind::PathTooLong,
        ControlErrorKind::PathNotUtf8,
        ControlErrorKind::PathHasNul,
        ControlErrorKind::TrailingBytes,
        ControlErrorKind::NotFound,
        ControlErrorKind::Busy,
        ControlErrorKind::ModelRuntime,
        ControlErrorKind::ModelNotAFile,
        ControlErrorKind::ModelRead,
        ControlErrorKind::ModelNotOnnx,
        ControlErrorKind::ModelTruncated,
        ControlErrorKind::ModelUnsupportedFormat,
        ControlErrorKind::ModelMissingMetadata,
        ControlErrorKind::ModelContractHash,
        ControlErrorKind::ModelBadVersion,
        ControlErrorKind::ModelWrongIo,
        ControlErrorKind::ModelNonFiniteOutput,
        ControlErrorKind::ModelOrt,
    ];

    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.iter().copied().find(|k| *k as u32 == code)
    }

    /// A model refusal (the file was read and failed a check), not a bad request.
    pub fn is_model_refusal(self) -> bool {
        self as u32 >= 32
    }

    /// The name used in logs and the contract description.
    pub fn name(self) -> &'static str {
        match self {
            ControlErrorKind::None => "none",
            ControlErrorKind::UnknownKind => "unknown_kind",
            ControlErrorKind::ContractHash => "contract_hash",
            ControlErrorKind::EmptyPath => "empty_path",
            ControlErrorKind::PathTooLong => "path_too_long",
            ControlErrorKind::PathNotUtf8 => "path_not_utf8",
            ControlErrorKind::PathHasNul => "path_has_nul",
            ControlErrorKind::TrailingBytes => "trailing_bytes",
            ControlErrorKind::NotFound => "not_found",
            ControlErrorKind::Busy => "busy",
            ControlErrorKind::ModelRuntime => "model_runtime",
            ControlErrorKind::ModelNotAFile => "model_not_a_file",
            ControlErrorKind::ModelRead => "model_read",
            ControlErrorKind::ModelNotOnnx => "model_not_onnx",
            ControlErrorKind::ModelTruncated => "model_truncated",
            ControlErrorKind::ModelUnsupportedFormat => "model_unsupported_format",
            ControlErrorKind::ModelMissingMetadata => "model_missing_metadata",
            ControlErrorKind::ModelContractHash => "model_contract_hash",
            ControlErrorKind::ModelBadVersion => "model_bad_version",
            ControlErrorKind::ModelWrongIo => "model_wrong_io",
            ControlErrorKind::ModelNonFiniteOutput => "model_non_finite_output",
            ControlErrorKind::ModelOrt => "model_ort",
        }
    }
}

impl core::fmt::Display for ControlErrorKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// A request to the inference stage's control service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("emoe::ControlRequest")]
pub struct ControlRequest {
    /// The contract hash the client was built for (see [`crate::contract_hash`]).
    pub contract_hash: u64,
    /// [`control_kind`]
    pub kind: u32,
    /// Bytes of `path` in use (LOAD_MODEL); 0 for STATUS.
    pub path_len: u32,
    /// UTF-8 model path, zero after `path_len`. Relative paths are relative to the inference
    /// process's working directory.
    pub path: [u8; CONTROL_PATH_CAP],
}

/// The reply to one [`ControlRequest`]. Every reply carries the status fields, so a refused
/// load also says which model keeps serving.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("emoe::ControlResponse")]
pub struct ControlResponse {
    /// The contract hash of the serving stage.
    pub contract_hash: u64,
    /// The request's kind, echoed (as received, also when unknown).
    pub kind: u32,
    /// [`ControlStatus`] code.
    pub status: u32,
    /// [`ControlErrorKind`] code; `None` exactly when `status` is `Ok`.
    pub error: u32,
    /// The serving model's provider: [`crate::flags::PROVIDER_CPU`] or
    /// [`crate::flags::PROVIDER_CUDA`].
    pub provider_flags: u32,
    /// LOAD_MODEL accepted: the last frame answered by the old model (the new one answers every
    /// later frame). Otherwise the last frame the stage answered. 0 before the first frame.
    pub last_frame_id: u64,
    /// Frames the stage has answered since it started.
    pub frames: u64,
    /// Models swapped in since start (renames and requests).
    pub swaps: u64,
    /// Model files refused since start (renames and requests).
    pub refusals: u64,
    /// Bad control requests since start (this one included).
    pub bad_requests: u64,
    /// NUL-padded version of the model serving after this request.
    pub model_version: [u8; MODEL_VERSION_LEN],
    /// Bytes of `message` in use.
    pub message_len: u32,
    pub _pad: u32,
    /// UTF-8: the refusal's reason or what was done, for people and logs.
    pub message: [u8; CONTROL_MESSAGE_CAP],
}

// SAFETY: repr(C), integers and byte arrays only.
unsafe impl Zeroable for ControlRequest {}
// SAFETY: repr(C), integers and byte arrays only.
unsafe impl Zeroable for ControlResponse {}

/// What a valid request asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlCommand<'a> {
    Status,
    LoadModel { path: &'a str },
}

/// Why a control request is malformed. `Copy`, with a `Display`; [`ControlRequestError::kind`]
/// gives the code a reply carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ControlRequestError {
    #[error("contract hash {found:#018x} differs from this build's {expected:#018x}")]
    ContractHash { expected: u64, found: u64 },
    #[error("unknown request kind {kind}")]
    UnknownKind { kind: u32 },
    #[error("the model path is empty")]
    EmptyPath,
    #[error("path_len {len} exceeds the capacity of {capacity} bytes")]
    PathTooLong { len: u32, capacity: u32 },
    #[error("the model path is not UTF-8 (byte {offset})")]
    PathNotUtf8 { offset: u32 },
    #[error("the model path has a NUL byte at {offset}")]
    PathHasNul { offset: u32 },
    #[error("non-zero byte at path[{offset}], past the {len} bytes in use")]
    TrailingBytes { offset: u32, len: u32 },
}

impl ControlRequestError {
    pub fn kind(&self) -> ControlErrorKind {
        match self {
            ControlRequestError::ContractHash { .. } => ControlErrorKind::ContractHash,
            ControlRequestError::UnknownKind { .. } => ControlErrorKind::UnknownKind,
            ControlRequestError::EmptyPath => ControlErrorKind::EmptyPath,
            ControlRequestError::PathTooLong { .. } => ControlErrorKind::PathTooLong,
            ControlRequestError::PathNotUtf8 { .. } => ControlErrorKind::PathNotUtf8,
            ControlRequestError::PathHasNul { .. } => ControlErrorKind::PathHasNul,
            ControlRequestError::TrailingBytes { .. } => ControlErrorKind::TrailingBytes,
        }
    }
}

impl ControlRequest {
    fn empty(kind: u32) -> Self {
        ControlRequest {
            contract_hash: crate::contract_hash(),
            kind,
            path_len: 0,
            path: [0; CONTROL_PATH_CAP],
        }
    }

    /// A STATUS request for this build's contract.
    pub fn status() -> Self {
        Self::empty(control_kind::STATUS)
    }

    /// A LOAD_MODEL request; refuses (before anything is sent) a path that is empty, longer
    /// than [`CONTROL_PATH_CAP`] bytes or holds a NUL.
    pub fn load_model(path: &str) -> Result<Self, ControlRequestError> {
        if path.is_empty() {
            return Err(ControlRequestError::EmptyPath);
        }
        if path.len() > CONTROL_PATH_CAP {
            return Err(ControlRequestError::PathTooLong {
                len: u32::try_from(path.len()).unwrap_or(u32::MAX),
                capacity: CONTROL_PATH_CAP as u32,
            });
        }
        if let Some(i) = path.bytes().position(|b| b == 0) {
            return Err(ControlRequestError::PathHasNul { offset: i as u32 });
        }
        let mut r = Self::empty(control_kind::LOAD_MODEL);
        r.path[..path.len()].copy_from_slice(path.as_bytes());
        r.path_len = path.len() as u32;
        Ok(r)
    }
}

fn trailing_zero(bytes: &[u8], from: usize) -> Result<(), ControlRequestError> {
    match bytes[from..].iter().position(|&b| b != 0) {
        None => Ok(()),
        Some(i) => Err(ControlRequestError::TrailingBytes {
            offset: (from + i) as u32,
            len: from as u32,
        }),
    }
}

/// Checks a request from another process field by field (nothing is trusted) and says what it
/// asks for. Never panics.
pub fn validate_control_request(
    r: &ControlRequest,
) -> Result<ControlCommand<'_>, ControlRequestError> {
    let expected = crate::contract_hash();
    if r.contract_hash != expected {
        return Err(ControlRequestError::ContractHash {
            expected,
            found: r.contract_hash,
        });
    }
    match r.kind {
        control_kind::STATUS => {
            trailing_zero(&r.path, 0)?;
            if r.path_len != 0 {
                return Err(ControlRequestError::TrailingBytes { offset: 0, len: 0 });
            }
            Ok(ControlCommand::Status)
        }
        control_kind::LOAD_MODEL => {
            let len = r.path_len as usize;
            if len == 0 {
                return Err(ControlRequestError::EmptyPath);
            }
            if len > CONTROL_PATH_CAP {
                return Err(ControlRequestError::PathTooLong {
                    len: r.path_len,
                    capacity: CONTROL_PATH_CAP as u32,
                });
            }
            trailing_zero(&r.path, len)?;
            let bytes = &r.path[..len];
            if let Some(i) = bytes.iter().position(|&b| b == 0) {
                return Err(ControlRequestError::PathHasNul { offset: i as u32 });
            }
            let path =
                core::str::from_utf8(bytes).map_err(|e| ControlRequestError::PathNotUtf8 {
                    offset: e.valid_up_to() as u32,
                })?;
            Ok(ControlCommand::LoadModel { path })
        }
        kind => Err(ControlRequestError::UnknownKind { kind }),
    }
}

impl ControlResponse {
    /// The status, or `None` for a code this build does not know.
    pub fn status_kind(&self) -> Option<ControlStatus> {
        ControlStatus::from_code(self.status)
    }

    /// The error kind, or `None` for a code this build does not know.
    pub fn error_kind(&self) -> Option<ControlErrorKind> {
        ControlErrorKind::from_code(self.error)
    }

    /// The message as text (empty when it is not valid UTF-8 or its length is out of range).
    pub fn message_str(&self) -> &str {
        let Some(bytes) = self.message.get(..self.message_len as usize) else {
            return "";
        };
        core::str::from_utf8(bytes).unwrap_or("")
    }

    /// Sets the message, truncated to [`CONTROL_MESSAGE_CAP`] bytes at a char boundary.
    pub fn set_message(&mut self, text: &str) {
        self.message_len = write_nul_padded(&mut self.message, text) as u32;
    }

    /// The model version as text (up to the first NUL), or `None` when it is not UTF-8.
    pub fn model_version_str(&self) -> Option<&str> {
        nul_padded_str(&self.model_version)
    }

    /// Sets the model version, truncated to [`MODEL_VERSION_LEN`] bytes at a char boundary.
    pub fn set_model_version(&mut self, version: &str) {
        write_nul_padded(&mut self.model_version, version);
    }
}

/// Checks a reply (the client's side): this contract, known codes that agree (`None` exactly
/// with `Ok`), a message length within capacity and UTF-8, a UTF-8 model version.
pub fn validate_control_response(r: &ControlResponse) -> Result<(), crate::ValidationError> {
    use crate::ValidationError as E;
    let expected = crate::contract_hash();
    if r.contract_hash != expected {
        return Err(E::ContractHash {
            expected,
            found: r.contract_hash,
        });
    }
    let Some(status) = r.status_kind() else {
        return Err(E::BadCode {
            field: "status",
            index: 0,
            value: r.status,
        });
    };
    let error_ok = r
        .error_kind()
        .is_some_and(|e| (e == ControlErrorKind::None) == (status == ControlStatus::Ok));
    if !error_ok {
        return Err(E::BadCode {
            field: "error",
            index: 0,
            value: r.error,
        });
    }
    if r.message_len as usize > CONTROL_MESSAGE_CAP {
        return Err(E::CountOverCapacity {
            field: "message_len",
            count: r.message_len,
            capacity: CONTROL_MESSAGE_CAP as u32,
        });
    }
    if core::str::from_utf8(&r.message[..r.message_len as usize]).is_err()
        || r.model_version_str().is_none()
    {
        return Err(E::BadCode {
            field: "message",
            index: 0,
            value: r.message_len,
        });
    }
    Ok(())
}

const _: () = {
    use core::mem::{align_of, size_of};
    assert!(size_of::<ControlRequest>() == 16 + CONTROL_PATH_CAP);
    assert!(align_of::<ControlRequest>() == 8);
    assert!(
        size_of::<ControlResponse>() == 8 * 6 + 4 * 4 + MODEL_VERSION_LEN + 8 + CONTROL_MESSAGE_CAP
    );
    assert!(align_of::<ControlResponse>() == 8);
    assert!(CONTROL_PATH_CAP <= u32::MAX as usize);
    assert!(CONTROL_MESSAGE_CAP <= u32::MAX as usize);
};

#[cfg(test)]
mod tests {
    use super::*;

    fn load(bytes: &[u8]) -> ControlRequest {
        let mut r = ControlRequest::status();
        r.kind = control_kind::LOAD_MODEL;
        r.path[..bytes.len()].copy_from_slice(bytes);
        r.path_len = bytes.len() as u32;
        r
    }

    #[test]
    fn valid_requests_say_what_they_ask() {
        assert_eq!(
            validate_control_request(&ControlRequest::status()),
            Ok(ControlCommand::Status)
        );
        let r = ControlRequest::load_model("/m/ä.onnx").expect("valid");
        assert_eq!(
            validate_control_request(&r),
            Ok(ControlCommand::LoadModel { path: "/m/ä.onnx" })
        );
        let longest = "x".repeat(CONTROL_PATH_CAP);
        let r = ControlRequest::load_model(&longest).expect("exactly the capacity fits");
        assert!(validate_control_request(&r).is_ok());
    }

    #[test]
    fn malformed_requests_are_refused_with_their_kind() {
        let kind = |r: &ControlRequest| {
            validate_control_request(r)
                .map(|_| ())
                .map_err(|e| e.kind())
        };
        assert_eq!(kind(&load(b"")), Err(ControlErrorKind::EmptyPath));
        assert_eq!(kind(&load(b"/a\xffb")), Err(ControlErrorKind::PathNotUtf8));
        assert_eq!(kind(&load(b"/a\0b")), Err(ControlErrorKind::PathHasNul));
        let mut r = load(b"/a");
        r.path_len = CONTROL_PATH_CAP as u32 + 1;
        assert_eq!(kind(&r), Err(ControlErrorKind::PathTooLong));
        r.path_len = u32::MAX;
        assert_eq!(kind(&r), Err(ControlErrorKind::PathTooLong));
        let mut r = load(b"/abc");
        r.path_len = 2; // bytes in use past the length
        assert_eq!(kind(&r), Err(ControlErrorKind::TrailingBytes));
        let mut r = ControlRequest::status();
        r.path_len = 3;
        assert_eq!(kind(&r), Err(ControlErrorKind::TrailingBytes));
        r = ControlRequest::status();
        r.kind = 0;
        assert_eq!(kind(&r), Err(ControlErrorKind::UnknownKind));
        r.kind = 77;
        assert_eq!(kind(&r), Err(ControlErrorKind::UnknownKind));
        r = ControlRequest::status();
        r.contract_hash ^= 1;
        assert_eq!(kind(&r), Err(ControlErrorKind::ContractHash));
        assert!(matches!(
            ControlRequest::load_model(&"x".repeat(CONTROL_PATH_CAP + 1)),
            Err(ControlRequestError::PathTooLong { .. })
        ));
    }

    #[test]
    fn error_codes_round_trip_and_are_distinct() {
        for k in ControlErrorKind::ALL {
            assert_eq!(ControlErrorKind::from_code(k as u32), Some(k));
        }
        let mut names: Vec<_> = ControlErrorKind::ALL.iter().map(|k| k.name()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), ControlErrorKind::ALL.len());
        assert_eq!(ControlErrorKind::from_code(31), None);
    }

    #[test]
    fn responses_are_checked() {
        let mut r = *ControlResponse::boxed_zeroed();
        r.contract_hash = crate::contract_hash();
        r.set_message("loaded");
        r.set_model_version("v1");
        assert_eq!(validate_control_response(&r), Ok(()));
        assert_eq!(r.message_str(), "loaded");
        r.status = ControlStatus::Refused as u32;
        assert!(
            validate_control_response(&r).is_err(),
            "refused needs an error"
        );
        r.error = ControlErrorKind::ModelTruncated as u32;
        assert_eq!(validate_control_response(&r), Ok(()));
        r.message_len = CONTROL_MESSAGE_CAP as u32 + 1;
        assert!(validate_control_response(&r).is_err());
        assert_eq!(r.message_str(), "");
        r.set_message(&"é".repeat(CONTROL_MESSAGE_CAP));
        assert!(r.message_len as usize <= CONTROL_MESSAGE_CAP);
        assert_eq!(validate_control_response(&r), Ok(()));
    }
}
