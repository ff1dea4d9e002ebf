//! What the workspace's tests share, so each fact is written once:
//!
//! - [`repo_root`], [`shared_dir`]: where the repository and its `../shared` folder are;
//! - [`real_scenarios`]: the five real Argoverse 2 recordings of `../shared/data/real`, sorted;
//! - [`require_file`]: a precondition that fails the test with the instruction to fix it (no
//!   test skips silently).
//!
//! std only: any crate of the workspace, the lowest included, takes it as a dev-dependency.

use std::path::{Path, PathBuf};

/// How many real recordings `../shared/data/real` holds.
pub const REAL_SCENARIO_COUNT: usize = 5;

/// The repository's root (the folder of the workspace's `Cargo.toml`).
pub fn repo_root() -> PathBuf {
    // this crate lives at tests/support
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap_or_else(|_| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."))
}

/// The `shared` folder beside the repository (data, research notes).
pub fn shared_dir() -> PathBuf {
    repo_root().join("../shared")
}

/// The folder of the real recordings.
pub fn real_scenario_dir() -> PathBuf {
    shared_dir().join("data/real")
}

/// The real recordings (`../shared/data/real/*.json`), sorted by name. Panics with what to do
/// when the folder is missing or does not hold the five files.
pub fn real_scenarios() -> Vec<PathBuf> {
    let dir = real_scenario_dir();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| {
            panic!(
                "the real scenarios belong in {} ({e}): check out the project's shared folder \
                 beside the repository",
                dir.display()
            )
        })
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    assert_eq!(
        files.len(),
        REAL_SCENARIO_COUNT,
        "expected {REAL_SCENARIO_COUNT} real scenarios in {}, found {files:?}",
        dir.display()
    );
    files
}

/// `path` (relative to the repository root unless absolute), which must exist; else the test
/// fails with `how` (the command that makes it).
pub fn require_file(path: impl AsRef<Path>, how: &str) -> PathBuf {
    let p = path.as_ref();
    let p = if p.is_absolute() {
        p.to_path_buf()
    } else {
        repo_root().join(p)
    };
    assert!(p.exists(), "{} is missing: {how}", p.display());
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_repository_and_the_five_recordings() {
        assert!(repo_root().join("Cargo.toml").is_file());
        let files = real_scenarios();
        assert!(files.windows(2).all(|w| w[0] < w[1]), "sorted");
        assert!(files.iter().all(|f| f.is_file()));
    }

    #[test]
    #[should_panic(expected = "is missing: make it with")]
    fn a_missing_precondition_fails_with_the_instruction() {
        require_file("no/such/file", "make it with `true`");
    }
}
