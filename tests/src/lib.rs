//! Helpers for the process-level tests in `tests/tests/`: the built stage binaries, a config
//! per test (own iceoryx2 prefix, absolute paths), the real scenarios, the launcher as a child
//! process with bounded waits, and the /dev/shm check.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use ipc_link::{Ipc, IpcSettings};

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".."))
}

pub use test_support::real_scenarios;

/// The real scenario whose file name contains `id` (e.g. `3bffdcff`).
pub fn real_scenario(id: &str) -> PathBuf {
    real_scenarios()
        .into_iter()
        .find(|p| p.to_string_lossy().contains(id))
        .unwrap_or_else(|| panic!("no real scenario {id}"))
}

/// The directory of the stage binaries and the launcher, built once per test binary with the
/// profile the tests were built with (a no-op when they are up to date). `cargo test` builds
/// other packages' binaries only for their own tests, so the tests build them here.
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        if let Some(d) = std::env::var_os("EMOE_BIN_DIR") {
            return PathBuf::from(d);
        }
        // target/<profile>/deps/<test binary>
        let exe = std::env::current_exe().expect("test binary path");
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("test binary lives in target/<profile>/deps")
            .to_path_buf();
        let release = profile_dir.file_name().is_some_and(|n| n == "release");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.current_dir(repo_root()).args([
            "build",
            "-p",
            "perception-adapter",
            "-p",
            "tensorizer",
            "-p",
            "inference",
            "-p",
            "safety",
            "-p",
            "launcher",
            "--bins",
        ]);
        if release {
            cmd.arg("--release");
        }
        let status = cmd
            .status()
            .expect("running cargo build for the stage binaries");
        assert!(status.success(), "building the stage binaries failed");
        profile_dir
    })
}

/// Where the exported models are: `EMOE_MODEL_DIR`, else `models/build` (the untrained export
/// `emoe-untrained.onnx` and its seed-1 twin `emoe-untrained-seed1.onnx`).
pub fn model_dir() -> PathBuf {
    std::env::var_os("EMOE_MODEL_DIR")
        .filter(|d| !d.is_empty())
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join("models/build"))
}

/// The model and ONNX Runtime the pipeline needs, or a panic that says how to get them.
pub fn require_model_and_ort() -> PathBuf {
    let model = model_dir().join("emoe-untrained.onnx");
    let ort = std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from);
    let ort_ok = ort.as_ref().is_some_and(|p| p.is_file());
    assert!(
        ort_ok && model.is_file(),
        "these tests run the real ONNX model: ORT_DYLIB_PATH = {:?} ({}), model {} ({}). \
         Run `source scripts/env.sh` (sets ORT_DYLIB_PATH) and export the model with \
         `python -m emoe.export --out models/build/emoe-untrained.onnx --seed 0` \
         (or `bash scripts/setup.sh`).",
        ort,
        if ort_ok { "ok" } else { "missing" },
        model.display(),
        if model.is_file() { "ok" } else { "missing" },
    );
    model
}

/// The project's venv Python (`$EMOE_VENV/bin/python`), for the Python examples the process
/// tests run; panics with the instruction when it is missing.
pub fn venv_python() -> PathBuf {
    let venv = std::env::var_os("EMOE_VENV").map(PathBuf::from);
    let python = venv.as_ref().map(|v| v.join("bin/python"));
    match python.filter(|p| p.is_file()) {
        Some(p) => p,
        None => panic!(
            "the Python examples run in the project's venv: EMOE_VENV = {venv:?}. Run `source \
             scripts/env.sh`."
        ),
    }
}

