//! Fuzzing of every border where bytes from outside come in, through the code that takes them
//! in the pipeline, on stable Rust.
//!
//! No coverage-guided fuzzer runs on this toolchain (cargo-fuzz and afl.rs need nightly
//! compiler flags), so this is a **structure-aware mutation fuzzer**: each target starts from
//! real, valid inputs (the real Argoverse 2 scenarios, a small grid city, frames and tensors
//! built from them, the untrained model file, `config/planner.toml`, well-formed control
//! requests) and mutates them the way broken producers do: JSON values replaced by other types,
//! huge, negative or non-finite numbers, keys dropped, arrays cut or grown; message fields
//! chosen from the contract's layout table and overwritten with NaN, infinities, extreme and
//! random values; bytes flipped, cut, repeated and spliced. Every input goes the whole way an
//! accepted one goes in the pipeline (a scenario is parsed, validated, prepared and a frame
//! built from it; a frame is validated and tensorized; candidates are validated and
//! post-processed; a model file is checked and, for a share of the accepted ones, loaded by
//! ONNX Runtime and warmed up), and what comes out of an accepted input must itself be valid.
//!
//! A **crash** is a panic anywhere on that way, or an accepted input whose output breaks the
//! contract. A hang is caught by the driver's watchdog (`fuzz-borders`). Every refusal is
//! counted by its reason. Inputs are reproducible: exec `i` of target `t` under seed `s` is
//! built from an RNG seeded by `(s, t, i)` alone.

use std::collections::BTreeMap;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};

use ipc_types::{
    ControlRequest, EgoStatus, FeatureTensors, ObjectList, PerceptionFrame, PlanCandidates,
    SafeTrajectory, Zeroable, validate_control_request, validate_ego_status,
    validate_feature_tensors, validate_object_list, validate_perception_frame,
    validate_safe_trajectory,
};
use scenario::Scenario;

pub mod mutate;
pub mod seeds;

use mutate::Rng;
use seeds::Seeds;

/// The borders fuzzed, each with the pipeline code that takes its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Target {
    /// Scenario JSON: parse, validate, prepare the map, build a frame.
    ScenarioJson,
    /// The scenario's bincode twin: decode, validate, prepare, build a frame.
    ScenarioBincode,
    /// PerceptionFrame from the adapter: validate, tensorize, validate the tensors.
    PerceptionFrame,
    /// FeatureTensors from the tensorizer: validate.
    FeatureTensors,
    /// PlanCandidates from inference: validate, post-process (`basic`), validate the plan.
    PlanCandidates,
    /// The live feed's EgoStatus: validate.
    EgoStatus,
    /// The live feed's ObjectList: validate.
    ObjectList,
    /// Control requests to the inference stage: validate.
    ControlRequest,
    /// Model files: the ONNX structure check, then (a share) ONNX Runtime load and warm-up.
    OnnxModel,
    /// planner.toml: parse and validate.
    PlannerToml,
}

impl Target {
    pub const ALL: [Target; 10] = [
        Target::ScenarioJson,
        Target::ScenarioBincode,
        Target::PerceptionFrame,
        Target::FeatureTensors,
        Target::PlanCandidates,
        Target::EgoStatus,
        Target::ObjectList,
        Target::ControlRequest,
        Target::OnnxModel,
        Target::PlannerToml,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Target::ScenarioJson => "scenario_json",
            Target::ScenarioBincode => "scenario_bincode",
            Target::PerceptionFrame => "perception_frame",
            Target::FeatureTensors => "feature_tensors",
            Target::PlanCandidates => "plan_candidates",
            Target::EgoStatus => "ego_status",
            Target::ObjectList => "object_list",
            Target::ControlRequest => "control_request",
            Target::OnnxModel => "onnx_model",
            Target::PlannerToml => "planner_toml",
        }
    }

    pub fn from_name(name: &str) -> Option<Target> {
        Target::ALL.into_iter().find(|t| t.name() == name)
    }

    fn index(self) -> u64 {
        Target::ALL.iter().position(|t| *t == self).unwrap_or(0) as u64
    }
}

/// What one input led to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Taken in, and what came out of it is valid.
    Accepted,
    /// Refused with a clear error; the reason's class (the error variant, and the field where
    /// the error names one).
    Refused(String),
    /// A contract broken without a panic: an accepted input whose output is invalid.
    Broken(String),
}

/// One crash: the input can be rebuilt from `(seed, target, exec)`.
#[derive(Debug, Clone)]
pub struct Crash {
    pub exec: u64,
    pub what: String,
    /// Where the input was written, when the driver was given a directory.
    pub saved: Option<PathBuf>,
}

