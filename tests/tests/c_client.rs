//! The C ABI end to end: `services/c-client/examples/live_vehicle.c`, compiled here with the
//! system C compiler against the generated `emoe_contract.h` and `libemoe_client.so`, plays a
//! real scenario's inputs (written by the replay publisher's `ReplayInputs`) into
//! `launcher run --live --live-trigger ego_status` and writes the plans it gets back. Every
//! frame is answered, in order, byte-identical (stamps aside) to replaying the scenario
//! through the library path. `plan_monitor.c` is compiled too, and both headers as C++17 (the
//! static asserts hold in both languages).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use ipc_link::PlannerConfig;
use ipc_types::{EgoStatus, ObjectList, PerceptionFrame, SafeTrajectory, Zeroable};
use launcher::InProcessChain;
use perception_adapter::{FrameBuilder, FrameBuilderConfig, ReplayInputs};
use process_tests::{
    LauncherProcess, TestConfig, assert_domain_clean, bin_dir, comparable_bytes, real_scenario,
    replayed_steps, repo_root, require_model_and_ort, unique_prefix,
};

/// The raw bytes of a plain-data message.
fn bytes_of<T: Copy>(v: &T) -> &[u8] {
    // SAFETY: the contract's messages are repr(C) plain data without implicit padding (checked
    // in ipc-types), so every byte is initialised
    unsafe { core::slice::from_raw_parts((v as *const T).cast::<u8>(), size_of::<T>()) }
}

/// `libemoe_client.so` built with the tests' profile, in the stage binaries' directory.
fn client_library() -> PathBuf {
    let dir = bin_dir();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(repo_root())
        .args(["build", "-p", "emoe-client", "--lib"]);
    if dir.file_name().is_some_and(|n| n == "release") {
        cmd.arg("--release");
    }
    let status = cmd.status().expect("running cargo build -p emoe-client");
    assert!(status.success(), "building libemoe_client failed");
    let lib = dir.join("libemoe_client.so");
    assert!(lib.is_file(), "{} missing after the build", lib.display());
    lib
}

