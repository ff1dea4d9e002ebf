//! Typed errors: one enum per operation (loading the runtime, loading a model, running a frame).

/// Why the ONNX Runtime library could not be loaded or initialised.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RuntimeError {
    #[error(
        "no ONNX Runtime library configured: set ORT_DYLIB_PATH (`source scripts/env.sh`) \
         or `ort_dylib_path` in the inference config"
    )]
    NotConfigured,
    #[error("ONNX Runtime library {path} does not exist (from {source_name})")]
    Missing {
        path: String,
        source_name: &'static str,
    },
    #[error("cannot load ONNX Runtime library {path}: {reason}")]
    Load { path: String, reason: String },
    #[error(
        "ONNX Runtime is already loaded from {loaded}; cannot switch to {requested} in this process"
    )]
    AlreadyLoadedFrom { loaded: String, requested: String },
    #[error("cannot create the ONNX Runtime environment: {reason}")]
    Environment { reason: String },
}

/// Why a model file was refused. The old model (if any) keeps serving.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LoadError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("model {path}: not a regular file")]
    NotAFile { path: String },
    #[error("model {path}: cannot read: {reason}")]
    Read { path: String, reason: String },
    #[error("model {path}: not an ONNX model ({reason})")]
    NotOnnx { path: String, reason: &'static str },
    #[error(
        "model {path}: truncated: a field at byte {field_offset} needs {needed_bytes} bytes, \
         the file has {file_bytes}"
    )]
    Truncated {
        path: String,
        field_offset: u64,
        needed_bytes: u64,
        file_bytes: u64,
    },
    #[error("model {path}: {detail} (the contract needs IR version <= 10 and opset >= 17)")]
    UnsupportedFormat { path: String, detail: String },
    #[error("model {path}: metadata `{key}` is missing")]
    MissingMetadata { path: String, key: &'static str },
    #[error(
        "model {path}: contract hash {found} differs from this build's {expected}; \
         re-export the model for this contract"
    )]
    ContractHash {
        path: String,
        expected: String,
        found: String,
    },
    #[error("model {path}: model version `{version}` is empty or longer than 47 bytes")]
    BadVersion { path: String, version: String },
    #[error("model {path}: {which} do not match the contract: {detail}")]
    WrongIo {
        path: String,
        /// "inputs" or "outputs"
        which: &'static str,
        detail: String,
    },
    #[error("model {path}: warm-up output `{output}`[{index}] is NaN or infinite")]
    NonFiniteOutput {
        path: String,
        output: &'static str,
        index: usize,
    },
    #[error("model {path}: ONNX Runtime refused it while {stage}: {reason}")]
    Ort {
        path: String,
        stage: &'static str,
        reason: String,
    },
}

/// Why one frame could not be turned into candidates. `out.candidate_count` is 0 after an error.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InferError {
    #[error("ONNX Runtime run failed: {reason}")]
    Run { reason: String },
    #[error("output `{output}` has {found} elements, the contract says {expected}")]
    OutputShape {
        output: &'static str,
        expected: usize,
        found: usize,
    },
    #[error("output `{output}`[{index}] is NaN or infinite")]
    NonFiniteOutput { output: &'static str, index: usize },
}

impl LoadError {
    /// The refusal kind a control reply carries (one per variant; a refused rename logs the
    /// same error).
    pub fn kind(&self) -> ipc_types::ControlErrorKind {
        use ipc_types::ControlErrorKind as K;
        match self {
            LoadError::Runtime(_) => K::ModelRuntime,
            LoadError::NotAFile { .. } => K::ModelNotAFile,
            LoadError::Read { .. } => K::ModelRead,
            LoadError::NotOnnx { .. } => K::ModelNotOnnx,
            LoadError::Truncated { .. } => K::ModelTruncated,
            LoadError::UnsupportedFormat { .. } => K::ModelUnsupportedFormat,
            LoadError::MissingMetadata { .. } => K::ModelMissingMetadata,
            LoadError::ContractHash { .. } => K::ModelContractHash,
            LoadError::BadVersion { .. } => K::ModelBadVersion,
            LoadError::WrongIo { .. } => K::ModelWrongIo,
            LoadError::NonFiniteOutput { .. } => K::ModelNonFiniteOutput,
            LoadError::Ort { .. } => K::ModelOrt,
        }
    }
}
