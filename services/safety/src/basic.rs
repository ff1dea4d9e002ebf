//! The "basic" post-processor: the most probable candidate that passes the kinematic checks.

use crate::limits::{KinematicLimits, check_candidate};
use crate::transform::ego_to_map;
use crate::{Choice, NoCandidate, PostProcessor};
use ipc_types::prelude::*;

/// Ranks candidates by learned probability (ties: lower index first) and takes the first that
/// passes [`check_candidate`], transformed into the map frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BasicPostProcessor {
    limits: KinematicLimits,
}

impl BasicPostProcessor {
    pub fn new(limits: KinematicLimits) -> Self {
        BasicPostProcessor { limits }
    }
}

/// Writes the indices of the candidates into `order`, most probable first, and returns how many
/// there are. Stable (equal probabilities keep index order, so the choice is deterministic), and
/// an insertion sort: 24 entries, and no scratch memory, so no allocation per frame.
pub(crate) fn rank_by_probability(candidates: &PlanCandidates, order: &mut [usize; K_A]) -> usize {
    let n = (candidates.candidate_count as usize).min(K_A);
    let p = &candidates.probabilities;
    for i in 0..n {
        order[i] = i;
        let mut j = i;
        while j > 0 && p[order[j - 1]].total_cmp(&p[order[j]]).is_lt() {
            order.swap(j - 1, j);
            j -= 1;
        }
    }
    n
}

/// The ego's current speed along its heading from a perception frame.
pub(crate) fn ego_speed_mps(frame: &PerceptionFrame) -> f64 {
    let s = &frame.ego.history[T_H - 1];
    s.vx * s.heading.cos() + s.vy * s.heading.sin()
}

impl PostProcessor for BasicPostProcessor {
    fn name(&self) -> &'static str {
        "basic"
    }

    fn process(
        &mut self,
        candidates: &PlanCandidates,
        frame: Option<&PerceptionFrame>,
        out: &mut SafeTrajectory,
    ) -> Result<Choice, NoCandidate> {
        let mut order = [0usize; K_A];
        let n = rank_by_probability(candidates, &mut order);
        let order = &order[..n];
        let v0 = frame.map(ego_speed_mps);
        let mut reasons = reason::NONE;
        for &k in order.iter() {
            match check_candidate(&candidates.trajectories[k], v0, &self.limits) {
                Ok(()) => {
                    for (dst, src) in out.points.iter_mut().zip(&candidates.trajectories[k]) {
                        *dst = ego_to_map(candidates.map_from_ego, *src);
                    }
                    return Ok(Choice {
                        status: plan_status::CANDIDATE,
                        candidate_index: k as i32,
                        probability: candidates.probabilities[k],
                        reasons,
                    });
                }
                Err(v) => {
                    tracing::debug!(candidate = k, "candidate refused: {v}");
                    reasons |= v.reason();
                }
            }
        }
        if n == 0 {
            reasons |= reason::NO_CANDIDATES;
        }
        Err(NoCandidate { reasons })
    }
}
