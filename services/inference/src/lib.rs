//! FeatureTensors -> PlanCandidates with ONNX Runtime (`ort`, `load-dynamic`): model loading and
//! validation, execution providers (CPU, optional CUDA), per-frame inference without input copies,
//! and hot-swap of the model between frames.
//!
//! ```no_run
//! use inference::{InferenceConfig, Model};
//! use ipc_types::prelude::*;
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let config = InferenceConfig::new("models/build/emoe-untrained.onnx");
//! let mut model = Model::load(&config)?;
//! let features = inference::golden_features();
//! let mut out = PlanCandidates::boxed_zeroed();
//! let stats = model.infer(&features, &mut out)?;
//! println!("{} ran in {} us on {}", model.version(), stats.ort_us, model.provider());
//! # Ok(())
//! # }
//! ```
//!
//! Per frame, after warm-up (measured by `tests/allocations.rs` with a counting allocator and
//! glibc's `mtrace`): the nine inputs are tensor views over the `FeatureTensors` fields (no
//! copy; `model.rs` tests that each view's data pointer is the field's address), the four
//! outputs are tensors bound once at load that ONNX Runtime writes into, and the Rust side makes
//! a constant 12 small allocations (the views' handles, the run's bookkeeping, ~2.7 KB). ONNX
//! Runtime itself makes about 3200 small allocations per run of the EMoE graph (its execution
//! frame), none the size of an input or output tensor, the same count every frame.
//!
//! One ONNX Runtime library and one environment per process ([`init_runtime`], called by
//! [`Model::load`]); sessions are created on whatever thread loads them and run on the thread that
//! owns the [`Model`]. [`ModelSlot`] keeps one model serving while a side thread loads and validates
//! the next; [`ControlService`] lets a client ask for a load (or the status) over iceoryx2.

mod control;
mod error;
mod golden;
mod hotswap;
mod model;
mod onnx_file;
mod runtime;

pub use control::{
    CONTROL_VERDICT_POLL_NS, Control, ControlCallError, ControlError, ControlOutcome, ControlReply,
    ControlService, FrameMark, InferenceControlServer, call_control, describe_reply, mark_skipped,
    open_control_server,
};
pub use error::{InferError, LoadError, RuntimeError};
pub use golden::golden_features;
pub use hotswap::{
    HotSwapConfig, LoadId, ModelSlot, SwapEvent, SwapRequestError, SwapRequester, SwapVerdict,
};
pub use model::{InferStats, InferenceConfig, Model, Provider, ProviderChoice};
pub use onnx_file::{FileCheck, check_model_file};
pub use runtime::{RuntimeInfo, init_runtime, runtime_info};

/// Metadata key of the contract hash every model carries (16 lowercase hex digits).
pub const META_CONTRACT_HASH: &str = "emoe.contract_hash";
/// Metadata key of the model version (text, at most 47 bytes).
pub const META_MODEL_VERSION: &str = "emoe.model_version";
