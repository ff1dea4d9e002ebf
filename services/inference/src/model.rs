//! One loaded, validated model and its per-frame run.

use crate::error::{InferError, LoadError};
use crate::onnx_file::{FileCheck, check_model_file};
use crate::runtime::{environment, init_runtime};
use crate::{META_CONTRACT_HASH, META_MODEL_VERSION, golden_features};
use ipc_types::prelude::*;
use ipc_types::{model_inputs, model_outputs};
use ort::memory::Allocator;
use ort::session::builder::{GraphOptimizationLevel, SessionBuilder};
use ort::session::{HasSelectedOutputs, OutputSelector, RunOptions, Session, SessionInputValue};
use ort::value::{Tensor, TensorElementType, TensorRef, ValueType};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Which execution provider the configuration asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ProviderChoice {
    /// ONNX Runtime's CPU provider.
    #[default]
    Cpu,
    /// The CUDA provider on this device when the library and a GPU are there, else the CPU with
    /// one log line saying why.
    Cuda { device_id: i32 },
}

/// The execution provider a model actually runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Provider {
    Cpu,
    Cuda,
}

impl Provider {
    /// The [`flags`] bit of this provider for message headers.
    pub fn header_flag(self) -> u32 {
        match self {
            Provider::Cpu => flags::PROVIDER_CPU,
            Provider::Cuda => flags::PROVIDER_CUDA,
        }
    }
}

impl core::fmt::Display for Provider {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Provider::Cpu => "cpu",
            Provider::Cuda => "cuda",
        })
    }
}

/// How to load and run a model.
#[derive(Debug, Clone, PartialEq)]
pub struct InferenceConfig {
    /// The model file (ONNX, see `docs/interfaces.md`).
    pub model_path: PathBuf,
    /// `libonnxruntime.so`; `None` = `ORT_DYLIB_PATH`.
    pub ort_dylib_path: Option<PathBuf>,
    /// Intra-op threads; 0 = ONNX Runtime's default (one per physical core).
    pub intra_threads: usize,
    /// Whether idle intra-op threads spin. Off by default: on a small SoC shared with the other
    /// stages a spinning pool steals the cores the rest of the chain needs.
    pub intra_op_spinning: bool,
    pub provider: ProviderChoice,
    /// Warm-up runs on the golden input before serving (at least 1: it is also the NaN check).
    pub warmup_runs: u32,
}

impl InferenceConfig {
    /// The config from planner.toml's `[inference]` section: the one translation the inference
    /// stage and the in-process reference chain share.
    pub fn from_planner_section(s: &ipc_link::InferenceConfig) -> Self {
        let mut c = InferenceConfig::new(&s.model);
        c.ort_dylib_path = s.ort_dylib.clone();
        c.intra_threads = s.intra_threads;
        c.intra_op_spinning = s.intra_op_spinning;
        c.warmup_runs = s.warmup_runs;
        c.provider = match s.provider.as_str() {
            "cuda" => ProviderChoice::Cuda { device_id: 0 },
            _ => ProviderChoice::Cpu,
        };
        c
    }

    /// CPU, ONNX Runtime's default thread count, `ORT_DYLIB_PATH`, two warm-up runs.
    pub fn new(model_path: impl Into<PathBuf>) -> Self {
        InferenceConfig {
            model_path: model_path.into(),
            ort_dylib_path: None,
            intra_threads: 0,
            intra_op_spinning: false,
            provider: ProviderChoice::Cpu,
            warmup_runs: 2,
        }
    }
}

/// Timing of one [`Model::infer`] call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InferStats {
    /// Wall time of the ONNX Runtime call alone, microseconds.
    pub ort_us: u32,
    /// Wall time of the whole call (input views, run, output conversion), microseconds.
    pub total_us: u32,
    pub provider: Provider,
}

const MAX_IR_VERSION: u64 = 10;
const MIN_OPSET: u32 = 17;
const OUT_TRAJ: &str = "trajectories";
const OUT_PROB: &str = "probabilities";
const OUT_SCENE: &str = "scene_probabilities";
const OUT_PRED: &str = "predictions";
const TRAJ_LEN: usize = K_A * T_F * MODEL_TRAJ_CH;
const PRED_LEN: usize = N_A * T_F * PRED_CH;