/// Compiles `example` (services/c-client/examples) into `out` with `compiler` and `std`.
fn compile(compiler: &str, std: &str, example: &str, lib_dir: &Path, out: &Path) {
    let root = repo_root();
    let output = Command::new(compiler)
        .arg(format!("-std={std}"))
        .args(["-Wall", "-Wextra", "-Werror", "-O1"])
        .arg("-I")
        .arg(root.join("ipc-types/include"))
        .arg("-I")
        .arg(root.join("services/c-client/include"))
        .arg(root.join("services/c-client/examples").join(example))
        .arg("-o")
        .arg(out)
        .arg("-L")
        .arg(lib_dir)
        .arg(format!("-Wl,-rpath,{}", lib_dir.display()))
        .arg("-lemoe_client")
        .output()
        .unwrap_or_else(|e| {
            panic!("running {compiler}: {e} (install a C compiler: `apt-get install gcc g++`)")
        });
    assert!(
        output.status.success(),
        "{compiler} {example} failed:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
}

#[test]
fn a_vehicle_in_c_gets_the_replayed_plans_through_the_live_feed() {
    require_model_and_ort();
    let lib = client_library();
    let lib_dir = lib.parent().expect("library dir").to_path_buf();
    let prefix = unique_prefix("cabi");
    let config = TestConfig::new(&prefix, 60_000.0, "afap");
    let exe = config.dir.join("live_vehicle");
    compile("cc", "c11", "live_vehicle.c", &lib_dir, &exe);
    // the monitor in C and in C++ (the header's asserts and extern "C" in both)
    compile(
        "cc",
        "c11",
        "plan_monitor.c",
        &lib_dir,
        &config.dir.join("plan_monitor"),
    );
    let cxx = config.dir.join("headers.cpp");
    std::fs::write(
        &cxx,
        "#include \"emoe_client.h\"\nint main() { EmoeSafeTrajectory p{}; EmoeLive *l = nullptr; \
         return (p.header.frame_id == 0 && l == nullptr && sizeof(EmoeObjectList) > 0) ? 0 : 1; }\n",
    )
    .expect("write the C++ check");
    let status = Command::new("c++")
        .args(["-std=c++17", "-Wall", "-Wextra", "-Werror", "-fsyntax-only"])
        .arg("-I")
        .arg(repo_root().join("ipc-types/include"))
        .arg("-I")
        .arg(repo_root().join("services/c-client/include"))
        .arg(&cxx)
        .status()
        .expect("running c++ (install g++)");
    assert!(status.success(), "the headers do not compile as C++17");

    let planner = PlannerConfig::load(&config.path).expect("config");
    let scenario_path = real_scenario("3bffdcff");
    let scenario = scenario::Scenario::load(&scenario_path).expect("scenario loads");
    // the inputs of every step with the ego observed, from step 0, as the replay publisher
    // sends them
    let all_steps = replayed_steps(&scenario, 0);
    let mut inputs =
        ReplayInputs::new(&scenario, FrameBuilderConfig::default()).expect("valid scenario");
    let mut file = Vec::new();
    let mut ego = EgoStatus::default();
    let mut objects = ObjectList::boxed_zeroed();
    for &t in &all_steps {
        inputs.fill(t, &mut ego, &mut objects).expect("inputs");
        file.extend_from_slice(bytes_of(&*objects));
        file.extend_from_slice(bytes_of(&ego));
    }
    let inputs_path = config.dir.join("inputs.bin");
    let plans_path = config.dir.join("plans.bin");
    std::fs::write(&inputs_path, &file).expect("write inputs");

    let map_arg = scenario_path.display().to_string();
    let launcher_process = LauncherProcess::start(
        &config,
        &["--live", "--map", &map_arg, "--live-trigger", "ego_status"],
    );
    let warmup = planner.adapter.start_step;
    let run = Command::new(&exe)
        .arg(&config.path)
        .arg(&prefix)
        .arg(warmup.to_string())
        .arg(&inputs_path)
        .arg(&plans_path)
        .output()
        .expect("running live_vehicle");
    launcher_process.signal(libc::SIGINT);
    let (status, output) = launcher_process.wait(Duration::from_secs(120));
    assert!(
        run.status.success(),
        "live_vehicle failed:\n{}{}\nlauncher:\n{output}",
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(status.success(), "launcher failed:\n{output}");
    assert_domain_clean(&config.settings);

    // the replayed plans through the library path
    let steps = replayed_steps(&scenario, warmup);
    let mut reference = InProcessChain::new(&planner).expect("in-process chain");
    let mut builder =
        FrameBuilder::new(&scenario, FrameBuilderConfig::default()).expect("valid scenario");
    let mut frame = PerceptionFrame::boxed_zeroed();
    let mut plan = SafeTrajectory::boxed_zeroed();
    let got = std::fs::read(&plans_path).expect("plans file");
    let size = size_of::<SafeTrajectory>();
    assert_eq!(got.len(), steps.len() * size, "one plan per frame");
    for (k, &t) in steps.iter().enumerate() {
        builder
            .build_logged(t, k as u64 + 1, &mut frame)
            .expect("replay frame");
        reference.run(&frame, &mut plan).expect("in-process path");
        let mut from_c = SafeTrajectory::boxed_zeroed();
        // SAFETY: plain data, and `got` holds `size` bytes at this offset (length checked)
        unsafe {
            core::ptr::copy_nonoverlapping(
                got[k * size..].as_ptr(),
                (&mut *from_c as *mut SafeTrajectory).cast::<u8>(),
                size,
            )
        };
        assert_eq!(from_c.header.frame_id, k as u64 + 1, "in order");
        assert!(
            comparable_bytes(&from_c) == comparable_bytes(&plan),
            "frame {} differs from replay",
            k + 1
        );
    }
}
