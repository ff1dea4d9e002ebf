//! What the tensorizer keeps: radii around the ego and how many of each kind, nearest first.
//! Capacities are the contract's (`N_A`, ...).

use ipc_types::{N_A, N_M, N_S};

/// Radii and counts that bound what enters the model. Everything is measured from the ego's
/// reference point at the current step; counts beyond capacity are cut nearest-first and flagged
/// `TRUNCATED`, while things beyond a radius or past a `max_*` count are simply out of scope
/// (not a truncation: the model is given the nearest `max_*`, as configured).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TensorizerConfig {
    /// Lanes and crosswalks are kept where they come this close; each kept polyline is clipped
    /// to the part inside this disc before resampling, so the L_P points describe the road
    /// the ego can reach rather than a long lane's far end.
    pub map_radius_m: f64,
    /// Agents whose current box centre is farther are left out.
    pub agent_radius_m: f64,
    /// Static objects whose box centre is farther are left out.
    pub static_radius_m: f64,
    /// At most this many agents are written, nearest first (1..=N_A; default N_A).
    pub max_agents: usize,
    /// At most this many static objects are written, nearest first (1..=N_S).
    pub max_static_objects: usize,
    /// At most this many polylines (lanes and crosswalks) are written: the route's lanes
    /// first, then the nearest (1..=N_M; default N_M). A cap near the generated world's
    /// densest junction (32) shows the model a real city map (all 96 slots filled) as sparse
    /// as its training world; what that does in closed loop is in
    /// docs/results/map-density.md.
    pub max_map_polylines: usize,
    /// Where the route goes on in the lane beside the ego's (a lane change: consecutive
    /// `FrameLane::route_index`), the reference line moves over to that lane along this many
    /// metres (a smoothstep, picked up where the ego is between the two lanes); 0 keeps the line
    /// in the ego's lane. Frames without route order (`route_index` 0) never change lanes.
    pub lane_change_m: f64,
    /// Validate the input frame with `ipc_types::validate_perception_frame` before reading it.
    /// Leave on unless the caller has just validated the same frame.
    pub validate_input: bool,
}

impl Default for TensorizerConfig {
    fn default() -> Self {
        Self {
            // 80 m covers ~5 s at urban speeds ahead; the model's map encoder sees 96 polylines.
            map_radius_m: 80.0,
            agent_radius_m: 100.0,
            static_radius_m: 80.0,
            max_agents: N_A,
            max_static_objects: N_S,
            max_map_polylines: N_M,
            // the generated world's expert changes lanes over 45-70 m
            lane_change_m: 50.0,
            validate_input: true,
        }
    }
}

impl TensorizerConfig {
    /// The stage's config from planner.toml's `[tensorizer]` table: keys not given keep their
    /// defaults, an unknown key or a bad radius is refused with the key named. The one
    /// translation the stage binary, the in-process chain and the launcher's start-up check
    /// share. `validate_input` is off: the stage validates each frame itself (against the
    /// previous one), the library need not do it a second time.
    pub fn from_section(section: &toml::Table) -> Result<Self, SectionError> {
        let mut c: TensorizerConfig = section
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| SectionError(e.message().to_string()))?;
        c.validate().map_err(|e| SectionError(e.to_string()))?;
        c.validate_input = false;
        Ok(c)
    }
}

/// planner.toml's `[tensorizer]` could not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("config key [tensorizer]: {0}")]
pub struct SectionError(pub String);

/// A radius that is not a positive finite number, or a count outside 1..=capacity.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("tensorizer config: {field} = {value} must be {expected}")]
pub struct ConfigError {
    pub field: &'static str,
    pub value: f64,
    pub expected: Expected,
}

/// What a [`ConfigError`]'s value should have been.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expected {
    PositiveFinite,
    NonNegativeFinite,
    /// A count in 1..=`capacity` (the contract's `N_A`, `N_S` or `N_M`).
    Count {
        capacity: usize,
    },
}

impl core::fmt::Display for Expected {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Expected::PositiveFinite => f.write_str("positive and finite"),
            Expected::NonNegativeFinite => f.write_str("0 or more and finite"),
            Expected::Count { capacity } => write!(f, "in 1..={capacity} (the capacity)"),
        }
    }
}

impl TensorizerConfig {
    /// Checks the radii and counts. `Tensorizer::new` does not refuse a bad config (its signature is fixed
    /// by the interface), so binaries reading a config file call this first; with a NaN or
    /// negative radius the tensorizer keeps nothing of that kind.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (field, value) in [
            ("map_radius_m", self.map_radius_m),
            ("agent_radius_m", self.agent_radius_m),
            ("static_radius_m", self.static_radius_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ConfigError {
                    field,
                    value,
                    expected: Expected::PositiveFinite,
                });
            }
        }
        if !(self.lane_change_m.is_finite() && self.lane_change_m >= 0.0) {
            return Err(ConfigError {
                field: "lane_change_m",
                value: self.lane_change_m,
                expected: Expected::NonNegativeFinite,
            });
        }
        for (field, value, capacity) in [
            ("max_agents", self.max_agents, N_A),
            ("max_static_objects", self.max_static_objects, N_S),
            ("max_map_polylines", self.max_map_polylines, N_M),
        ] {
            if !(1..=capacity).contains(&value) {
                return Err(ConfigError {
                    field,
                    value: value as f64,
                    expected: Expected::Count { capacity },
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_section_keeps_defaults_and_names_what_is_wrong() {
        let c = TensorizerConfig::from_section(&toml::Table::new()).expect("empty section");
        assert_eq!(c.map_radius_m, TensorizerConfig::default().map_radius_m);
        assert!(!c.validate_input);
        let t: toml::Table = toml::from_str("agent_radius_m = 50.0").expect("toml");
        assert_eq!(
            TensorizerConfig::from_section(&t)
                .expect("valid")
                .agent_radius_m,
            50.0
        );
        let bad: toml::Table = toml::from_str("map_radius_m = -1.0").expect("toml");
        let e = TensorizerConfig::from_section(&bad).expect_err("negative radius");
        assert!(e.to_string().contains("map_radius_m"), "{e}");
        let t: toml::Table = toml::from_str("max_map_polylines = 96").expect("toml");
        assert_eq!(
            TensorizerConfig::from_section(&t)
                .expect("valid")
                .max_map_polylines,
            96
        );
        for bad in [
            "max_map_polylines = 97",
            "max_agents = 0",
            "max_static_objects = 17",
            "lane_change_m = -5.0",
        ] {
            let t: toml::Table = toml::from_str(bad).expect("toml");
            let e = TensorizerConfig::from_section(&t).expect_err(bad);
            let key = bad.split(' ').next().expect("key");
            assert!(e.to_string().contains(key), "{e}");
        }
        let unknown: toml::Table = toml::from_str("map_radius = 80.0").expect("toml");
        let e = TensorizerConfig::from_section(&unknown).expect_err("unknown key");
        assert!(e.to_string().contains("map_radius"), "{e}");
    }
}