/// A loaded model that passed every check (file structure, contract hash, inputs and outputs,
/// finite warm-up outputs). Owned and run by one thread at a time; `Send`, so a side thread can
/// load it and hand it to the serving thread.
pub struct Model {
    session: Session,
    // The outputs are bound once, here: ONNX Runtime writes each frame's results into these
    // tensors instead of allocating new ones.
    run_options: RunOptions<HasSelectedOutputs>,
    version: String,
    path: PathBuf,
    provider: Provider,
    provider_note: Option<String>,
}

impl core::fmt::Debug for Model {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Model")
            .field("version", &self.version)
            .field("path", &self.path)
            .field("provider", &self.provider)
            .finish_non_exhaustive()
    }
}

fn ort_err<'a>(path: &'a Path, stage: &'static str) -> impl Fn(ort::Error) -> LoadError + 'a {
    move |e| LoadError::Ort {
        path: path.display().to_string(),
        stage,
        reason: e.to_string(),
    }
}

// Logged once per process, not once per hot-swapped model.
static CPU_FALLBACK_LOGGED: AtomicBool = AtomicBool::new(false);

/// The name of the model files' leading batch axis (`docs/interfaces.md`, "Model file").
const BATCH_AXIS: &str = "batch";

fn session_builder(config: &InferenceConfig, path: &Path) -> Result<SessionBuilder, LoadError> {
    let env = environment().ok_or(LoadError::Runtime(crate::RuntimeError::NotConfigured))?;
    let e = ort_err(path, "configuring the session");
    let mut b = Session::builder(env)
        .map_err(&e)?
        .with_optimization_level(GraphOptimizationLevel::Level3)
        .map_err(|x| e(x.into()))?
        .with_inter_threads(1)
        .map_err(|x| e(x.into()))?
        .with_intra_op_spinning(config.intra_op_spinning)
        .map_err(|x| e(x.into()))?
        // The stage runs one frame at a time: with the export's dynamic batch axis fixed to 1
        // at load, ONNX Runtime folds the shape arithmetic the tracer wrote out, as the offline
        // b1 pass does (the release: 4,441 -> 1,553 nodes; the call -6 % at p50 in Python,
        // `docs/results/optimize`, session 27). A file whose batch axis is already 1
        // (`emoe.optimize build`) has no such axis: no-op.
        .with_dimension_override(BATCH_AXIS, 1)
        .map_err(|x| e(x.into()))?;
    if config.intra_threads > 0 {
        b = b
            .with_intra_threads(config.intra_threads)
            .map_err(|x| e(x.into()))?;
    }
    Ok(b)
}

fn build_session(
    config: &InferenceConfig,
    path: &Path,
    bytes: &[u8],
) -> Result<(Session, Provider, Option<String>), LoadError> {
    let mut note = None;
    if let ProviderChoice::Cuda { device_id } = config.provider {
        let cuda = ort::ep::CUDA::default()
            .with_device_id(device_id)
            .build()
            .error_on_failure();
        let attempt = session_builder(config, path)?
            .with_execution_providers([cuda])
            .map_err(|x| format!("registering the CUDA provider: {x}"))
            .and_then(|mut b| {
                b.commit_from_memory(bytes)
                    .map_err(|x| format!("creating a CUDA session: {x}"))
            });
        match attempt {
            Ok(session) => return Ok((session, Provider::Cuda, None)),
            Err(reason) => note = Some(reason),
        }
    }
    // A model the CPU cannot load either is the model's fault: that error is the one reported.
    let session = session_builder(config, path)?
        .commit_from_memory(bytes)
        .map_err(ort_err(path, "loading the graph"))?;
    if let Some(reason) = &note
        && !CPU_FALLBACK_LOGGED.swap(true, Ordering::Relaxed)
    {
        tracing::warn!(
            "CUDA execution provider configured but unavailable, running on the CPU: {reason}"
        );
    }
    Ok((session, Provider::Cpu, note))
}