/// The counts of one target's run.
#[derive(Debug, Clone, Default)]
pub struct TargetReport {
    pub execs: u64,
    pub accepted: u64,
    pub refused: u64,
    pub crashes: Vec<Crash>,
    pub reasons: BTreeMap<String, u64>,
    /// Model files ONNX Runtime loaded (the `OnnxModel` target's deep share).
    pub deep_loads: u64,
    pub seconds: f64,
}

/// The class of an error for the report: its Debug variant name, plus the field it names.
pub fn reason_class(debug: &str) -> String {
    let variant: String = debug
        .chars()
        .take_while(|c| c.is_alphanumeric() || *c == '_')
        .collect();
    let field = debug
        .split("field: \"")
        .nth(1)
        .and_then(|r| r.split('"').next());
    match field {
        Some(f) => format!("{variant} {f}"),
        None => variant,
    }
}

/// serde_json's message without positions and quoted values: "invalid type", "missing field".
fn json_class(message: &str) -> String {
    let m = message.split(" at line").next().unwrap_or(message);
    let words: Vec<&str> = m.split_whitespace().take(2).collect();
    let head = words.join(" ");
    head.trim_end_matches([':', ',']).to_string()
}

/// The state a target keeps between inputs (built once: the consumers the pipeline uses).
pub struct Fuzzer {
    seeds: Seeds,
    seed: u64,
    tensorizer: tensorizer::Tensorizer,
    model_dir: PathBuf,
    inference: Option<inference::InferenceConfig>,
    /// Every this many accepted model files, one is loaded by ONNX Runtime.
    pub deep_load_every: u64,
    accepted_models: u64,
    deep_loads: u64,
}

impl Fuzzer {
    /// Seeds from the repository at `root` (real scenarios under `root/../shared/data/real`,
    /// the model under `root/models/build`, `root/config/planner.toml`); scratch files in
    /// `scratch`.
    pub fn new(root: &Path, scratch: &Path, seed: u64) -> anyhow::Result<Fuzzer> {
        let seeds = Seeds::load(root)?;
        std::fs::create_dir_all(scratch)?;
        let inference = std::env::var_os("ORT_DYLIB_PATH").map(|_| {
            let mut c = inference::InferenceConfig::new(scratch.join("model.onnx"));
            c.intra_threads = 1;
            c.warmup_runs = 1;
            c
        });
        Ok(Fuzzer {
            seeds,
            seed,
            tensorizer: tensorizer::Tensorizer::new(tensorizer::TensorizerConfig::default()),
            model_dir: scratch.to_path_buf(),
            inference,
            deep_load_every: 16,
            accepted_models: 0,
            deep_loads: 0,
        })
    }

    /// Whether model files are also loaded by ONNX Runtime (ORT_DYLIB_PATH set).
    pub fn loads_models(&self) -> bool {
        self.inference.is_some()
    }

    /// The RNG of exec `exec` of `target`: the input depends on these three numbers only.
    pub fn rng_for(&self, target: Target, exec: u64) -> Rng {
        Rng::new(
            self.seed
                ^ target.index().wrapping_mul(0x9e37_79b9_7f4a_7c15)
                ^ exec.wrapping_mul(0xd1b5_4a32_d192_ed03),
        )
    }

    /// The bytes of exec `exec` of `target` (for the byte-input targets; the message targets
    /// mutate in place and have no byte form worth saving beyond their seed and exec index).
    pub fn input_bytes(&self, target: Target, exec: u64) -> Option<Vec<u8>> {
        let mut rng = self.rng_for(target, exec);
        match target {
            Target::ScenarioJson => Some(mutate::json_input(&self.seeds.scenario_json, &mut rng)),
            Target::ScenarioBincode => {
                Some(mutate::byte_input(&self.seeds.scenario_bincode, &mut rng))
            }
            Target::OnnxModel => Some(mutate::model_input(&self.seeds.model, &mut rng)),
            Target::PlannerToml => Some(mutate::toml_input(&self.seeds.planner_toml, &mut rng)),
            _ => None,
        }
    }

