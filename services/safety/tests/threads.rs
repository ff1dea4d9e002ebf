//! The scoring stage answers the same on any number of threads: every frame of the real
//! scenarios, with the most probable candidate kept where safe (the shipped tuning) and with
//! every candidate always scored (each frame then takes the threaded path), on 1, 2 and 3
//! threads; the published trajectories are compared bit for bit.

mod common;

use common::{RealFrames, load, real_scenarios};
use ipc_types::prelude::*;
use safety::{KinematicLimits, PostProcessor, ScoringConfig, ScoringPostProcessor};

/// What a frame's answer is: the choice (status, index, reasons) or the refusal's reasons, and
/// the published points' bits.
fn answer(r: &Result<safety::Choice, safety::NoCandidate>, out: &SafeTrajectory) -> String {
    let bits: Vec<u64> = out
        .points
        .as_flattened()
        .iter()
        .map(|v| v.to_bits())
        .collect();
    format!("{r:?} {bits:?}")
}

#[test]
fn every_thread_count_publishes_the_same_plans() {
    let scenarios = real_scenarios();
    assert!(
        !scenarios.is_empty(),
        "real scenarios in ../shared/data/real"
    );
    let mut threaded_frames = 0;
    for path in scenarios.iter().take(3) {
        let scn = load(path);
        for keep in [true, false] {
            let config = |threads| ScoringConfig {
                threads,
                keep_most_probable_when_safe: keep,
                ..ScoringConfig::default()
            };
            let mut posts: Vec<ScoringPostProcessor> = [1, 2, 3]
                .map(|t| ScoringPostProcessor::new(KinematicLimits::default(), config(t)))
                .into();
            let mut frames = RealFrames::new(&scn);
            let mut out = SafeTrajectory::boxed_zeroed();
            for t in frames.steps() {
                if !frames.build(t) {
                    continue;
                }
                let mut answers = posts.iter_mut().map(|p| {
                    *out = *SafeTrajectory::boxed_zeroed();
                    let r = p.process(&frames.candidates, Some(&frames.frame), &mut out);
                    answer(&r, &out)
                });
                let one = answers.next().expect("three post-processors");
                for (k, other) in answers.enumerate() {
                    assert_eq!(
                        one,
                        other,
                        "{}: step {t}, {} threads",
                        path.display(),
                        k + 2
                    );
                }
                threaded_frames += usize::from(!keep);
            }
        }
    }
    assert!(
        threaded_frames > 100,
        "{threaded_frames} frames took the threaded path"
    );
}
