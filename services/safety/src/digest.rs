//! A digest of published answers, to tell whether two builds or settings publish the same plans
//! frame by frame (the examples' "same answers" column).

use ipc_types::SafeTrajectory;

/// FNV-1a 64's offset basis: the digest of no answers.
pub const ANSWERS_DIGEST_START: u64 = 0xcbf2_9ce4_8422_2325;

/// Folds one answer into an FNV-1a 64 digest: its points' bits, status and candidate index, and
/// with `with_reasons` its reason bits too (left out where a build may judge fewer candidates
/// for the same plan).
pub fn fold_answer(digest: &mut u64, out: &SafeTrajectory, with_reasons: bool) {
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            *digest = (*digest ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    };
    for p in out.points.iter().flatten() {
        eat(&p.to_le_bytes());
    }
    eat(&[out.status]);
    eat(&out.candidate_index.to_le_bytes());
    if with_reasons {
        eat(&out.reasons.to_le_bytes());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::Zeroable;

    #[test]
    fn the_digest_sees_the_points_and_the_reasons_only_when_asked() {
        let a = SafeTrajectory::boxed_zeroed();
        let mut b = SafeTrajectory::boxed_zeroed();
        b.reasons = 1;
        let digest = |t: &SafeTrajectory, with_reasons: bool| {
            let mut d = ANSWERS_DIGEST_START;
            fold_answer(&mut d, t, with_reasons);
            d
        };
        assert_eq!(digest(&a, false), digest(&b, false));
        assert_ne!(digest(&a, true), digest(&b, true));
        b.points[3][1] = 0.5;
        assert_ne!(digest(&a, false), digest(&b, false));
    }
}
