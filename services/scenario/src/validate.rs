//! The format's rules beyond what serde checks: array lengths, finite values where valid,
//! index ranges, lane references.

use crate::error::ValidationError;
use crate::types::{FORMAT_NAME, FORMAT_VERSION, Point2, Scenario};
use std::collections::HashSet;

fn check_points(field: &str, points: &[Point2], min_len: usize) -> Result<(), ValidationError> {
    if points.len() < min_len {
        return Err(ValidationError::new(
            field,
            format!("{} points, at least {min_len} needed", points.len()),
        ));
    }
    for (i, p) in points.iter().enumerate() {
        if !p[0].is_finite() || !p[1].is_finite() {
            return Err(ValidationError::new(
                format!("{field}[{i}]"),
                "non-finite coordinate",
            ));
        }
    }
    Ok(())
}

impl Scenario {
    /// Checks the rules of the format. The first broken rule is reported with its field path,
    /// e.g. `agents[3].x: length 150 != num_steps 156`.
    pub fn validate(&self) -> Result<(), ValidationError> {
        if self.format != FORMAT_NAME {
            return Err(ValidationError::new(
                "format",
                format!("{:?}, expected {FORMAT_NAME:?}", self.format),
            ));
        }
        if self.version != FORMAT_VERSION {
            return Err(ValidationError::new(
                "version",
                format!(
                    "{} is not supported, expected {FORMAT_VERSION}",
                    self.version
                ),
            ));
        }
        if !(self.dt_s.is_finite() && self.dt_s > 0.0) {
            return Err(ValidationError::new(
                "dt",
                format!("{} is not a positive time", self.dt_s),
            ));
        }
        if self.num_steps == 0 {
            return Err(ValidationError::new("num_steps", "must be at least 1"));
        }
        if self.ego_index >= self.agents.len() {
            return Err(ValidationError::new(
                "ego_index",
                format!(
                    "{} out of range for {} agents",
                    self.ego_index,
                    self.agents.len()
                ),
            ));
        }
        let n = self.num_steps;
        for (i, a) in self.agents.iter().enumerate() {
            let base = format!("agents[{i}]");
            for (name, len) in [
                ("x", a.x.len()),
                ("y", a.y.len()),
                ("heading", a.heading.len()),
                ("vx", a.vx.len()),
                ("vy", a.vy.len()),
                ("valid", a.valid.len()),
            ] {
                if len != n {
                    return Err(ValidationError::new(
                        format!("{base}.{name}"),
                        format!("length {len} != num_steps {n}"),
                    ));
                }
            }
            for (name, v) in [("length", a.length_m), ("width", a.width_m)] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(ValidationError::new(
                        format!("{base}.{name}"),
                        format!("{v} is not a positive size"),
                    ));
                }
            }
            for (name, values) in [
                ("x", &a.x),
                ("y", &a.y),
                ("heading", &a.heading),
                ("vx", &a.vx),
                ("vy", &a.vy),
            ] {
                if let Some(t) = (0..n).find(|&t| a.valid[t] && !values[t].is_finite()) {
                    return Err(ValidationError::new(
                        format!("{base}.{name}[{t}]"),
                        format!("{} where valid[{t}] is true", values[t]),
                    ));
                }
            }
        }
        if !self.agents[self.ego_index].valid.iter().any(|&v| v) {
            return Err(ValidationError::new(
                format!("agents[{}].valid", self.ego_index),
                "the ego is never valid",
            ));
        }
        let mut ids = HashSet::new();
        for (i, lane) in self.lanes.iter().enumerate() {
            let base = format!("lanes[{i}]");
            if !ids.insert(lane.id.as_str()) {
                return Err(ValidationError::new(
                    format!("{base}.id"),
                    format!("duplicate lane id {:?}", lane.id),
                ));
            }
            check_points(&format!("{base}.centerline"), &lane.centerline, 2)?;
            if let Some(b) = &lane.left_boundary {
                check_points(&format!("{base}.left_boundary"), b, 2)?;
            }
            if let Some(b) = &lane.right_boundary {
                check_points(&format!("{base}.right_boundary"), b, 2)?;
            }
            if let Some(v) = lane.speed_limit_mps
                && !(v.is_finite() && v >= 0.0)
            {
                return Err(ValidationError::new(
                    format!("{base}.speed_limit_mps"),
                    format!("{v} is not a speed"),
                ));
            }
        }
        for (i, edge) in self.road_edges.iter().enumerate() {
            check_points(&format!("road_edges[{i}]"), edge, 2)?;
        }
        for (i, area) in self.drivable_areas.iter().enumerate() {
            check_points(&format!("drivable_areas[{i}]"), area, 3)?;
        }
        for (i, cw) in self.crosswalks.iter().enumerate() {
            check_points(&format!("crosswalks[{i}]"), cw, 3)?;
        }
        // Connectivity may point outside the map crop (recorded maps are cut to a radius), so
        // dangling successor ids are allowed; a route must name lanes that exist.
        if let Some(route) = &self.route {
            for (i, id) in route.iter().enumerate() {
                if !ids.contains(id.as_str()) {
                    return Err(ValidationError::new(
                        format!("route[{i}]"),
                        format!("unknown lane id {id:?}"),
                    ));
                }
            }
        }
        // a light governs a lane of the map, one state per step, at most one light per lane
        let mut lit = HashSet::new();
        for (i, light) in self.traffic_lights.iter().enumerate() {
            let id = light.lane_id.as_str();
            if !ids.contains(id) {
                return Err(ValidationError::new(
                    format!("traffic_lights[{i}].lane_id"),
                    format!("unknown lane id {id:?}"),
                ));
            }
            if !lit.insert(id) {
                return Err(ValidationError::new(
                    format!("traffic_lights[{i}].lane_id"),
                    format!("lane {id:?} has a light already"),
                ));
            }
            if light.state.len() != n {
                return Err(ValidationError::new(
                    format!("traffic_lights[{i}].state"),
                    format!("length {} != num_steps {n}", light.state.len()),
                ));
            }
        }
        Ok(())
    }

    /// The light state of lane `lane_id` at step `t` (`unknown` where the lane has no light or
    /// `t` is beyond the steps).
    pub fn light_state(&self, lane_id: &str, t: usize) -> crate::types::LightState {
        self.traffic_lights
            .iter()
            .find(|l| l.lane_id == lane_id)
            .and_then(|l| l.state.get(t).copied())
            .unwrap_or_default()
    }

    /// The ego's track. Loaded scenarios are validated, so the index is in range; for a
    /// hand-built one that may break it, use [`Scenario::try_ego`].
    pub fn ego(&self) -> &crate::types::Agent {
        &self.agents[self.ego_index]
    }

    /// The ego's track, or `None` where `ego_index` is out of range.
    pub fn try_ego(&self) -> Option<&crate::types::Agent> {
        self.agents.get(self.ego_index)
    }

    /// The duration covered by the steps, seconds.
    pub fn duration_s(&self) -> f64 {
        self.num_steps.saturating_sub(1) as f64 * self.dt_s
    }
}
