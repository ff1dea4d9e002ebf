//! One frame as Foxglove sees it: a `foxglove.SceneUpdate` (JSON) with the map (lane centre
//! lines, the route's lanes brighter, road edges, crosswalks), the agents' and static objects'
//! boxes, the ego's box, all candidates coloured by probability, the published plan and a text
//! with the status and reasons; a `foxglove.FrameTransform` from `map` to `ego` (a 3D panel
//! that follows `ego` keeps the car in view); and a status record for plots and tables.

use ipc_types::{
    K_A, PerceptionFrame, PlanCandidates, SCENE_NAMES, SafeTrajectory, T_H, flags, plan_status,
    reason,
};
use serde_json::{Value, json};

/// The minimal JSON schemas Foxglove needs to pick the panels (it keys on the schema name).
pub const SCENE_UPDATE_SCHEMA: &str = r#"{"title":"foxglove.SceneUpdate","type":"object","properties":{"deletions":{"type":"array"},"entities":{"type":"array"}}}"#;
pub const FRAME_TRANSFORM_SCHEMA: &str = r#"{"title":"foxglove.FrameTransform","type":"object","properties":{"timestamp":{"type":"object"},"parent_frame_id":{"type":"string"},"child_frame_id":{"type":"string"},"translation":{"type":"object"},"rotation":{"type":"object"}}}"#;
pub const STATUS_SCHEMA: &str = r#"{"title":"emoe.PlanStatus","type":"object","properties":{"frame_id":{"type":"integer"},"status":{"type":"string"},"reasons":{"type":"array","items":{"type":"string"}},"flags":{"type":"array","items":{"type":"string"}},"candidate_index":{"type":"integer"},"probability":{"type":"number"},"routed_scene":{"type":"string"},"model_version":{"type":"string"},"latency_ms":{"type":"number"}}}"#;