/// The two valid models the hot-swap tests alternate (the untrained export and its seed-1 twin)
/// with their versions, read through the library that serves them; panics saying how to get
/// them when one is missing.
pub fn two_models() -> ((PathBuf, String), (PathBuf, String)) {
    let model_a = require_model_and_ort();
    let model_b = model_dir().join("emoe-untrained-seed1.onnx");
    assert!(
        model_b.is_file(),
        "{} is missing: `bash scripts/setup.sh` exports it (or `python -m emoe.export --out {} --seed 1`)",
        model_b.display(),
        model_b.display()
    );
    inference::init_runtime(None).expect("ONNX Runtime");
    let version = |path: &Path| {
        let model = inference::Model::load(&inference::InferenceConfig::new(path))
            .unwrap_or_else(|e| panic!("{} must be a valid model: {e}", path.display()));
        model.version().to_string()
    };
    let (version_a, version_b) = (version(&model_a), version(&model_b));
    assert_ne!(version_a, version_b);
    ((model_a, version_a), (model_b, version_b))
}

/// A prefix no other test (or test run) uses.
pub fn unique_prefix(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "emoept_{tag}_{}_{}_",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// Files of iceoryx2 domain `prefix` left in /dev/shm or under /tmp/iceoryx2.
pub fn shm_leftovers(prefix: &str) -> Vec<String> {
    fn walk(dir: &Path, prefix: &str, found: &mut Vec<String>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, prefix, found);
            } else if e.file_name().to_string_lossy().contains(prefix) {
                found.push(p.display().to_string());
            }
        }
    }
    let mut found = Vec::new();
    walk(Path::new("/dev/shm"), prefix, &mut found);
    walk(Path::new("/tmp/iceoryx2"), prefix, &mut found);
    found
}

/// Removes what is left of the domain once every process of it has gone and asserts that
/// nothing remains.
pub fn assert_domain_clean(settings: &IpcSettings) {
    let cleanup = Ipc::clean_domain(settings).expect("clean domain");
    assert_eq!(
        cleanup.alive_nodes, 0,
        "a node of the domain is still alive"
    );
    let left = shm_leftovers(&settings.prefix);
    assert!(left.is_empty(), "left behind in shared memory: {left:?}");
}

/// A planner.toml for one test: own prefix, absolute paths, a deadline and replay mode.
pub struct TestConfig {
    pub dir: PathBuf,
    pub path: PathBuf,
    pub settings: IpcSettings,
}

impl TestConfig {
    pub fn new(prefix: &str, deadline_ms: f64, mode: &str) -> Self {
        let root = repo_root();
        let dir = std::env::temp_dir().join("emoe-process-tests").join(prefix);
        std::fs::create_dir_all(&dir).expect("test config dir");
        let text = format!(
            r#"[ipc]
prefix = "{prefix}"
iceoryx2_config = "{ice}"
subscriber_buffer = 4
subscriber_max_borrowed = 4
max_subscribers = 4
max_publishers = 2
max_nodes = 8

[services]
perception_frame = "emoe/perception_frame"
feature_tensors = "emoe/feature_tensors"
plan_candidates = "emoe/plan_candidates"
safe_trajectory = "emoe/safe_trajectory"

[pipeline]
deadline_ms = {deadline_ms}
run_dir = "{runs}"

[adapter]
mode = "{mode}"
start_step = 19
answer_timeout_ms = 120000
startup_timeout_ms = 120000

[tensorizer]

[inference]
model = "{model}"
intra_threads = 1
provider = "cpu"
warmup_runs = 1

[safety]
"#,
            ice = root.join("config/iceoryx2.toml").display(),
            runs = dir.join("runs").display(),
            model = model_dir().join("emoe-untrained.onnx").display(),
        );
        let path = dir.join("planner.toml");
        std::fs::write(&path, text).expect("write test config");
        let settings = ipc_link::PlannerConfig::load(&path)
            .expect("test config loads")
            .ipc;
        Self {
            dir,
            path,
            settings,
        }
    }
}

/// The launcher running as a child, its output captured to a file.
pub struct LauncherProcess {
    child: Child,
    log: PathBuf,
}

