//! Hot-swap in the running pipeline: while a real scenario is replayed at 20 Hz through the four
//! processes (several passes back to back, `--repeat`), the serving model file is replaced 100
//! times by atomic rename, alternating two valid models with bad files between them (truncated,
//! not ONNX). After each rename the driver waits, over the inference stage's control service
//! (`status`), until the stage has handled that file: so every one of the 100 is counted, each
//! good one as exactly one swap to its version, each bad one as exactly one refusal with the
//! old model serving on. No frame is dropped, every frame is answered by its deadline (at a
//! deadline this machine meets), every answer names a valid model's version (never a refused
//! file's). The latency distribution is printed, not asserted.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use ipc_link::{
    ControlClient, Ipc, IpcSettings, LoopControl, PlannerConfig, read_run_file, run_event_loop,
};
use ipc_types::{ControlRequest, ControlResponse, monotonic_ns};
use process_tests::{
    LauncherProcess, TestConfig, assert_domain_clean, real_scenario, replayed_steps, two_models,
    unique_prefix,
};

/// Renames over the serving model in one replay.
const RENAMES: usize = 100;
/// Passes of the scenario (`--repeat`): about 6 s each at 20 Hz, enough for 100 loads on this
/// machine with room to spare (the test says so when they did not fit).
const PASSES: usize = 10;

type Client = ControlClient<ControlRequest, ControlResponse>;

/// Writes `bytes` next to `target` and renames it over `target` (what a deployment does).
fn rename_into(dir: &Path, target: &Path, n: usize, bytes: &[u8]) {
    let staging = dir.join(format!("staging-{n}.onnx"));
    std::fs::write(&staging, bytes).expect("write staging model");
    std::fs::rename(&staging, target).expect("atomic rename over the serving model");
}

/// The stage's status over its control service, waiting on the reply event (None: the stage
/// went away, or `stop` was set).
fn status(client: &Client, stop: &AtomicBool) -> Option<ControlResponse> {
    let pending = client.send(|r| *r = ControlRequest::status()).ok()?;
    let mut reply = None;
    run_event_loop(
        &[client],
        || Some(monotonic_ns() + 100_000_000),
        |_| {
            client.consume_events()?;
            reply = pending.try_take()?;
            let gone = !pending.server_connected() || stop.load(Ordering::Relaxed);
            Ok(if reply.is_some() || gone {
                LoopControl::Stop
            } else {
                LoopControl::Continue
            })
        },
    )
    .ok()?;
    reply
}

/// What one rename led to, as the stage's counters tell it.
#[derive(Debug)]
struct Handled {
    bad: bool,
    swaps: u64,
    refusals: u64,
    version: String,
}

