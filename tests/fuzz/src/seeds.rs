//! The valid inputs every mutation starts from, built from the repository's real data with the
//! pipeline's own code (each one checked valid here, so a refusal is the mutation's doing).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use ipc_types::{
    ControlRequest, EgoStatus, FeatureTensors, K_A, ObjectList, PerceptionFrame, PlanCandidates,
    StructLayout, Zeroable, contract_hash,
};
use perception_adapter::{FrameBuilder, FrameBuilderConfig, ReplayInputs};
use scenario::Scenario;
use serde_json::Value;

pub struct Seeds {
    /// (parsed, text) of each scenario seed.
    pub scenario_json: Vec<(Value, Vec<u8>)>,
    pub scenario_bincode: Vec<Vec<u8>>,
    pub frames: Vec<Box<PerceptionFrame>>,
    pub tensors: Vec<Box<FeatureTensors>>,
    /// One per frame, answering it.
    pub candidates: Vec<Box<PlanCandidates>>,
    pub ego_status: EgoStatus,
    pub object_list: Box<ObjectList>,
    pub control: Vec<ControlRequest>,
    pub model: Vec<u8>,
    pub planner_toml: String,
    pub layouts: HashMap<String, StructLayout>,
}

/// The real scenarios, smallest first.
pub fn real_scenarios(root: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let dir = root.join("../shared/data/real");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| format!("the real scenarios in {} (the shared data)", dir.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    v.sort_by_key(|p| std::fs::metadata(p).map_or(u64::MAX, |m| m.len()));
    if v.is_empty() {
        bail!("no scenario in {}", dir.display());
    }
    Ok(v)
}

/// A straight-ahead candidate set answering `frame`: every mode at the ego's speed along its
/// heading, probabilities uniform, no predictions.
fn candidates_for(frame: &PerceptionFrame) -> Box<PlanCandidates> {
    let mut c = PlanCandidates::boxed_zeroed();
    c.header = frame.header;
    let cur = frame.ego.history[ipc_types::T_H - 1];
    let v = cur.vx.hypot(cur.vy).clamp(0.0, 30.0) as f32;
    c.map_from_ego = [cur.x, cur.y, cur.heading];
    c.candidate_count = K_A as u32;
    for (k, traj) in c.trajectories.iter_mut().enumerate() {
        let vk = v * (0.6 + 0.4 * k as f32 / K_A as f32);
        for (t, p) in traj.iter_mut().enumerate() {
            *p = [vk * 0.1 * (t + 1) as f32, 0.0, 0.0, vk];
        }
    }
    c.probabilities = [1.0 / K_A as f32; K_A];
    c.scene_probabilities = [1.0 / ipc_types::N_SCENE as f32; ipc_types::N_SCENE];
    c
}

impl Seeds {
    pub fn load(root: &Path) -> anyhow::Result<Seeds> {
        let real = real_scenarios(root)?;
        let mut scenarios: Vec<Scenario> = Vec::new();
        // small seeds parse fast (most of the execs); the smallest real one keeps real shapes
        for (i, lanes) in [(0, 12usize), (1, 40)] {
            let mut g = scenario::GridCity::with_lanes(lanes);
            g.num_steps = 30;
            scenarios.push(g.build(&format!("fuzz-grid-{i}")));
        }
        scenarios.push(Scenario::load(&real[0]).with_context(|| format!("{}", real[0].display()))?);
        let mut scenario_json = Vec::new();
        let mut scenario_bincode = Vec::new();
        for s in &scenarios {
            s.validate()
                .with_context(|| format!("seed scenario {} is invalid", s.id))?;
            let text = serde_json::to_vec(s)?;
            scenario_json.push((serde_json::from_slice(&text)?, text));
            scenario_bincode.push(s.to_bincode_bytes().map_err(anyhow::Error::msg)?);
        }

        let mut tensorizer = tensorizer::Tensorizer::new(tensorizer::TensorizerConfig::default());
        let mut frames = Vec::new();
        let mut tensors = Vec::new();
        let mut candidates = Vec::new();
        let mut all = scenarios;
        for p in real.iter().skip(1) {
            all.push(Scenario::load(p).with_context(|| format!("{}", p.display()))?);
        }
        for s in &all {
            let mut b = FrameBuilder::new(s, FrameBuilderConfig::default())?;
            let ego = s.ego();
            let valid: Vec<usize> = (0..s.num_steps).filter(|&t| ego.is_valid(t)).collect();
            for &t in [valid.len() / 3, 2 * valid.len() / 3]
                .iter()
                .filter_map(|&i| valid.get(i))
            {
                let mut f = PerceptionFrame::boxed_zeroed();
                b.build_logged(t, 1 + frames.len() as u64, &mut f)?;
                ipc_types::validate_perception_frame(&f, None)
                    .with_context(|| format!("seed frame of {} step {t}", s.id))?;
                let mut ft = FeatureTensors::boxed_zeroed();
                tensorizer.tensorize(&f, &mut ft)?;
                let c = candidates_for(&f);
                ipc_types::validate_plan_candidates(&c, None)
                    .with_context(|| format!("seed candidates of {} step {t}", s.id))?;
                frames.push(f);
                tensors.push(ft);
                candidates.push(c);
            }
        }
        if frames.is_empty() {
            bail!("no seed frame could be built");
        }

        let first_real = &all[2];
        let mut inputs = ReplayInputs::new(first_real, FrameBuilderConfig::default())?;
        let ego = first_real.ego();
        let t = (0..first_real.num_steps)
            .filter(|&t| ego.is_valid(t))
            .nth(20)
            .context("the first real scenario has no step 20 with the ego")?;
        let mut ego_status = EgoStatus::default();
        let mut object_list = ObjectList::boxed_zeroed();
        inputs.fill(t, &mut ego_status, &mut object_list)?;
        ipc_types::validate_ego_status(&ego_status, None).context("seed EgoStatus")?;
        ipc_types::validate_object_list(&object_list, None).context("seed ObjectList")?;

        let model_path = root.join("models/build/emoe-untrained.onnx");
        let model = std::fs::read(&model_path)
            .with_context(|| format!("{} (made by scripts/setup.sh)", model_path.display()))?;
        let planner_toml = std::fs::read_to_string(root.join("config/planner.toml"))?;
        ipc_link::PlannerConfig::parse(&planner_toml)
            .map_err(anyhow::Error::msg)
            .context("config/planner.toml as a seed")?;
        let control = vec![
            ControlRequest::status(),
            ControlRequest::load_model("models/build/emoe.onnx")?,
            ControlRequest::load_model(&"m/".repeat(100))?,
        ];
        for r in &control {
            ipc_types::validate_control_request(r).context("seed control request")?;
            debug_assert_eq!(r.contract_hash, contract_hash());
        }
        let layouts = ipc_types::layouts()
            .into_iter()
            .map(|l| (l.name.clone(), l))
            .collect();
        Ok(Seeds {
            scenario_json,
            scenario_bincode,
            frames,
            tensors,
            candidates,
            ego_status,
            object_list,
            control,
            model,
            planner_toml,
            layouts,
        })
    }
}