fn element_type_name(ty: TensorElementType) -> &'static str {
    match ty {
        TensorElementType::Float32 => "float32",
        TensorElementType::Uint8 => "uint8",
        TensorElementType::Float64 => "float64",
        TensorElementType::Int64 => "int64",
        TensorElementType::Int32 => "int32",
        TensorElementType::Bool => "bool",
        _ => "another type",
    }
}

/// Compares a session's inputs or outputs with the contract's list: names in order, element
/// types, and shapes (a leading batch axis that is dynamic or 1, then exactly the contract's).
fn check_io(
    which: &'static str,
    path: &Path,
    found: &[ort::value::Outlet],
    expected: &[ipc_types::TensorSpec],
) -> Result<(), LoadError> {
    let fail = |detail: String| LoadError::WrongIo {
        path: path.display().to_string(),
        which,
        detail,
    };
    let names: Vec<&str> = found.iter().map(|o| o.name()).collect();
    let expected_names: Vec<&str> = expected.iter().map(|s| s.name).collect();
    if names != expected_names {
        return Err(fail(format!(
            "names {names:?}, expected {expected_names:?}"
        )));
    }
    for (outlet, spec) in found.iter().zip(expected) {
        let ValueType::Tensor { ty, shape, .. } = outlet.dtype() else {
            return Err(fail(format!("`{}` is not a tensor", spec.name)));
        };
        let ty_name = element_type_name(*ty);
        if ty_name != spec.dtype {
            return Err(fail(format!(
                "`{}` is {ty_name}, expected {}",
                spec.name, spec.dtype
            )));
        }
        let dims: &[i64] = shape;
        let batch_ok = dims.first().is_some_and(|&b| b == -1 || b == 1);
        let rest_ok = dims.len() == spec.shape.len() + 1
            && dims[1..]
                .iter()
                .zip(&spec.shape)
                .all(|(&d, &s)| d == s as i64);
        if !batch_ok || !rest_ok {
            return Err(fail(format!(
                "`{}` has shape {dims:?}, expected [batch, {:?}]",
                spec.name, spec.shape
            )));
        }
    }
    Ok(())
}

fn first_non_finite(values: &[f32]) -> Option<usize> {
    values.iter().position(|v| !v.is_finite())
}

impl Model {
    /// Loads `config.model_path`, validates it and warms it up. Loads the ONNX Runtime library
    /// first if this process has not yet.
    pub fn load(config: &InferenceConfig) -> Result<Model, LoadError> {
        Self::load_path(config, &config.model_path)
    }

