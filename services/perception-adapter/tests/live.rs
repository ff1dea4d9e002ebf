//! Live mode: the feed's own histories (a track that disappears and comes back, one gone for
//! longer than the window), stale inputs flagged, an over-capacity ObjectList truncated and
//! flagged, malformed inputs refused with a reason and counted, a map file replaced while
//! running, and every real scenario played as inputs giving the replayed frames bit for bit.

use ipc_types::prelude::*;
use perception_adapter::{
    CycleOutcome, FrameBuilder, FrameBuilderConfig, InputRefusal, LiveConfig, LiveFeed, LiveMap,
    LiveTrigger, MapWatcher, ReplayInputs, StepMerge, copy_object_list,
};
use scenario::{Agent, AgentType, Lane, LaneKind, Scenario};
use std::collections::VecDeque;
use std::path::Path;

const N: usize = 40;

fn ego_agent() -> Agent {
    Agent {
        id: "ego".into(),
        agent_type: AgentType::Vehicle,
        length_m: 4.8,
        width_m: 2.0,
        size_is_default: false,
        x: (0..N).map(|k| k as f64).collect(),
        y: vec![0.0; N],
        heading: vec![0.0; N],
        vx: vec![10.0; N],
        vy: vec![0.0; N],
        valid: vec![true; N],
    }
}

fn lane(id: &str, y: f64) -> Lane {
    Lane {
        id: id.into(),
        kind: LaneKind::Vehicle,
        centerline: (0..=200).map(|k| [k as f64 - 50.0, y]).collect(),
        left_boundary: None,
        right_boundary: None,
        successors: vec![],
        predecessors: vec![],
        left_neighbors: vec![],
        right_neighbors: vec![],
        speed_limit_mps: Some(13.4),
        is_intersection: Some(false),
        is_roundabout: None,
    }
}

/// A straight road along +x; the map file of the tests (its ego log gives the derived route).
fn map_scenario(lane_id: &str) -> Scenario {
    Scenario {
        format: scenario::FORMAT_NAME.into(),
        version: scenario::FORMAT_VERSION,
        id: "live-map".into(),
        source: "test".into(),
        license: String::new(),
        dt_s: 0.1,
        num_steps: N,
        ego_index: 0,
        agents: vec![ego_agent()],
        lanes: vec![lane(lane_id, 0.0)],
        road_edges: vec![(0..150).map(|k| [k as f64 - 50.0, 5.0]).collect()],
        drivable_areas: vec![],
        crosswalks: vec![],
        route: None,
        traffic_lights: Vec::new(),
    }
}

fn feed(trigger: LiveTrigger, warmup_cycles: u64) -> LiveFeed {
    let map = LiveMap::from_scenario(map_scenario("101"), FrameBuilderConfig::default())
        .expect("valid map");
    LiveFeed::new(
        map,
        LiveConfig {
            trigger,
            warmup_cycles,
            ..LiveConfig::default()
        },
    )
}

fn ego_at(k: u64) -> EgoStatus {
    EgoStatus {
        contract_hash: contract_hash(),
        sequence: k,
        timestamp_us: k as i64 * 100_000,
        x_m: k as f64,
        vx_mps: 10.0,
        length_m: 4.8,
        width_m: 2.0,
        ..EgoStatus::default()
    }
}

fn car(id: u64, x: f64) -> TrackedObject {
    TrackedObject {
        track_id: id,
        x_m: x,
        y_m: 3.5,
        vx_mps: 8.0,
        length_m: 4.5,
        width_m: 1.9,
        object_type: object_type::VEHICLE,
        ..TrackedObject::default()
    }
}

fn objects_at(k: u64, objects: &[TrackedObject]) -> Box<ObjectList> {
    let mut l = ObjectList::boxed_zeroed();
    l.contract_hash = contract_hash();
    l.sequence = k;
    l.timestamp_us = k as i64 * 100_000;
    for o in objects {
        l.push(*o);
    }
    l
}

fn frame_of(outcome: CycleOutcome) -> (u64, bool) {
    match outcome {
        CycleOutcome::Frame {
            frame_id, stale, ..
        } => (frame_id, stale),
        other => panic!("expected a frame, got {other:?}"),
    }
}