    /// Runs exec `exec` of `target` and says what became of it. Panics propagate (the caller
    /// catches them).
    pub fn exec(&mut self, target: Target, exec: u64) -> Outcome {
        let mut rng = self.rng_for(target, exec);
        match target {
            Target::ScenarioJson => {
                let bytes = mutate::json_input(&self.seeds.scenario_json, &mut rng);
                match Scenario::from_json_bytes(&bytes) {
                    Err((_field, message)) => {
                        Outcome::Refused(format!("json {}", json_class(&message)))
                    }
                    Ok(s) => self.scenario_consumer(&s),
                }
            }
            Target::ScenarioBincode => {
                let bytes = mutate::byte_input(&self.seeds.scenario_bincode, &mut rng);
                match Scenario::from_bincode_bytes(&bytes) {
                    Err(e) => Outcome::Refused(format!("bincode {}", reason_class(&e))),
                    Ok(s) => self.scenario_consumer(&s),
                }
            }
            Target::PerceptionFrame => {
                let seed = &self.seeds.frames[rng.below(self.seeds.frames.len())];
                let mut frame = PerceptionFrame::boxed_zeroed();
                *frame = **seed;
                mutate::message(
                    &mut *frame,
                    "PerceptionFrame",
                    &self.seeds.layouts,
                    &mut rng,
                );
                if let Err(e) = validate_perception_frame(&frame, None) {
                    return Outcome::Refused(reason_class(&format!("{e:?}")));
                }
                let mut out = FeatureTensors::boxed_zeroed();
                match self.tensorizer.tensorize(&frame, &mut out) {
                    Err(e) => Outcome::Broken(format!("a valid frame failed to tensorize: {e}")),
                    Ok(_) => match validate_feature_tensors(&out, None) {
                        Ok(()) => Outcome::Accepted,
                        Err(e) => {
                            Outcome::Broken(format!("a valid frame made invalid tensors: {e}"))
                        }
                    },
                }
            }
            Target::FeatureTensors => {
                let seed = &self.seeds.tensors[rng.below(self.seeds.tensors.len())];
                let mut t = FeatureTensors::boxed_zeroed();
                *t = **seed;
                mutate::message(&mut *t, "FeatureTensors", &self.seeds.layouts, &mut rng);
                match validate_feature_tensors(&t, None) {
                    Ok(()) => Outcome::Accepted,
                    Err(e) => Outcome::Refused(reason_class(&format!("{e:?}"))),
                }
            }
            Target::PlanCandidates => {
                // the safety stage's own logic: validation, the post-processor, the fallback
                let i = rng.below(self.seeds.candidates.len());
                let mut c = PlanCandidates::boxed_zeroed();
                *c = *self.seeds.candidates[i];
                mutate::message(&mut *c, "PlanCandidates", &self.seeds.layouts, &mut rng);
                let frame = &self.seeds.frames[i];
                let mut stage = match safety::Supervisor::new(safety::SafetyConfig::default()) {
                    Ok(s) => s,
                    Err(e) => return Outcome::Broken(format!("the default safety config: {e}")),
                };
                let mut out = SafeTrajectory::boxed_zeroed();
                let o = stage.on_candidates(&c, Some(frame), 0, &mut out);
                if let Err(e) = validate_safe_trajectory(&out, None) {
                    return Outcome::Broken(format!(
                        "the safety stage published an invalid plan (status {}, reasons {:?}): {e}",
                        o.status,
                        ipc_link::reason_names(o.reasons)
                    ));
                }
                if o.status == ipc_types::plan_status::CANDIDATE {
                    Outcome::Accepted
                } else {
                    Outcome::Refused(format!(
                        "{} {}",
                        ipc_types::plan_status::name(o.status),
                        ipc_link::reason_names(o.reasons).join("+")
                    ))
                }
            }
            Target::EgoStatus => {
                let mut e = EgoStatus::boxed_zeroed();
                *e = self.seeds.ego_status;
                mutate::message(&mut *e, "EgoStatus", &self.seeds.layouts, &mut rng);
                match validate_ego_status(&e, None) {
                    Ok(()) => Outcome::Accepted,
                    Err(err) => Outcome::Refused(reason_class(&format!("{err:?}"))),
                }
            }
            Target::ObjectList => {
                let mut l = ObjectList::boxed_zeroed();
                *l = *self.seeds.object_list;
                mutate::message(&mut *l, "ObjectList", &self.seeds.layouts, &mut rng);
                match validate_object_list(&l, None) {
                    Ok(()) => Outcome::Accepted,
                    Err(err) => Outcome::Refused(reason_class(&format!("{err:?}"))),
                }
            }
            Target::ControlRequest => {
                let seed = self.seeds.control[rng.below(self.seeds.control.len())];
                let mut r = ControlRequest::boxed_zeroed();
                *r = seed;
                mutate::message(&mut *r, "ControlRequest", &self.seeds.layouts, &mut rng);
                match validate_control_request(&r) {
                    Ok(_) => Outcome::Accepted,
                    Err(e) => Outcome::Refused(reason_class(&format!("{e:?}"))),
                }
            }
            Target::OnnxModel => {
                let bytes = mutate::model_input(&self.seeds.model, &mut rng);
                match inference::check_model_file(&bytes) {
                    inference::FileCheck::Ok => {}
                    other => {
                        return Outcome::Refused(format!(
                            "file check {}",
                            reason_class(&format!("{other:?}"))
                        ));
                    }
                }
                self.accepted_models += 1;
                let Some(config) = &self.inference else {
                    return Outcome::Accepted;
                };
                if !self.accepted_models.is_multiple_of(self.deep_load_every) {
                    return Outcome::Accepted;
                }
                let path = self.model_dir.join("model.onnx");
                if let Err(e) = std::fs::write(&path, &bytes) {
                    return Outcome::Broken(format!(
                        "cannot write the scratch model {}: {e}",
                        path.display()
                    ));
                }
                self.deep_loads += 1;
                match inference::Model::load_path(config, &path) {
                    Ok(_) => Outcome::Accepted,
                    Err(e) => Outcome::Refused(format!("load {}", reason_class(&format!("{e:?}")))),
                }
            }
            Target::PlannerToml => {
                let bytes = mutate::toml_input(&self.seeds.planner_toml, &mut rng);
                let Ok(text) = std::str::from_utf8(&bytes) else {
                    // PlannerConfig::load reads a String: the file's bytes must be UTF-8 first
                    return Outcome::Refused("not utf-8".into());
                };
                match ipc_link::PlannerConfig::parse(text) {
                    Ok(_) => Outcome::Accepted,
                    Err(e) => Outcome::Refused(format!("config {}", toml_class(&e))),
                }
            }
        }
    }

