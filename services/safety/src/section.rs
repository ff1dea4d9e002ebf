//! `[safety]` of planner.toml -> [`SafetyConfig`]: the one translation the safety stage and the
//! in-process reference chain share, so the two cannot read the same file differently.

use crate::supervisor::SafetyConfig;

/// A `[safety]` key that is unknown or of the wrong type.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("config key safety.{key}: {problem}")]
pub struct SectionError {
    pub key: String,
    pub problem: String,
}

/// Every key `[safety]` knows.
pub const KEYS: [&str; 7] = [
    "post_processor",
    "min_horizon_s",
    "collision_horizon_s",
    "drivable_horizon_s",
    "drivable_interval_s",
    "emergency_ttc_s",
    "emergency_decel_mps2",
];

/// The numeric field a key sets.
fn number_field<'a>(c: &'a mut SafetyConfig, key: &str) -> Option<&'a mut f64> {
    Some(match key {
        "min_horizon_s" => &mut c.min_horizon_s,
        "collision_horizon_s" => &mut c.checks.collision_horizon_s,
        "drivable_horizon_s" => &mut c.checks.drivable_horizon_s,
        "drivable_interval_s" => &mut c.checks.drivable_interval_s,
        "emergency_ttc_s" => &mut c.checks.emergency_ttc_s,
        "emergency_decel_mps2" => &mut c.checks.emergency_decel_mps2,
        _ => return None,
    })
}

/// The safety library's config from the `[safety]` table; keys not given keep their defaults.
pub fn safety_config_from_section(section: &toml::Table) -> Result<SafetyConfig, SectionError> {
    let mut c = SafetyConfig::default();
    let err = |key: &str, problem: &str| SectionError {
        key: key.to_string(),
        problem: problem.to_string(),
    };
    for (key, value) in section {
        match key.as_str() {
            "post_processor" => {
                c.post_processor = value
                    .as_str()
                    .ok_or_else(|| err(key, "expected a string"))?
                    .to_string();
            }
            other => {
                let Some(field) = number_field(&mut c, other) else {
                    return Err(err(other, &format!("unknown (known: {})", KEYS.join(", "))));
                };
                *field = value
                    .as_float()
                    .or(value.as_integer().map(|i| i as f64))
                    .ok_or_else(|| err(key, "expected a number"))?;
            }
        }
    }
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_read_and_unknown_or_mistyped_keys_named() {
        let t: toml::Table = toml::from_str(
            "post_processor = \"scoring\"\nmin_horizon_s = 2\nemergency_ttc_s = 1.2",
        )
        .expect("toml");
        let c = safety_config_from_section(&t).expect("valid section");
        assert_eq!(c.post_processor, "scoring");
        assert_eq!(c.min_horizon_s, 2.0);
        assert_eq!(c.checks.emergency_ttc_s, 1.2);
        let bad: toml::Table = toml::from_str("min_horizon_s = \"long\"").expect("toml");
        assert_eq!(
            safety_config_from_section(&bad).expect_err("mistyped").key,
            "min_horizon_s"
        );
        for key in &KEYS[1..] {
            let t: toml::Table = toml::from_str(&format!("{key} = 0.7")).expect("toml");
            let c = safety_config_from_section(&t).expect("a numeric key");
            assert_ne!(c, SafetyConfig::default(), "{key} sets nothing");
        }
        let unknown: toml::Table = toml::from_str("speed = 3").expect("toml");
        assert!(
            safety_config_from_section(&unknown)
                .expect_err("unknown key")
                .to_string()
                .contains("safety.speed")
        );
    }
}