fn agent(frame: &PerceptionFrame, id: u64) -> Option<&FrameAgent> {
    frame.agents[..frame.agent_count as usize]
        .iter()
        .find(|a| a.track_id == id)
}

#[test]
fn a_track_that_disappears_and_reappears_keeps_its_history_with_the_gap() {
    let mut f = feed(LiveTrigger::EgoStatus, 0);
    let mut frame = PerceptionFrame::boxed_zeroed();
    // track 5 seen in cycles 1..=5, gone in 6..=8, back from 9; track 9 always there
    for k in 1..=10u64 {
        let here: Vec<TrackedObject> = if (6..=8).contains(&k) {
            vec![car(9, 30.0)]
        } else {
            vec![car(5, k as f64 + 10.0), car(9, 30.0)]
        };
        f.on_object_list(&objects_at(k, &here)).expect("valid list");
        f.on_ego_status(&ego_at(k)).expect("valid ego");
        let (id, stale) = frame_of(f.cycle(&mut frame).expect("frame"));
        assert_eq!(id, k);
        assert!(!stale);
        assert_eq!(
            agent(&frame, 5).is_some(),
            !(6..=8).contains(&k),
            "cycle {k}: a track is in the frame exactly when it is observed now"
        );
    }
    let a = agent(&frame, 5).expect("track 5 is back");
    // slot T_H - 1 is cycle 10; cycle c sits in slot T_H - 1 - (10 - c)
    let valid: Vec<u64> = (1..=10u64)
        .filter(|&c| a.history_valid[T_H - 1 - (10 - c) as usize] == 1)
        .collect();
    assert_eq!(valid, vec![1, 2, 3, 4, 5, 9, 10]);
    let slot = |c: u64| T_H - 1 - (10 - c) as usize;
    assert_eq!(a.history[slot(4)].x, 14.0);
    assert_eq!(a.history[slot(9)].x, 19.0);
    assert_eq!(f.track_count(), 2);

    // gone for T_H cycles: the track is dropped and comes back with no past
    for k in 11..=(10 + T_H as u64) {
        f.on_object_list(&objects_at(k, &[car(9, 30.0)]))
            .expect("valid");
        f.on_ego_status(&ego_at(k)).expect("valid");
        f.cycle(&mut frame).expect("frame");
    }
    assert_eq!(f.track_count(), 1, "track 5 left the window");
    let k = 11 + T_H as u64;
    f.on_object_list(&objects_at(k, &[car(5, 50.0), car(9, 30.0)]))
        .expect("valid");
    f.on_ego_status(&ego_at(k)).expect("valid");
    f.cycle(&mut frame).expect("frame");
    let a = agent(&frame, 5).expect("track 5 again");
    assert_eq!(a.history_valid.iter().filter(|&&v| v == 1).count(), 1);
}

#[test]
fn no_ego_status_for_more_than_two_cycles_flags_the_frame_stale() {
    let mut f = feed(LiveTrigger::Timer, 0);
    let mut frame = PerceptionFrame::boxed_zeroed();
    assert_eq!(
        f.cycle(&mut frame).expect("no ego yet"),
        CycleOutcome::NoEgoYet
    );
    let mut k = 1u64;
    let mut step = |f: &mut LiveFeed, with_ego: bool, frame: &mut PerceptionFrame| {
        f.on_object_list(&objects_at(k, &[car(9, 30.0)]))
            .expect("valid");
        if with_ego {
            f.on_ego_status(&ego_at(k)).expect("valid");
        }
        k += 1;
        let out = f.cycle(frame).expect("a frame, fresh or held");
        (
            frame_of(out).1,
            frame.header.flags & flags::STALE_INPUT != 0,
        )
    };
    assert_eq!(step(&mut f, true, &mut frame), (false, false));
    let fresh_time = frame.header.scenario_time_us;
    // one and two cycles without an EgoStatus: the last state is held, not yet stale
    assert_eq!(step(&mut f, false, &mut frame), (false, false));
    assert_eq!(step(&mut f, false, &mut frame), (false, false));
    assert_eq!(
        frame.ego.history[T_H - 1].x,
        1.0,
        "the last known state held"
    );
    // the third: stale, flagged, still published with the held state and a later time
    assert_eq!(step(&mut f, false, &mut frame), (true, true));
    assert_eq!(frame.ego.history_valid[T_H - 1], 1);
    assert_eq!(frame.ego.history[T_H - 1].x, 1.0);
    assert_eq!(frame.header.scenario_time_us, fresh_time + 3 * 100_000);
    validate_perception_frame(&frame, None).expect("a stale frame still validates");
    // the held cycles left holes in the ego's history
    assert_eq!(frame.ego.history_valid[T_H - 2], 0);
    assert_eq!(f.counters().stale_frames, 1);
    // a fresh EgoStatus ends it
    assert_eq!(step(&mut f, true, &mut frame), (false, false));

    // no ObjectList for more than two cycles is stale too
    for _ in 0..3 {
        let e = ego_at(k);
        k += 1;
        f.on_ego_status(&e).expect("valid");
        f.cycle(&mut frame).expect("frame");
    }
    assert_ne!(frame.header.flags & flags::STALE_INPUT, 0);
}

