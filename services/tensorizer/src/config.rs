//! What the tensorizer keeps: radii around the ego. Capacities are the contract's (`N_A`, ...).

/// Radii that bound what enters the model. Everything is measured from the ego's reference
/// point at the current step; counts beyond capacity are cut nearest-first and flagged
/// `TRUNCATED`, while things beyond a radius are simply out of scope (not a truncation).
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

/// A radius that is not a positive finite number.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("tensorizer config: {field} = {value} must be positive and finite")]
pub struct ConfigError {
    pub field: &'static str,
    pub value: f64,
}

impl TensorizerConfig {
    /// Checks the radii. `Tensorizer::new` does not refuse a bad config (its signature is fixed
    /// by the interface), so binaries reading a config file call this first; with a NaN or
    /// negative radius the tensorizer keeps nothing of that kind.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (field, value) in [
            ("map_radius_m", self.map_radius_m),
            ("agent_radius_m", self.agent_radius_m),
            ("static_radius_m", self.static_radius_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ConfigError { field, value });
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
        let unknown: toml::Table = toml::from_str("map_radius = 80.0").expect("toml");
        let e = TensorizerConfig::from_section(&unknown).expect_err("unknown key");
        assert!(e.to_string().contains("map_radius"), "{e}");
    }
}