fn stamp(time_us: i64) -> Value {
    let ns = time_us.max(0) as u64 * 1000;
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

/// Centimetres are enough for a picture, and the JSON stays short.
fn cm(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

fn point(x: f64, y: f64) -> Value {
    json!({"x": cm(x), "y": cm(y), "z": 0.0})
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Value {
    json!({"r": r, "g": g, "b": b, "a": a})
}

fn pose(x: f64, y: f64, heading: f64) -> Value {
    let (s, c) = (heading / 2.0).sin_cos();
    json!({"position": point(x, y), "orientation": {"x": 0.0, "y": 0.0, "z": s, "w": c}})
}

fn line(points: Vec<Value>, thickness: f64, c: Value) -> Value {
    json!({
        "type": 0, "pose": pose(0.0, 0.0, 0.0), "thickness": thickness, "scale_invariant": false,
        "points": points, "color": c, "colors": [], "indices": []
    })
}

fn cube(x: f64, y: f64, heading: f64, length: f64, width: f64, c: Value) -> Value {
    json!({"pose": pose(x, y, heading), "size": {"x": length, "y": width, "z": 1.5}, "color": c})
}

fn entity(id: &str, time_us: i64, body: Value) -> Value {
    let mut e = json!({
        "timestamp": stamp(time_us), "frame_id": "map", "id": id,
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false, "metadata": [],
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [],
        "triangles": [], "texts": [], "models": []
    });
    if let (Some(e), Some(b)) = (e.as_object_mut(), body.as_object()) {
        for (k, v) in b {
            e.insert(k.clone(), v.clone());
        }
    }
    e
}

fn names<T: Copy + PartialEq>(bits: u32, table: &[(u32, T)]) -> Vec<T> {
    table
        .iter()
        .filter(|(b, _)| bits & b != 0)
        .map(|(_, n)| *n)
        .collect()
}

fn model_version(plan: &SafeTrajectory) -> String {
    let v = &plan.header.model_version;
    let n = v.iter().position(|b| *b == 0).unwrap_or(v.len());
    String::from_utf8_lossy(&v[..n]).into_owned()
}

/// The status record of a plan (topic `/emoe/status`).
pub fn status(plan: &SafeTrajectory, candidates: Option<&PlanCandidates>) -> Value {
    let h = &plan.header;
    let stamps = &h.stamps;
    let latency_ms = match (stamps.first(), stamps.last()) {
        (Some(a), Some(b)) if a.published_ns != 0 && b.published_ns >= a.published_ns => {
            (b.published_ns - a.published_ns) as f64 / 1e6
        }
        _ => f64::NAN,
    };
    json!({
        "frame_id": h.frame_id,
        "status": plan_status::name(plan.status),
        "reasons": names(plan.reasons, &reason::NAMES),
        "flags": names(h.flags, &flags::NAMES),
        "candidate_index": plan.candidate_index,
        "probability": plan.probability,
        "routed_scene": candidates
            .and_then(|c| SCENE_NAMES.get(c.routed_scene as usize).copied())
            .unwrap_or("-"),
        "model_version": model_version(plan),
        "latency_ms": if latency_ms.is_finite() { json!(latency_ms) } else { Value::Null },
    })
}

/// The ego's pose now: the frame's current history slot.
fn ego_pose(frame: &PerceptionFrame) -> (f64, f64, f64) {
    let s = frame.ego.history[T_H - 1];
    (s.x, s.y, s.heading)
}

/// The `map` -> `ego` transform at the frame's time (topic `/tf`).
pub fn transform(frame: &PerceptionFrame) -> Value {
    let (x, y, h) = ego_pose(frame);
    let (s, c) = (h / 2.0).sin_cos();
    json!({
        "timestamp": stamp(frame.header.scenario_time_us),
        "parent_frame_id": "map", "child_frame_id": "ego",
        "translation": {"x": x, "y": y, "z": 0.0},
        "rotation": {"x": 0.0, "y": 0.0, "z": s, "w": c}
    })
}

/// The scene of one answered frame (topic `/scene`).
pub fn scene_update(
    frame: &PerceptionFrame,
    candidates: Option<&PlanCandidates>,
    plan: &SafeTrajectory,
) -> Value {
    let t = frame.header.scenario_time_us;
    let polyline = |count: u32, pts: &[[f32; 2]]| -> Vec<Value> {
        pts[..(count as usize).min(pts.len())]
            .iter()
            .map(|p| point(f64::from(p[0]), f64::from(p[1])))
            .collect()
    };
    let mut map_lines = Vec::new();
    for lane in &frame.lanes[..(frame.lane_count as usize).min(frame.lanes.len())] {
        let c = if lane.on_route == 1 {
            color(0.3, 0.6, 1.0, 0.9)
        } else {
            color(0.6, 0.6, 0.6, 0.5)
        };
        let pts = polyline(lane.centerline.count, &lane.centerline.points);
        if pts.len() >= 2 {
            map_lines.push(line(pts, if lane.on_route == 1 { 0.25 } else { 0.12 }, c));
        }
    }
    for edge in &frame.road_edges[..(frame.road_edge_count as usize).min(frame.road_edges.len())] {
        let pts = polyline(edge.count, &edge.points);
        if pts.len() >= 2 {
            map_lines.push(line(pts, 0.15, color(0.9, 0.9, 0.9, 0.9)));
        }
    }
    for cw in &frame.crosswalks[..(frame.crosswalk_count as usize).min(frame.crosswalks.len())] {
        let mut pts = polyline(cw.count, &cw.points);
        if let Some(first) = pts.first().cloned() {
            pts.push(first);
        }
        if pts.len() >= 3 {
            map_lines.push(line(pts, 0.1, color(1.0, 1.0, 0.6, 0.6)));
        }
    }

    let mut boxes = Vec::new();
    for a in &frame.agents[..(frame.agent_count as usize).min(frame.agents.len())] {
        if a.history_valid[T_H - 1] != 1 {
            continue;
        }
        let s = a.history[T_H - 1];
        let c = match a.agent_type {
            ipc_types::object_type::PEDESTRIAN => color(1.0, 0.6, 0.1, 0.9),
            ipc_types::object_type::CYCLIST => color(0.9, 0.3, 0.9, 0.9),
            _ => color(0.2, 0.4, 0.9, 0.8),
        };
        boxes.push(cube(
            s.x,
            s.y,
            s.heading,
            f64::from(a.length_m),
            f64::from(a.width_m),
            c,
        ));
    }
    for st in &frame.statics[..(frame.static_count as usize).min(frame.statics.len())] {
        boxes.push(cube(
            st.x,
            st.y,
            st.heading,
            f64::from(st.length_m),
            f64::from(st.width_m),
            color(0.5, 0.5, 0.5, 0.8),
        ));
    }
    let (ex, ey, eh) = ego_pose(frame);
    let ego_box = cube(
        ex,
        ey,
        eh,
        frame.ego.length_m,
        frame.ego.width_m,
        color(0.1, 0.8, 0.2, 0.9),
    );

    let mut candidate_lines = Vec::new();
    if let Some(c) = candidates {
        let n = (c.candidate_count as usize).min(K_A);
        let best = c.probabilities[..n]
            .iter()
            .copied()
            .fold(f32::MIN_POSITIVE, f32::max);
        let [x0, y0, h0] = c.map_from_ego;
        let (s0, c0) = h0.sin_cos();
        for k in 0..n {
            let rel = f64::from(c.probabilities[k] / best).clamp(0.0, 1.0);
            let pts = c.trajectories[k]
                .iter()
                .map(|p| {
                    let (x, y) = (f64::from(p[0]), f64::from(p[1]));
                    point(x0 + c0 * x - s0 * y, y0 + s0 * x + c0 * y)
                })
                .collect();
            // the most probable modes opaque and warm, the unlikely ones faint
            candidate_lines.push(line(
                pts,
                0.08 + 0.12 * rel,
                color(1.0, 0.9 * (1.0 - rel), 0.2, 0.15 + 0.75 * rel),
            ));
        }
    }
    let plan_points = plan.points.iter().map(|p| point(p[0], p[1])).collect();
    let plan_color = if plan.status == plan_status::CANDIDATE {
        color(0.0, 1.0, 0.4, 1.0)
    } else {
        color(1.0, 0.1, 0.1, 1.0)
    };
    let reasons = names(plan.reasons, &reason::NAMES).join(", ");
    let scene = candidates
        .and_then(|c| SCENE_NAMES.get(c.routed_scene as usize).copied())
        .unwrap_or("-");
    let text = format!(
        "frame {}  {}  scene {}{}",
        plan.header.frame_id,
        plan_status::name(plan.status),
        scene,
        if reasons.is_empty() {
            String::new()
        } else {
            format!("  reasons: {reasons}")
        }
    );
    json!({
        "deletions": [],
        "entities": [
            entity("map", t, json!({"lines": map_lines})),
            entity("objects", t, json!({"cubes": boxes})),
            entity("ego", t, json!({"cubes": [ego_box], "texts": [{
                "pose": pose(ex, ey + 3.0, 0.0), "billboard": true, "font_size": 14.0,
                "scale_invariant": true, "color": color(1.0, 1.0, 1.0, 1.0), "text": text
            }]})),
            entity("candidates", t, json!({"lines": candidate_lines})),
            entity("plan", t, json!({"lines": [line(plan_points, 0.35, plan_color)]})),
        ]
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::Zeroable;

    #[test]
    fn a_scene_has_every_part_and_the_plan_in_the_map_frame() {
        let mut frame = PerceptionFrame::boxed_zeroed();
        frame.header.scenario_time_us = 2_500_000;
        frame.ego.history[T_H - 1].x = 10.0;
        frame.ego.length_m = 4.0;
        frame.ego.width_m = 2.0;
        frame.agent_count = 1;
        frame.agents[0].history_valid[T_H - 1] = 1;
        frame.agents[0].length_m = 4.5;
        let mut candidates = PlanCandidates::boxed_zeroed();
        candidates.candidate_count = 2;
        candidates.probabilities[0] = 0.9;
        candidates.probabilities[1] = 0.1;
        candidates.map_from_ego = [10.0, 0.0, 0.0];
        candidates.trajectories[0][0][0] = 1.0;
        let mut plan = SafeTrajectory::boxed_zeroed();
        plan.header.frame_id = 7;
        plan.points[0][0] = 11.0;
        plan.reasons = reason::COLLISION_RISK;
        let v = scene_update(&frame, Some(&candidates), &plan);
        let entities = v["entities"].as_array().expect("entities");
        assert_eq!(entities.len(), 5);
        assert_eq!(entities[1]["cubes"].as_array().map(Vec::len), Some(1));
        assert_eq!(entities[3]["lines"].as_array().map(Vec::len), Some(2));
        // the first candidate point: ego (10, 0) + 1 m ahead
        assert_eq!(entities[3]["lines"][0]["points"][0]["x"], json!(11.0));
        assert_eq!(entities[4]["lines"][0]["points"][0]["x"], json!(11.0));
        assert_eq!(entities[0]["timestamp"]["sec"], json!(2));
        let text = entities[2]["texts"][0]["text"].as_str().expect("text");
        assert!(
            text.contains("frame 7") && text.contains("collision_risk"),
            "{text}"
        );
        let s = status(&plan, Some(&candidates));
        assert_eq!(s["reasons"], json!(["collision_risk"]));
        assert_eq!(s["routed_scene"], json!(SCENE_NAMES[0]));
    }

    #[test]
    fn schemas_are_json() {
        for s in [SCENE_UPDATE_SCHEMA, FRAME_TRANSFORM_SCHEMA, STATUS_SCHEMA] {
            let v: Value = serde_json::from_str(s).expect("valid JSON");
            assert!(v["title"].is_string());
        }
    }
}