    /// A decoded scenario the way the pipeline takes it: validated, its map prepared, and a
    /// frame built at its first step with the ego (which must itself validate).
    fn scenario_consumer(&mut self, s: &Scenario) -> Outcome {
        if let Err(e) = s.validate() {
            return Outcome::Refused(format!("scenario {}", reason_class(&format!("{e:?}"))));
        }
        let mut builder = match perception_adapter::FrameBuilder::new(s, Default::default()) {
            Ok(b) => b,
            Err(e) => {
                return Outcome::Refused(format!("builder {}", reason_class(&format!("{e:?}"))));
            }
        };
        let ego = s.ego();
        let Some(step) = (0..s.num_steps).find(|&t| ego.is_valid(t)) else {
            return Outcome::Refused("no step with the ego".into());
        };
        let mut frame = PerceptionFrame::boxed_zeroed();
        match builder.build_logged(step, 1, &mut frame) {
            Err(e) => Outcome::Refused(format!("frame {}", reason_class(&format!("{e:?}")))),
            Ok(_) => match validate_perception_frame(&frame, None) {
                Ok(()) => Outcome::Accepted,
                Err(e) => Outcome::Broken(format!("a valid scenario built an invalid frame: {e}")),
            },
        }
    }

    /// Runs `execs` inputs of `target` from exec `first` on, catching panics; `save` is where
    /// crashing byte inputs are written.
    pub fn run(
        &mut self,
        target: Target,
        first: u64,
        execs: u64,
        save: Option<&Path>,
    ) -> TargetReport {
        let started = std::time::Instant::now();
        let loads_before = self.deep_loads;
        let mut r = TargetReport::default();
        for exec in first..first + execs {
            let result = std::panic::catch_unwind(AssertUnwindSafe(|| self.exec(target, exec)));
            r.execs += 1;
            let crash = match result {
                Ok(Outcome::Accepted) => {
                    r.accepted += 1;
                    None
                }
                Ok(Outcome::Refused(reason)) => {
                    r.refused += 1;
                    *r.reasons.entry(reason).or_default() += 1;
                    None
                }
                Ok(Outcome::Broken(what)) => Some(what),
                Err(panic) => Some(format!("panic: {}", panic_message(&panic))),
            };
            if let Some(what) = crash {
                let saved = save.and_then(|dir| {
                    let bytes = self.input_bytes(target, exec)?;
                    let p = dir.join(format!("{}-{}-{exec}.bin", target.name(), self.seed));
                    std::fs::create_dir_all(dir).ok()?;
                    std::fs::write(&p, bytes).ok()?;
                    Some(p)
                });
                r.crashes.push(Crash { exec, what, saved });
            }
        }
        r.deep_loads = self.deep_loads - loads_before;
        r.seconds = started.elapsed().as_secs_f64();
        r
    }
}

fn toml_class(message: &str) -> String {
    // "TOML parse error at line 3, column 1\n...": the kind is on the last line
    let last = message
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or(message);
    let cleaned: String = last
        .split(['`', '\'', '"'])
        .step_by(2)
        .collect::<Vec<_>>()
        .join("_");
    cleaned
        .split_whitespace()
        .take(4)
        .collect::<Vec<_>>()
        .join(" ")
}

/// The text of a caught panic.
pub fn panic_message(panic: &Box<dyn std::any::Any + Send>) -> String {
    if let Some(s) = panic.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = panic.downcast_ref::<String>() {
        s.clone()
    } else {
        "non-string panic".into()
    }
}