/// Renames the 100 files one after the other, each once the stage has handled the last.
fn drive(
    settings: &IpcSettings,
    service: &str,
    dir: &Path,
    serving: &Path,
    files: [(&[u8], bool); 4],
    run_file: &Path,
    stop: &AtomicBool,
) -> Vec<Handled> {
    let ipc = Ipc::open(settings, "swap_driver").expect("driver node");
    let client: Client = ipc.control_client(service).expect("control client");
    // start once frames flow and the stage's server is up, so every rename falls inside the
    // replay and the stage counts it
    loop {
        if stop.load(Ordering::Relaxed) {
            return Vec::new();
        }
        let flowing = std::fs::read_to_string(run_file).map_or(0, |t| t.lines().count()) >= 5;
        if flowing && client.server_count() == 1 {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let Some(mut last) = status(&client, stop) else {
        return Vec::new();
    };
    let mut handled = Vec::new();
    for n in 0..RENAMES {
        let (bytes, bad) = files[n % 4];
        rename_into(dir, serving, n, bytes);
        // the stage takes a file once it has been stable for two polls, loads it on its side
        // thread and counts the outcome between two frames: ask until one of the counters moved
        let now = loop {
            let Some(s) = status(&client, stop) else {
                return handled;
            };
            if s.swaps + s.refusals > last.swaps + last.refusals {
                break s;
            }
            // the stage answers at once; ask again about once per frame, not in a busy loop
            std::thread::sleep(Duration::from_millis(20));
        };
        handled.push(Handled {
            bad,
            swaps: now.swaps - last.swaps,
            refusals: now.refusals - last.refusals,
            version: now.model_version_str().unwrap_or("?").to_string(),
        });
        last = now;
    }
    handled
}

#[test]
fn a_hundred_model_files_renamed_in_during_a_20hz_replay_each_swapped_or_refused_no_frame_lost() {
    let ((model_a, version_a), (model_b, version_b)) = two_models();
    let bytes_a = std::fs::read(&model_a).expect("model a");
    let bytes_b = std::fs::read(&model_b).expect("model b");
    let truncated = bytes_a[..bytes_a.len() / 2].to_vec();
    let not_onnx = b"this is not an ONNX model".to_vec();

    let prefix = unique_prefix("swap");
    let config = TestConfig::new(&prefix, 5_000.0, "2x");
    // look at the model file often, so the 100 fit into the replay
    let text = std::fs::read_to_string(&config.path).expect("config");
    std::fs::write(
        &config.path,
        text.replace("[inference]\n", "[inference]\nmodel_poll_ms = 20\n"),
    )
    .expect("config");
    let planner = PlannerConfig::load(&config.path).expect("config loads");
    let serving: PathBuf = config.dir.join("serving.onnx");
    std::fs::write(&serving, &bytes_a).expect("serving model");

    let scenario_path = real_scenario("3bffdcff");
    let scenario = scenario::Scenario::load(&scenario_path).expect("scenario");
    let expected = replayed_steps(&scenario, planner.adapter.start_step).len() * PASSES;
    let run_file = config.dir.join("swap.jsonl");
    let _ = std::fs::remove_file(&run_file);

    let stop = Arc::new(AtomicBool::new(false));
    let swapper = {
        let stop = stop.clone();
        let (dir, serving, run_file) = (config.dir.clone(), serving.clone(), run_file.clone());
        let (settings, service) = (
            config.settings.clone(),
            planner.services.inference_control.clone(),
        );
        std::thread::spawn(move || {
            // b, truncated, a, not ONNX, b, ...: each good file differs from the one serving
            let files: [(&[u8], bool); 4] = [
                (&bytes_b, false),
                (&truncated, true),
                (&bytes_a, false),
                (&not_onnx, true),
            ];
            drive(&settings, &service, &dir, &serving, files, &run_file, &stop)
        })
    };

    let args = [
        "--scenario".to_string(),
        scenario_path.display().to_string(),
        "--repeat".to_string(),
        PASSES.to_string(),
        "--model".to_string(),
        serving.display().to_string(),
        "--run-file".to_string(),
        run_file.display().to_string(),
    ];
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let (status, output) = LauncherProcess::start(&config, &argv).wait(Duration::from_secs(900));
    stop.store(true, Ordering::Relaxed);
    let handled = swapper.join().expect("swapper thread");
    assert!(status.success(), "the run failed:\n{output}");

    assert_eq!(
        handled.len(),
        RENAMES,
        "the replay ({PASSES} passes) ended after {} of {RENAMES} renames were handled: this \
         machine loads models slower than the test assumes; raise PASSES",
        handled.len()
    );
    let mut swaps = 0;
    let mut refusals = 0;
    let mut serving_version = version_a.clone();
    for (n, h) in handled.iter().enumerate() {
        if h.bad {
            assert_eq!(
                (h.swaps, h.refusals),
                (0, 1),
                "rename {n} (a bad file): exactly one refusal, no swap ({h:?})"
            );
            assert_eq!(
                h.version, serving_version,
                "rename {n}: the old model keeps serving"
            );
            refusals += 1;
        } else {
            let want = if n % 4 == 0 { &version_b } else { &version_a };
            assert_eq!(
                (h.swaps, h.refusals),
                (1, 0),
                "rename {n} (a good file): exactly one swap, no refusal ({h:?})"
            );
            assert_eq!(&h.version, want, "rename {n}: the new file's model serves");
            serving_version = want.clone();
            swaps += 1;
        }
    }
    assert_eq!((swaps, refusals), (RENAMES / 2, RENAMES / 2));

    let run = read_run_file(&run_file).expect("run file");
    assert_eq!(run.len(), expected, "no frame dropped");
    for pair in run.windows(2) {
        assert_eq!(pair[1].frame_id, pair[0].frame_id + 1, "in order");
    }
    let misses = run
        .iter()
        .filter(|r| r.stamps_ns[3][1] > r.deadline_ns)
        .count();
    assert_eq!(misses, 0, "frames answered after their deadline");
    let mut served_a = 0;
    let mut served_b = 0;
    for r in &run {
        match r.model_version.as_str() {
            v if v == version_a => served_a += 1,
            v if v == version_b => served_b += 1,
            // a frame inference did not run (superseded by a newer one) carries no version
            "" => assert_eq!(r.candidate_index, -1),
            other => panic!(
                "frame {} names an unknown model version {other:?}",
                r.frame_id
            ),
        }
    }
    assert!(
        served_a > 0 && served_b > 0,
        "both models served ({served_a} / {served_b} frames)"
    );
    let swaps_logged = output.matches("model swapped between frames").count();
    let refusals_logged = output
        .matches("new model file refused; the old model keeps serving")
        .count();
    assert_eq!(swaps_logged, swaps, "every swap logged by the stage");
    assert_eq!(
        refusals_logged, refusals,
        "every refusal logged with its reason"
    );
    let mut e2e_ms: Vec<f64> = run
        .iter()
        .map(|r| (r.stamps_ns[3][1].saturating_sub(r.stamps_ns[0][1])) as f64 / 1e6)
        .collect();
    e2e_ms.sort_by(f64::total_cmp);
    let pct = |q: f64| ipc_types::latency::nearest_rank(&e2e_ms, q).unwrap_or(f64::NAN);
    println!(
        "hot swap: {} frames in {PASSES} passes, {RENAMES} renames: {swaps} swaps, {refusals} \
         refusals; frames by model a/b/none {served_a}/{served_b}/{}; end to end ms p50 {:.1} \
         p99 {:.1} max {:.1}",
        run.len(),
        run.len() - served_a - served_b,
        pct(0.5),
        pct(0.99),
        pct(1.0)
    );
    assert_domain_clean(&config.settings);
}