#[test]
fn an_object_list_over_capacity_is_truncated_and_flagged() {
    let mut list = objects_at(1, &[]);
    for i in 0..OBJECT_LIST_CAP as u64 + 5 {
        let _ = list.push(car(i + 1, 5.0 + i as f64));
    }
    assert_eq!(list.count as usize, OBJECT_LIST_CAP);
    assert_eq!(list.over_capacity, 1);
    let mut f = feed(LiveTrigger::EgoStatus, 0);
    let mut frame = PerceptionFrame::boxed_zeroed();
    f.on_object_list(&list)
        .expect("a full list with the flag is valid");
    f.on_ego_status(&ego_at(1)).expect("valid");
    f.cycle(&mut frame).expect("frame");
    assert_ne!(frame.header.flags & flags::TRUNCATED, 0);
    assert_eq!(frame.agent_count as usize, FRAME_AGENTS);
    assert_eq!(f.counters().truncated_frames, 1);

    // a count beyond the capacity is not a list: refused
    let mut bad = objects_at(2, &[car(1, 5.0)]);
    bad.count = OBJECT_LIST_CAP as u32 + 1;
    let refusal = f.on_object_list(&bad).expect_err("count over capacity");
    assert!(matches!(
        refusal,
        InputRefusal::ObjectList {
            reason: ValidationError::CountOverCapacity { .. },
            ..
        }
    ));
}

#[test]
fn malformed_inputs_are_refused_with_a_reason_and_counted() {
    let mut f = feed(LiveTrigger::EgoStatus, 0);
    let mut frame = PerceptionFrame::boxed_zeroed();
    f.on_object_list(&objects_at(1, &[car(3, 20.0)]))
        .expect("valid");
    f.on_ego_status(&ego_at(1)).expect("valid");
    f.cycle(&mut frame).expect("frame");

    let mut nan_ego = ego_at(2);
    nan_ego.vx_mps = f64::NAN;
    let mut bad_box = ego_at(2);
    bad_box.width_m = 0.0;
    let mut other_contract = ego_at(2);
    other_contract.contract_hash ^= 1;
    let backwards = ego_at(0);
    let reasons: Vec<String> = [nan_ego, bad_box, other_contract, backwards]
        .iter()
        .map(|e| f.on_ego_status(e).expect_err("refused").to_string())
        .collect();
    assert!(reasons[0].contains("NaN"), "{}", reasons[0]);
    assert!(reasons[1].contains("width"), "{}", reasons[1]);
    assert!(reasons[2].contains("contract hash"), "{}", reasons[2]);
    assert!(
        reasons[3].contains("does not move forward"),
        "{}",
        reasons[3]
    );
    assert_eq!(f.counters().ego_refused, 4);

    let mut bad_type = objects_at(2, &[car(3, 20.0)]);
    bad_type.objects[0].object_type = 9;
    let mut nan_object = objects_at(2, &[car(3, 20.0)]);
    nan_object.objects[0].y_m = f64::INFINITY;
    let zero_id = objects_at(2, &[car(0, 20.0)]);
    let twice = objects_at(2, &[car(3, 20.0), car(3, 25.0)]);
    let old = objects_at(1, &[car(3, 20.0)]);
    let mut flag = objects_at(2, &[car(3, 20.0)]);
    flag.over_capacity = 2;
    for (list, expect) in [
        (&bad_type, "out of range"),
        (&nan_object, "NaN"),
        (&zero_id, "track_id"),
        (&twice, "duplicate"),
        (&old, "does not move forward"),
        (&flag, "over_capacity"),
    ] {
        let e = f.on_object_list(list).expect_err("refused");
        assert!(e.to_string().contains(expect), "{e} (wanted {expect:?})");
    }
    assert_eq!(f.counters().objects_refused, 6);
    assert_eq!(f.counters().objects_accepted, 1);

    // nothing refused reached the feed: the next good inputs build a clean frame
    f.on_object_list(&objects_at(2, &[car(3, 21.0)]))
        .expect("valid");
    f.on_ego_status(&ego_at(2)).expect("valid");
    let (id, stale) = frame_of(f.cycle(&mut frame).expect("frame"));
    assert_eq!((id, stale), (2, false));
    let a = agent(&frame, 3).expect("the track");
    assert_eq!(a.history[T_H - 1].y, 3.5);
    assert_eq!(frame.ego.history[T_H - 1].vx, 10.0);
}

