//! Shared by the integration tests: the real ONNX Runtime and model files made from the real
//! exported model. A missing runtime, venv or model fails the test with what to do, never a pass.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `ORT_DYLIB_PATH`, which must name an existing file.
pub fn ort_dylib() -> PathBuf {
    let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) else {
        panic!(
            "ORT_DYLIB_PATH is not set: these tests need the real ONNX Runtime; \
             run `source scripts/env.sh` first"
        );
    };
    let p = PathBuf::from(p);
    assert!(p.is_file(), "ORT_DYLIB_PATH={} does not exist", p.display());
    p
}

/// The real exported model: `EMOE_TEST_MODEL`, else `models/build/emoe-untrained.onnx`.
pub fn base_model() -> PathBuf {
    let p = std::env::var_os("EMOE_TEST_MODEL")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("models/build/emoe-untrained.onnx"));
    assert!(
        p.is_file(),
        "no exported model at {}: run `bash scripts/setup.sh` or, in the venv, \
         `cd models && python -m emoe.export --out build/emoe-untrained.onnx --seed 0` \
         (or set EMOE_TEST_MODEL)",
        p.display()
    );
    p
}

fn python() -> PathBuf {
    let Some(venv) = std::env::var_os("EMOE_VENV").filter(|p| !p.is_empty()) else {
        panic!(
            "EMOE_VENV is not set: run `source scripts/env.sh` (the tests build model files with its `onnx`)"
        );
    };
    PathBuf::from(venv).join("bin/python")
}

/// The directory of test models (see `make_models.py`), built once per base model and reused.
pub fn fixtures() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let base = base_model();
        let meta = std::fs::metadata(&base).expect("stat base model");
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/make_models.py");
        let script_len = std::fs::metadata(&script).map(|m| m.len()).unwrap_or(0);
        let mtime = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos());
        let key = format!(
            "{}-{mtime}-{script_len}-{}",
            meta.len(),
            ipc_types::contract_hash_hex()
        );
        let root = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("inference-fixtures");
        let dir = root.join(&key);
        if dir.join("small-b.onnx").is_file() {
            return dir;
        }
        // Build in a private directory and rename: parallel test binaries never see half a set.
        let tmp = root.join(format!("tmp-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        let status = std::process::Command::new(python())
            .arg(&script)
            .arg("--base")
            .arg(&base)
            .arg("--out")
            .arg(&tmp)
            .arg("--contract")
            .arg(workspace_root().join("models/emoe/contract.json"))
            .status()
            .expect("run make_models.py");
        assert!(status.success(), "make_models.py failed: {status}");
        if std::fs::rename(&tmp, &dir).is_err() {
            // another test binary won the race; its set is as good
            let _ = std::fs::remove_dir_all(&tmp);
        }
        // sets for an older base model or script are never used again (~125 MB each)
        if let Ok(entries) = std::fs::read_dir(&root) {
            for e in entries.flatten() {
                let name = e.file_name();
                let name = name.to_string_lossy();
                if name != key && !name.starts_with("tmp-") {
                    let _ = std::fs::remove_dir_all(e.path());
                }
            }
        }
        dir
    })
}

pub fn fixture(name: &str) -> PathBuf {
    fixtures().join(name)
}

pub fn config(model: &Path) -> inference::InferenceConfig {
    let mut c = inference::InferenceConfig::new(model);
    c.ort_dylib_path = Some(ort_dylib());
    c.intra_threads = 1;
    c.warmup_runs = 1;
    c
}

/// The base model through `python -m emoe.optimize build --int8 SCOPE` (a deployment variant:
/// batch axis 1, offline-optimised, INT8 in SCOPE), written once per test process.
pub fn optimized_model(scope: &str) -> PathBuf {
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("optimized-{}-{scope}.onnx", std::process::id()));
    if out.is_file() {
        return out;
    }
    let status = std::process::Command::new(python())
        .current_dir(workspace_root().join("models"))
        .args(["-m", "emoe.optimize", "build", "--int8", scope, "--model"])
        .arg(base_model())
        .arg("--out")
        .arg(&out)
        .arg("--report")
        .arg(out.with_extension("json"))
        .status()
        .expect("run python -m emoe.optimize");
    assert!(status.success(), "emoe.optimize failed: {status}");
    out
}