impl LauncherProcess {
    /// `launcher run --config <config> <args...>`.
    pub fn start(config: &TestConfig, args: &[&str]) -> Self {
        let log = config.dir.join(format!(
            "launcher-{}.log",
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0)
        ));
        let out = std::fs::File::create(&log).expect("launcher log");
        let err = out.try_clone().expect("launcher log");
        let child = Command::new(bin_dir().join("launcher"))
            .arg("run")
            .arg("--config")
            .arg(&config.path)
            .args(args)
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .expect("start the launcher");
        Self { child, log }
    }

    pub fn signal(&self, signal: i32) {
        // SAFETY: kill(2) on our own unreaped child.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, signal);
        }
    }

    /// Waits at most `timeout` for the launcher to exit; on timeout kills it (and its stages,
    /// with SIGTERM first) and panics, so no test hangs.
    pub fn wait(mut self, timeout: Duration) -> (ExitStatus, String) {
        let step = Duration::from_millis(50);
        let mut waited = Duration::ZERO;
        let status = loop {
            match self.child.try_wait() {
                Ok(Some(s)) => break s,
                Ok(None) if waited < timeout => {
                    // a bounded wait in the test harness, not in the code under test
                    std::thread::sleep(step);
                    waited += step;
                }
                _ => {
                    self.signal(libc::SIGTERM);
                    std::thread::sleep(Duration::from_secs(6));
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    panic!(
                        "launcher did not exit within {timeout:?}; its output:\n{}",
                        read_log(&self.log)
                    );
                }
            }
        };
        (status, read_log(&self.log))
    }
}

impl Drop for LauncherProcess {
    /// A test that panics while the pipeline runs still stops it (SIGTERM, bounded wait,
    /// then SIGKILL), so a failing test leaves no processes behind.
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.signal(libc::SIGTERM);
            for _ in 0..200 {
                if let Ok(Some(_)) = self.child.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn read_log(path: &Path) -> String {
    let mut s = String::new();
    if let Ok(mut f) = std::fs::File::open(path) {
        let _ = f.read_to_string(&mut s);
    }
    s
}

/// Scenario steps the adapter replays: from `start_step`, where the ego is observed.
pub fn replayed_steps(scenario: &scenario::Scenario, start_step: usize) -> Vec<usize> {
    let ego = scenario.ego();
    (start_step..scenario.num_steps)
        .filter(|&t| ego.is_valid(t))
        .collect()
}

/// The bytes of a message with the per-run parts (stamps, deadline) cleared: what must be
/// identical between the pipeline and the in-process path.
pub fn comparable_bytes(plan: &ipc_types::SafeTrajectory) -> Vec<u8> {
    let mut copy = *plan;
    copy.header.stamps = Default::default();
    copy.header.deadline_ns = 0;
    let ptr = &copy as *const ipc_types::SafeTrajectory as *const u8;
    // SAFETY: SafeTrajectory is repr(C) plain data without implicit padding (its size is the
    // sum of its fields, checked in ipc-types), so every byte is initialised.
    unsafe { std::slice::from_raw_parts(ptr, core::mem::size_of::<ipc_types::SafeTrajectory>()) }
        .to_vec()
}

/// The pid of the running stage process `binary` (e.g. `inference`) of the pipeline whose
/// iceoryx2 prefix is `prefix`, found in /proc by its command line (`<bin_dir>/<binary> ...
/// --prefix <prefix>`); `None` when there is none.
pub fn stage_pid(binary: &str, prefix: &str) -> Option<i32> {
    let exe = bin_dir().join(binary);
    let exe = exe.to_string_lossy();
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: i32 = e.file_name().to_str()?.parse().ok()?;
        let cmdline = std::fs::read(e.path().join("cmdline")).ok()?;
        let args: Vec<&[u8]> = cmdline.split(|&b| b == 0).collect();
        let is_stage = args.first().is_some_and(|a| *a == exe.as_bytes());
        let ours = args
            .windows(2)
            .any(|w| w[0] == b"--prefix" && w[1] == prefix.as_bytes());
        // a zombie (killed, not reaped yet) has an empty command line: not running
        (is_stage && ours).then_some(pid)
    })
}