    /// As [`Model::load`], from another path (hot-swap candidates, tests).
    pub fn load_path(config: &InferenceConfig, path: &Path) -> Result<Model, LoadError> {
        init_runtime(config.ort_dylib_path.as_deref())?;
        let shown = || path.display().to_string();
        let meta = std::fs::metadata(path).map_err(|e| LoadError::Read {
            path: shown(),
            reason: e.to_string(),
        })?;
        if !meta.is_file() {
            return Err(LoadError::NotAFile { path: shown() });
        }
        // Read once and load from memory: what is checked is what is loaded, even if the file
        // is renamed over meanwhile.
        let bytes = std::fs::read(path).map_err(|e| LoadError::Read {
            path: shown(),
            reason: e.to_string(),
        })?;
        match check_model_file(&bytes) {
            FileCheck::Ok => {}
            FileCheck::NotOnnx(reason) => {
                return Err(LoadError::NotOnnx {
                    path: shown(),
                    reason,
                });
            }
            FileCheck::Truncated {
                field_offset,
                needed_bytes,
                file_bytes,
            } => {
                return Err(LoadError::Truncated {
                    path: shown(),
                    field_offset,
                    needed_bytes,
                    file_bytes,
                });
            }
        }
        // docs/interfaces.md: IR version <= 10 (what this ONNX Runtime reads without surprises),
        // opset >= 17 (the operators the export relies on)
        match crate::onnx_file::ir_version(&bytes) {
            Some(v) if v <= MAX_IR_VERSION => {}
            found => {
                return Err(LoadError::UnsupportedFormat {
                    path: shown(),
                    detail: format!("IR version {found:?}"),
                });
            }
        }
        let (session, provider, provider_note) = build_session(config, path, &bytes)?;
        match session.opset_for_domain("") {
            Some(v) if v >= MIN_OPSET => {}
            found => {
                return Err(LoadError::UnsupportedFormat {
                    path: shown(),
                    detail: format!("default-domain opset {found:?}"),
                });
            }
        }
        drop(bytes);

        let metadata = session
            .metadata()
            .map_err(ort_err(path, "reading metadata"))?;
        let Some(found_hash) = metadata.custom(META_CONTRACT_HASH) else {
            return Err(LoadError::MissingMetadata {
                path: shown(),
                key: META_CONTRACT_HASH,
            });
        };
        let expected_hash = contract_hash_hex();
        if found_hash != expected_hash {
            return Err(LoadError::ContractHash {
                path: shown(),
                expected: expected_hash,
                found: found_hash,
            });
        }
        let Some(version) = metadata.custom(META_MODEL_VERSION) else {
            return Err(LoadError::MissingMetadata {
                path: shown(),
                key: META_MODEL_VERSION,
            });
        };
        // 47 bytes leaves the header's NUL terminator.
        if version.is_empty() || version.len() >= MODEL_VERSION_LEN || version.contains('\0') {
            return Err(LoadError::BadVersion {
                path: shown(),
                version,
            });
        }
        drop(metadata);
        check_io("inputs", path, session.inputs(), &model_inputs())?;
        check_io("outputs", path, session.outputs(), &model_outputs())?;

        let e = ort_err(path, "allocating outputs");
        let alloc = Allocator::default();
        let selector = OutputSelector::default()
            .preallocate(
                OUT_TRAJ,
                Tensor::<f32>::new(&alloc, [1usize, K_A, T_F, MODEL_TRAJ_CH]).map_err(&e)?,
            )
            .preallocate(
                OUT_PROB,
                Tensor::<f32>::new(&alloc, [1usize, K_A]).map_err(&e)?,
            )
            .preallocate(
                OUT_SCENE,
                Tensor::<f32>::new(&alloc, [1usize, N_SCENE]).map_err(&e)?,
            )
            .preallocate(
                OUT_PRED,
                Tensor::<f32>::new(&alloc, [1usize, N_A, T_F, PRED_CH]).map_err(&e)?,
            );
        let run_options = RunOptions::new().map_err(&e)?.with_outputs(selector);

        let mut model = Model {
            session,
            run_options,
            version,
            path: path.to_path_buf(),
            provider,
            provider_note,
        };
        let golden = golden_features();
        let mut out = PlanCandidates::boxed_zeroed();
        for _ in 0..config.warmup_runs.max(1) {
            match model.infer(&golden, &mut out) {
                Ok(_) => {}
                Err(InferError::NonFiniteOutput { output, index }) => {
                    return Err(LoadError::NonFiniteOutput {
                        path: shown(),
                        output,
                        index,
                    });
                }
                Err(other) => {
                    return Err(LoadError::Ort {
                        path: shown(),
                        stage: "running the warm-up",
                        reason: other.to_string(),
                    });
                }
            }
        }
        tracing::info!(
            version = %model.version,
            provider = %model.provider,
            path = %path.display(),
            "model loaded and validated"
        );
        Ok(model)
    }

    /// The model's `emoe.model_version`.
    pub fn version(&self) -> &str {
        &self.version
    }

    /// The file it was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The execution provider it runs on.
    pub fn provider(&self) -> Provider {
        self.provider
    }

    /// The leading (batch) axis of the loaded graph's inputs: 1, the file's dynamic axis fixed
    /// at load ([`BATCH_AXIS`]); -1 would mean it was not.
    pub fn batch(&self) -> i64 {
        self.session
            .inputs()
            .first()
            .and_then(|o| match o.dtype() {
                ValueType::Tensor { shape, .. } => shape.first().copied(),
                _ => None,
            })
            .unwrap_or(-1)
    }

