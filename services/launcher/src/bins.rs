//! Where the stage binaries are: next to the launcher (one `cargo build` puts them all in one
//! target directory), or in `EMOE_BIN_DIR`.

use std::path::{Path, PathBuf};

use crate::LauncherError;

/// The stage binaries in chain order (as cargo names them).
pub const STAGE_BINARIES: [&str; 4] = ["perception-adapter", "tensorizer", "inference", "safety"];

/// Paths of the four stage binaries.
#[derive(Debug, Clone)]
pub struct StageBinaries {
    pub dir: PathBuf,
}

impl StageBinaries {
    /// The binaries in `dir`, else `EMOE_BIN_DIR`, else the launcher's own directory. Fails
    /// naming the missing binary and the command that builds it.
    pub fn find(dir: Option<&Path>) -> Result<Self, LauncherError> {
        let dir = match dir {
            Some(d) => d.to_path_buf(),
            None => match std::env::var_os("EMOE_BIN_DIR") {
                Some(d) => PathBuf::from(d),
                None => {
                    let exe = std::env::current_exe()
                        .map_err(|e| LauncherError::OwnDirectory(Some(e)))?;
                    let Some(parent) = exe.parent() else {
                        return Err(LauncherError::OwnDirectory(None));
                    };
                    parent.to_path_buf()
                }
            },
        };
        let bins = Self { dir };
        for name in STAGE_BINARIES {
            let p = bins.path(name);
            if !p.is_file() {
                return Err(LauncherError::MissingBinary(p));
            }
        }
        Ok(bins)
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_stage_binary_is_named_with_the_command_that_builds_it() {
        let dir = std::env::temp_dir().join(format!("emoe-bins-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let err = StageBinaries::find(Some(&dir)).expect_err("no binaries there");
        match &err {
            LauncherError::MissingBinary(p) => assert_eq!(p, &dir.join("perception-adapter")),
            other => panic!("expected MissingBinary, got {other:?}"),
        }
        assert!(err.to_string().contains("cargo build --release"), "{err}");
        for name in STAGE_BINARIES {
            std::fs::write(dir.join(name), b"").expect("stand-in file");
        }
        let bins = StageBinaries::find(Some(&dir)).expect("all four present");
        assert_eq!(bins.path("safety"), dir.join("safety"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
