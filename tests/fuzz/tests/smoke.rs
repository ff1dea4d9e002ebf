//! CI's fuzz smoke: a few thousand inputs per border (the 10-million run is
//! `scripts/fuzz.sh`). Each border must take some of its inputs and refuse others (a fuzzer
//! that only ever sees one side explores nothing), and nothing may crash.

use std::path::Path;

use border_fuzz::{Fuzzer, Target};

#[test]
fn every_border_refuses_broken_inputs_with_a_reason_and_nothing_crashes() {
    assert!(
        std::env::var_os("ORT_DYLIB_PATH").is_some(),
        "ORT_DYLIB_PATH is not set: run `source scripts/env.sh` first (the model-file border \
         loads a share of its inputs in ONNX Runtime)"
    );
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let scratch = std::env::temp_dir().join(format!("emoe-fuzz-smoke-{}", std::process::id()));
    let mut fuzzer = Fuzzer::new(&root, &scratch, 7).expect("seeds (run scripts/setup.sh first)");
    fuzzer.deep_load_every = 8;
    std::panic::set_hook(Box::new(|_| {}));
    let mut lines = Vec::new();
    for t in Target::ALL {
        let execs = match t {
            Target::ScenarioJson | Target::ScenarioBincode => 400,
            Target::OnnxModel => 120,
            Target::PerceptionFrame | Target::PlanCandidates => 1500,
            _ => 3000,
        };
        let r = fuzzer.run(t, 0, execs, Some(&scratch.join("crashes")));
        lines.push(format!(
            "{}: {} execs, {} accepted, {} refused, {} crashes, reasons {:?}",
            t.name(),
            r.execs,
            r.accepted,
            r.refused,
            r.crashes.len(),
            r.reasons
        ));
        assert!(
            r.crashes.is_empty(),
            "{}: crashes {:?}\n{}",
            t.name(),
            r.crashes,
            lines.join("\n")
        );
        assert!(
            r.accepted > 0,
            "{}: no input accepted\n{}",
            t.name(),
            lines.join("\n")
        );
        assert!(
            r.refused > 0,
            "{}: no input refused\n{}",
            t.name(),
            lines.join("\n")
        );
        if t == Target::OnnxModel {
            assert!(r.deep_loads > 0, "no model file reached ONNX Runtime");
        }
    }
    let _ = std::panic::take_hook();
    println!("{}", lines.join("\n"));
    let _ = std::fs::remove_dir_all(&scratch);
}