fn write_atomically(path: &Path, text: &str) {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).expect("write");
    std::fs::rename(&tmp, path).expect("rename");
}

#[test]
fn a_map_file_replaced_while_running_is_swapped_in_and_a_bad_one_refused() {
    let dir = std::env::temp_dir().join(format!("emoe-live-map-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("map.json");
    let json = |s: &Scenario| serde_json::to_string(s).expect("scenario serialises");
    write_atomically(&path, &json(&map_scenario("101")));
    let config = FrameBuilderConfig::default();
    let map = LiveMap::load(&path, None, config).expect("map loads");
    let mut f = LiveFeed::new(
        map,
        LiveConfig {
            trigger: LiveTrigger::EgoStatus,
            warmup_cycles: 0,
            ..LiveConfig::default()
        },
    );
    let mut watcher = MapWatcher::new(&path, None, config);
    let mut frame = PerceptionFrame::boxed_zeroed();
    let mut k = 0u64;
    let mut lane_ids = |f: &mut LiveFeed, frame: &mut PerceptionFrame| {
        k += 1;
        f.on_object_list(&objects_at(k, &[])).expect("valid");
        f.on_ego_status(&ego_at(k)).expect("valid");
        f.cycle(frame).expect("frame");
        frame.lanes[..frame.lane_count as usize]
            .iter()
            .map(|l| l.lane_id)
            .collect::<Vec<u64>>()
    };
    assert_eq!(lane_ids(&mut f, &mut frame), vec![101]);

    // unchanged: nothing to load
    watcher.poll();
    watcher.poll();
    assert!(watcher.wait_loaded().is_none());

    // a new map by rename: seen, held still over two polls, loaded on the side, swapped in
    write_atomically(&path, &json(&map_scenario("202")));
    watcher.poll();
    watcher.poll();
    let new_map = watcher
        .wait_loaded()
        .expect("a load started")
        .expect("valid map");
    f.replace_map(new_map);
    assert_eq!(lane_ids(&mut f, &mut frame), vec![202]);
    assert_eq!(f.counters().map_reloads, 1);

    // a broken file: refused with the reason, the serving map stays
    write_atomically(&path, "{ not a scenario");
    watcher.poll();
    watcher.poll();
    let refused = watcher.wait_loaded().expect("a load started");
    let error = refused.expect_err("broken map refused");
    assert!(error.to_string().contains("map.json"), "{error}");
    assert_eq!(lane_ids(&mut f, &mut frame), vec![202]);
    let _ = std::fs::remove_dir_all(&dir);
}

use test_support::real_scenarios;

fn bytes_of(f: &PerceptionFrame) -> &[u8] {
    // SAFETY: PerceptionFrame is repr(C) plain data; the builder writes every byte (it
    // zeroes the whole frame first), so all of them are initialised.
    unsafe {
        std::slice::from_raw_parts(
            (f as *const PerceptionFrame).cast::<u8>(),
            size_of::<PerceptionFrame>(),
        )
    }
}

/// How the replay publisher's messages reach the adapter's two queues in a merge test.
#[derive(Clone, Copy)]
enum Delivery {
    /// Three steps at a time, then the adapter drains (as queues fill when the adapter is
    /// slower than the feed).
    BurstsOfThree,
    /// One message more (the next ObjectList or EgoStatus in sending order) lands before each
    /// read of either queue: the publisher sends while the adapter is draining.
    DuringEveryRead,
}

/// What the publisher has sent and the adapter not yet taken, in sending order: each step's
/// ObjectList, then its EgoStatus.
struct Wire {
    unsent: VecDeque<(Box<ObjectList>, EgoStatus)>,
    /// The next message out is the EgoStatus of this step (its ObjectList went).
    ego_next: Option<EgoStatus>,
    egos: VecDeque<EgoStatus>,
    lists: VecDeque<Box<ObjectList>>,
}

impl Wire {
    fn send_one(&mut self) {
        if let Some(e) = self.ego_next.take() {
            self.egos.push_back(e);
        } else if let Some((l, e)) = self.unsent.pop_front() {
            self.lists.push_back(l);
            self.ego_next = Some(e);
        }
    }

    fn drained(&self) -> bool {
        self.unsent.is_empty() && self.ego_next.is_none() && self.egos.is_empty()
    }
}

fn played_as_inputs_gives_the_replayed_frames(delivery: Delivery) {
    let start_step = T_H - 1;
    for path in real_scenarios() {
        let s = Scenario::load(&path).expect("loads");
        let config = FrameBuilderConfig::default();
        let mut inputs = ReplayInputs::new(&s, config).expect("valid");
        let mut replay = FrameBuilder::new(&s, config).expect("valid");
        let map = LiveMap::from_scenario(s.clone(), config).expect("valid");
        let mut f = LiveFeed::new(
            map,
            LiveConfig {
                trigger: LiveTrigger::EgoStatus,
                warmup_cycles: start_step as u64,
                ..LiveConfig::default()
            },
        );
        let mut merge = StepMerge::new();
        let mut live = PerceptionFrame::boxed_zeroed();
        let mut expected = PerceptionFrame::boxed_zeroed();
        let wire = std::cell::RefCell::new(Wire {
            unsent: VecDeque::new(),
            ego_next: None,
            egos: VecDeque::new(),
            lists: VecDeque::new(),
        });
        let mut cycles = 0usize;
        let mut compared = 0usize;
        let mut pump = |f: &mut LiveFeed, send_during_reads: bool| {
            let read = || {
                if send_during_reads {
                    wire.borrow_mut().send_one();
                }
            };
            merge
                .pump(
                    f,
                    || {
                        read();
                        Ok::<_, String>(wire.borrow_mut().egos.pop_front())
                    },
                    |out| {
                        read();
                        Ok(match wire.borrow_mut().lists.pop_front() {
                            Some(l) => {
                                copy_object_list(&l, out);
                                true
                            }
                            None => false,
                        })
                    },
                    |feed| {
                        let step = cycles;
                        cycles += 1;
                        match feed.cycle(&mut live).map_err(|e| e.to_string())? {
                            CycleOutcome::Frame { frame_id, .. } => {
                                replay
                                    .build_logged(step, frame_id, &mut expected)
                                    .map_err(|e| e.to_string())?;
                                assert_eq!(step, start_step + frame_id as usize - 1);
                                assert!(
                                    bytes_of(&live) == bytes_of(&expected),
                                    "{}: step {step}: the live frame differs from the replayed one",
                                    path.display()
                                );
                                compared += 1;
                            }
                            CycleOutcome::WarmingUp { .. } => assert!(step < start_step),
                            CycleOutcome::NoEgoYet => unreachable!("an ego came first"),
                        }
                        Ok(())
                    },
                )
                .expect("pump");
        };
        for t in 0..s.num_steps {
            let mut e = EgoStatus::default();
            let mut l = ObjectList::boxed_zeroed();
            inputs.fill(t, &mut e, &mut l).expect("inputs");
            wire.borrow_mut().unsent.push_back((l, e));
            match delivery {
                Delivery::BurstsOfThree => {
                    if t % 3 != 2 && t + 1 < s.num_steps {
                        continue;
                    }
                    let mut w = wire.borrow_mut();
                    while !w.unsent.is_empty() || w.ego_next.is_some() {
                        w.send_one();
                    }
                    drop(w);
                    pump(&mut f, false);
                }
                Delivery::DuringEveryRead => {}
            }
        }
        if let Delivery::DuringEveryRead = delivery {
            let mut rounds = 0;
            while !wire.borrow().drained() {
                pump(&mut f, true);
                rounds += 1;
                assert!(
                    rounds < 10 * s.num_steps,
                    "the merge stopped taking messages"
                );
            }
        }
        assert_eq!(compared, s.num_steps - start_step, "{}", path.display());
        assert_eq!(f.counters().ego_refused + f.counters().objects_refused, 0);
    }
}

/// The replay publisher's inputs through the step merge, in bursts of three steps (as queues
/// fill when the adapter is slower than the feed), give every replayed frame byte for byte.
#[test]
fn every_real_scenario_played_as_inputs_gives_the_replayed_frames() {
    played_as_inputs_gives_the_replayed_frames(Delivery::BurstsOfThree);
}

/// The same when the publisher sends while the adapter drains (a message lands before every
/// read): an ObjectList taken while no EgoStatus was waiting may be the next step's, sent after
/// an EgoStatus that came in meanwhile; it must wait for the cycle after that EgoStatus's.
/// (The race behind a CI failure of `live_feed.rs`: frames 1, 4 and 5 of 3bffdcff differed.)
#[test]
fn every_real_scenario_sent_while_the_adapter_drains_gives_the_replayed_frames() {
    played_as_inputs_gives_the_replayed_frames(Delivery::DuringEveryRead);
}

#[test]
fn a_route_file_replaces_the_maps_route_and_an_unknown_lane_is_refused() {
    let dir = std::env::temp_dir().join(format!("emoe-live-route-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let map_path = dir.join("map.json");
    let mut two_lanes = map_scenario("101");
    two_lanes.lanes.push(lane("102", 3.5));
    write_atomically(
        &map_path,
        &serde_json::to_string(&two_lanes).expect("serialises"),
    );
    let config = FrameBuilderConfig::default();
    let on_route = |map: LiveMap| {
        let mut f = LiveFeed::new(
            map,
            LiveConfig {
                trigger: LiveTrigger::EgoStatus,
                warmup_cycles: 0,
                ..LiveConfig::default()
            },
        );
        let mut frame = PerceptionFrame::boxed_zeroed();
        f.on_object_list(&objects_at(1, &[])).expect("valid");
        f.on_ego_status(&ego_at(1)).expect("valid");
        f.cycle(&mut frame).expect("frame");
        let mut ids: Vec<u64> = frame.lanes[..frame.lane_count as usize]
            .iter()
            .filter(|l| l.on_route == 1)
            .map(|l| l.lane_id)
            .collect();
        ids.sort_unstable();
        (ids, frame.header.flags & flags::ROUTE_DERIVED != 0)
    };
    // no route anywhere: derived from the file's ego log, flagged
    let derived = LiveMap::load(&map_path, None, config).expect("loads");
    assert!(derived.route_derived());
    assert_eq!(on_route(derived), (vec![101], true));
    // a JSON array of lane ids
    let route_path = dir.join("route.json");
    write_atomically(&route_path, r#"["102"]"#);
    let map = LiveMap::load(&map_path, Some(&route_path), config).expect("loads");
    assert_eq!(on_route(map), (vec![102], false));
    // a scenario-format file: its route
    let mut other = map_scenario("101");
    other.route = Some(vec!["101".into(), "102".into()]);
    write_atomically(
        &route_path,
        &serde_json::to_string(&other).expect("serialises"),
    );
    let map = LiveMap::load(&map_path, Some(&route_path), config).expect("loads");
    assert_eq!(on_route(map), (vec![101, 102], false));
    // a lane the map does not have
    write_atomically(&route_path, r#"["999"]"#);
    let error = LiveMap::load(&map_path, Some(&route_path), config).expect_err("refused");
    assert!(error.to_string().contains("route"), "{error}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn live_triggers_parse() {
    assert_eq!("timer".parse(), Ok(LiveTrigger::Timer));
    assert_eq!("ego_status".parse(), Ok(LiveTrigger::EgoStatus));
    assert_eq!(" Ego-Status ".parse(), Ok(LiveTrigger::EgoStatus));
    let e = "often".parse::<LiveTrigger>().expect_err("unknown");
    assert!(e.to_string().contains("often"));
}