    /// Why it runs on the CPU although CUDA was configured (`None` when it runs on what was
    /// asked), for the stage's status report.
    pub fn provider_note(&self) -> Option<&str> {
        self.provider_note.as_deref()
    }

    /// Runs one frame. ONNX Runtime reads the input arrays of `features` in place (tensor views
    /// over its fields, no copy) and writes into the outputs bound at load; the results are then
    /// converted into `out`: headings from (cos, sin), routed scene = argmax, predictions masked
    /// by the agent's current-step validity, header copied from `features` with this model's
    /// version and provider flag. `out` is written completely except `header.stamps`, which keep
    /// the input's stamps (the caller stamps its own stage).
    ///
    /// On error `out.candidate_count` is 0 (the safety stage then falls back) and the header is
    /// still filled, so the frame can be answered.
    pub fn infer(
        &mut self,
        features: &FeatureTensors,
        out: &mut PlanCandidates,
    ) -> Result<InferStats, InferError> {
        let start = Instant::now();
        out.header = features.header;
        out.header.set_model_version(&self.version);
        out.header.flags = (out.header.flags & !(flags::PROVIDER_CPU | flags::PROVIDER_CUDA))
            | self.provider.header_flag();
        out.map_from_ego = features.map_from_ego;
        out.agent_track_ids = features.agent_track_ids;
        out.candidate_count = 0;

        let ort_start;
        let ort_us;
        {
            let run_err = |e: ort::Error| InferError::Run {
                reason: e.to_string(),
            };
            let inputs = input_views(features).map_err(run_err)?;
            ort_start = Instant::now();
            let outputs = self
                .session
                .run_with_options(inputs, &self.run_options)
                .map_err(run_err)?;
            ort_us = ort_start.elapsed().as_micros().min(u32::MAX as u128) as u32;

            let get = |name: &'static str, expected: usize| -> Result<&[f32], InferError> {
                let Some(value) = outputs.get(name) else {
                    return Err(InferError::OutputShape {
                        output: name,
                        expected,
                        found: 0,
                    });
                };
                let (_, data) = value.try_extract_tensor::<f32>().map_err(run_err)?;
                if data.len() != expected {
                    return Err(InferError::OutputShape {
                        output: name,
                        expected,
                        found: data.len(),
                    });
                }
                Ok(data)
            };
            let traj = get(OUT_TRAJ, TRAJ_LEN)?;
            let prob = get(OUT_PROB, K_A)?;
            let scene = get(OUT_SCENE, N_SCENE)?;
            let pred = get(OUT_PRED, PRED_LEN)?;

            write_candidates(traj, prob, scene, pred, features, out)?;
        }
        out.candidate_count = K_A as u32;
        out.inference_us = ort_us;
        let total_us = start.elapsed().as_micros().min(u32::MAX as u128) as u32;
        Ok(InferStats {
            ort_us,
            total_us,
            provider: self.provider,
        })
    }
}

/// Tensor views over the input arrays of `features`, in the contract's input order, each with a
/// batch axis of 1. ONNX Runtime reads the fields in place: no copy.
fn input_views(features: &FeatureTensors) -> Result<[SessionInputValue<'_>; 11], ort::Error> {
    Ok(ort::inputs![
        TensorRef::from_array_view(([1usize, EGO_CH], &features.ego_state[..]))?,
        TensorRef::from_array_view((
            [1usize, N_A, T_H, AGENT_CH],
            features.agents.as_flattened().as_flattened()
        ))?,
        TensorRef::from_array_view(([1usize, N_A, T_H], features.agents_mask.as_flattened()))?,
        TensorRef::from_array_view((
            [1usize, N_S, STATIC_CH],
            features.static_objects.as_flattened()
        ))?,
        TensorRef::from_array_view(([1usize, N_S], &features.static_mask[..]))?,
        TensorRef::from_array_view((
            [1usize, N_M, L_P, MAP_POINT_CH],
            features.map_points.as_flattened().as_flattened()
        ))?,
        TensorRef::from_array_view(([1usize, N_M, L_P], features.map_points_mask.as_flattened()))?,
        TensorRef::from_array_view((
            [1usize, N_M, MAP_ATTR_CH],
            features.map_attrs.as_flattened()
        ))?,
        TensorRef::from_array_view(([1usize, N_M], &features.map_mask[..]))?,
        TensorRef::from_array_view((
            [1usize, N_R, REF_CH],
            features.reference_line.as_flattened()
        ))?,
        TensorRef::from_array_view(([1usize, N_R], &features.reference_mask[..]))?,
    ])
}

