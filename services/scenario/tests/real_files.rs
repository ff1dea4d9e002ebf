//! The five real recordings in `shared/data/real/` load, validate, round-trip through the
//! bincode twin, and get a connected derived route that covers the ego's path.

use scenario::{LaneGraph, Scenario};

use test_support::real_scenarios as real_files;

#[test]
fn all_five_real_files_load_and_validate() {
    let files = real_files();
    assert_eq!(
        files.len(),
        5,
        "expected five real scenarios, found {files:?}"
    );
    for f in &files {
        let s = Scenario::load(f).unwrap_or_else(|e| panic!("{e}"));
        assert!(s.validate().is_ok());
        assert!(s.num_steps >= 100, "{}: {} steps", f.display(), s.num_steps);
        assert_eq!(s.ego().valid.len(), s.num_steps);
        assert!(!s.lanes.is_empty());
        assert!(s.route.is_none(), "real files carry no route");
    }
}

#[test]
fn bincode_twin_round_trips() {
    let f = &real_files()[0];
    let s = Scenario::load(f).expect("loads");
    let dir = std::env::temp_dir().join(format!("scenario-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let bin = dir.join("twin.bin");
    let json = dir.join("twin.json");
    s.save(&bin).expect("save bin");
    s.save(&json).expect("save json");
    let from_bin = Scenario::load(&bin).expect("load bin");
    let from_json = Scenario::load(&json).expect("load json");
    // NaN != NaN, so compare the serialised form, which writes NaN as null.
    assert_eq!(from_bin.to_json_string().ok(), s.to_json_string().ok());
    assert_eq!(from_json.to_json_string().ok(), s.to_json_string().ok());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn derived_route_is_connected_and_covers_the_ego_path() {
    for f in real_files() {
        let s = Scenario::load(&f).expect("loads");
        let route = s.route_or_derived();
        assert!(!route.is_empty(), "{}: empty route", f.display());
        let graph = LaneGraph::new(&s);
        let idx: Vec<usize> = route
            .iter()
            .map(|id| graph.index_of(id).expect("route lanes exist"))
            .collect();
        for w in idx.windows(2) {
            assert!(
                graph.is_successor(w[0], w[1]) || graph.is_neighbor(w[0], w[1]),
                "{}: {} -> {} not connected",
                f.display(),
                s.lanes[w[0]].id,
                s.lanes[w[1]].id
            );
        }
        let ego = s.ego();
        let mut worst = 0.0f64;
        for t in 0..s.num_steps {
            let Some(p) = ego.position(t) else { continue };
            let d = idx
                .iter()
                .filter_map(|&i| graph.project(i, p))
                .map(|q| q.distance_m)
                .fold(f64::INFINITY, f64::min);
            worst = worst.max(d);
        }
        assert!(
            worst < 3.0,
            "{}: ego {worst:.2} m from the route",
            f.display()
        );
    }
}

#[test]
fn nearest_lane_agrees_with_heading() {
    let s = Scenario::load(&real_files()[1]).expect("loads");
    let graph = LaneGraph::new(&s);
    let ego = s.ego();
    let p = ego.position(0).expect("ego valid at 0");
    let h = ego.heading[0];
    let m = graph
        .nearest_lane(p, Some(h), 0.5, 5.0, &[])
        .expect("ego starts on a lane");
    assert!(m.heading_error_rad.abs() <= 0.5);
    assert!(m.projection.distance_m < 3.0);
    // The reverse heading must not match the same lane.
    let rev = graph.nearest_lane(
        p,
        Some(scenario::wrap_angle(h + std::f64::consts::PI)),
        0.5,
        5.0,
        &[],
    );
    assert!(rev.is_none_or(|r| r.lane_index != m.lane_index));
}

#[test]
fn real_scenes_get_plausible_labels() {
    use scenario::{LabelConfig, SceneLabeller, SceneType};
    // Log 3b3570b4 turns left by about 90 deg through a junction (heading 1.60 -> -3.10 rad).
    let f = real_files()
        .into_iter()
        .find(|p| p.to_string_lossy().contains("3b3570b4"))
        .expect("log present");
    let s = Scenario::load(&f).expect("loads");
    let labeller = SceneLabeller::new(&s, LabelConfig::default());
    let l = labeller.label(50);
    assert_eq!(l.scene, SceneType::LeftTurnJunction, "{l:?}");
    assert!(l.in_junction);
    // Every sample of every real file gets a label, and interactions stay in the horizon.
    for f in real_files() {
        let s = Scenario::load(&f).expect("loads");
        let labeller = SceneLabeller::new(&s, LabelConfig::default());
        for t in (0..s.num_steps).step_by(25) {
            let sample = labeller.label_sample(t, &scenario::InteractionConfig::default());
            for i in &sample.interactions {
                assert!(i.t_in <= i.t_out && i.t_out <= 80);
                assert_ne!(i.agent_index, s.ego_index);
            }
        }
    }
}