/// Converts the model's raw outputs (one batch row each) into `out`: (x, y, cos, sin, v) ->
/// (x, y, heading, v); routed scene = first argmax; predictions kept only for agents valid at the
/// current step (zero elsewhere). Fails on the first non-finite value the safety stage would read.
fn write_candidates(
    traj: &[f32],
    prob: &[f32],
    scene: &[f32],
    pred: &[f32],
    features: &FeatureTensors,
    out: &mut PlanCandidates,
) -> Result<(), InferError> {
    debug_assert!(traj.len() == TRAJ_LEN && pred.len() == PRED_LEN);
    debug_assert!(prob.len() == K_A && scene.len() == N_SCENE);
    let non_finite =
        |output: &'static str, index: usize| InferError::NonFiniteOutput { output, index };
    if let Some(i) = first_non_finite(traj) {
        return Err(non_finite(OUT_TRAJ, i));
    }
    if let Some(i) = first_non_finite(prob) {
        return Err(non_finite(OUT_PROB, i));
    }
    if let Some(i) = first_non_finite(scene) {
        return Err(non_finite(OUT_SCENE, i));
    }
    for (k, cand) in out.trajectories.iter_mut().enumerate() {
        for (t, point) in cand.iter_mut().enumerate() {
            let c = &traj[(k * T_F + t) * MODEL_TRAJ_CH..][..MODEL_TRAJ_CH];
            *point = [c[0], c[1], c[3].atan2(c[2]), c[4]];
        }
    }
    out.probabilities.copy_from_slice(prob);
    out.scene_probabilities.copy_from_slice(scene);
    // First maximum wins on ties, so equal inputs always route the same way.
    let mut best = 0;
    for (i, &p) in scene.iter().enumerate() {
        if p > scene[best] {
            best = i;
        }
    }
    out.routed_scene = best as u32;
    for a in 0..N_A {
        let valid = features.agents_mask[a][T_H - 1] == 1;
        out.prediction_mask[a] = u8::from(valid);
        let agent = &pred[a * T_F * PRED_CH..][..T_F * PRED_CH];
        if valid && let Some(i) = first_non_finite(agent) {
            return Err(non_finite(OUT_PRED, a * T_F * PRED_CH + i));
        }
        for (t, point) in out.predictions[a].iter_mut().enumerate() {
            *point = if valid {
                let c = &agent[t * PRED_CH..][..PRED_CH];
                [c[0], c[1], c[3].atan2(c[2])]
            } else {
                [0.0; PRED_CH - 1]
            };
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Raw {
        traj: Vec<f32>,
        prob: Vec<f32>,
        scene: Vec<f32>,
        pred: Vec<f32>,
    }

    fn raw() -> Raw {
        Raw {
            traj: vec![0.0; TRAJ_LEN],
            prob: vec![1.0 / K_A as f32; K_A],
            scene: vec![0.1, 0.1, 0.1, 0.3, 0.3, 0.05, 0.05],
            pred: vec![0.0; PRED_LEN],
        }
    }

    fn run(r: &Raw, f: &FeatureTensors) -> (Box<PlanCandidates>, Result<(), InferError>) {
        let mut out = PlanCandidates::boxed_zeroed();
        let res = write_candidates(&r.traj, &r.prob, &r.scene, &r.pred, f, &mut out);
        (out, res)
    }

    #[test]
    fn input_views_alias_the_feature_tensors() {
        // needs the real runtime: creating an OrtValue is an ONNX Runtime call
        let Some(lib) = std::env::var_os("ORT_DYLIB_PATH") else {
            panic!("ORT_DYLIB_PATH is not set: run `source scripts/env.sh` first");
        };
        crate::init_runtime(Some(Path::new(&lib))).expect("ONNX Runtime loads");
        let f = golden_features();
        let views = input_views(&f).expect("views");
        let fields: [*const u8; 11] = [
            f.ego_state.as_ptr().cast(),
            f.agents.as_ptr().cast(),
            f.agents_mask.as_ptr().cast(),
            f.static_objects.as_ptr().cast(),
            f.static_mask.as_ptr().cast(),
            f.map_points.as_ptr().cast(),
            f.map_points_mask.as_ptr().cast(),
            f.map_attrs.as_ptr().cast(),
            f.map_mask.as_ptr().cast(),
            f.reference_line.as_ptr().cast(),
            f.reference_mask.as_ptr().cast(),
        ];
        for (i, (view, field)) in views.iter().zip(fields).enumerate() {
            let data: *const u8 = match view.try_extract_tensor::<f32>() {
                Ok((_, d)) => d.as_ptr().cast(),
                Err(_) => view.try_extract_tensor::<u8>().expect("u8 mask").1.as_ptr(),
            };
            assert_eq!(data, field, "input {i} is a copy");
        }
    }

    #[test]
    fn converts_cos_sin_to_heading_and_keeps_position_and_speed() {
        let mut r = raw();
        let f = FeatureTensors::boxed_zeroed();
        // candidate 2, step 5: heading +90 deg; candidate 3, step 0: heading 180 deg
        let at = |k: usize, t: usize| (k * T_F + t) * MODEL_TRAJ_CH;
        r.traj[at(2, 5)..at(2, 5) + 5].copy_from_slice(&[1.5, 2.5, 0.0, 1.0, 7.0]);
        r.traj[at(3, 0)..at(3, 0) + 5].copy_from_slice(&[-1.0, 0.0, -1.0, 0.0, 0.5]);
        let (out, res) = run(&r, &f);
        assert_eq!(res, Ok(()));
        let p = out.trajectories[2][5];
        assert_eq!([p[0], p[1], p[3]], [1.5, 2.5, 7.0]);
        assert!((p[2] - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert!((out.trajectories[3][0][2] - std::f32::consts::PI).abs() < 1e-6);
    }

    #[test]
    fn routes_to_the_first_most_probable_scene() {
        let r = raw();
        let f = FeatureTensors::boxed_zeroed();
        let (out, _) = run(&r, &f);
        assert_eq!(out.routed_scene, 3);
        assert_eq!(out.scene_probabilities[4], 0.3);
    }

    #[test]
    fn predictions_only_for_agents_valid_now() {
        let mut r = raw();
        let mut f = FeatureTensors::boxed_zeroed();
        f.agents_mask[0][T_H - 1] = 1;
        f.agents_mask[1][0] = 1; // seen before, not now
        for a in 0..2 {
            let base = a * T_F * PRED_CH;
            r.pred[base..base + 4].copy_from_slice(&[3.0, 4.0, 0.0, -1.0]);
        }
        let (out, res) = run(&r, &f);
        assert_eq!(res, Ok(()));
        assert_eq!(&out.prediction_mask[..2], &[1, 0]);
        assert_eq!(out.predictions[0][0][..2], [3.0, 4.0]);
        assert!((out.predictions[0][0][2] + std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!(out.predictions[1][0], [0.0; 3]);
    }

    #[test]
    fn non_finite_values_are_reported_where_they_are() {
        let f = FeatureTensors::boxed_zeroed();
        let mut r = raw();
        r.traj[17] = f32::NAN;
        assert_eq!(
            run(&r, &f).1,
            Err(InferError::NonFiniteOutput {
                output: "trajectories",
                index: 17
            })
        );
        let mut r = raw();
        r.scene[6] = f32::INFINITY;
        assert_eq!(
            run(&r, &f).1,
            Err(InferError::NonFiniteOutput {
                output: "scene_probabilities",
                index: 6
            })
        );
        // a NaN prediction of a padded agent is never read downstream: not an error
        let mut r = raw();
        r.pred[5 * T_F * PRED_CH] = f32::NAN;
        assert_eq!(run(&r, &f).1, Ok(()));
    }
}
