//! `[safety]` of planner.toml -> [`SafetyConfig`]: the one translation the safety stage and the
//! in-process reference chain share, so the two cannot read the same file differently.
//!
//! Flat keys set the supervisor and the "basic" checks; three subtables set the rest, each
//! field optional (the default otherwise), unknown fields refused by name, every value checked
//! against its range before the stage starts:
//! `[safety.limits]` ([`crate::KinematicLimits`]), `[safety.stop]` ([`crate::StopProfile`]) and
//! `[safety.scoring]` ([`crate::ScoringConfig`]).

use crate::supervisor::SafetyConfig;

/// A `[safety]` key that is unknown or of the wrong type.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("config key safety.{key}: {problem}")]
pub struct SectionError {
    pub key: String,
    pub problem: String,
}

/// Every flat key `[safety]` knows.
pub const KEYS: [&str; 9] = [
    "post_processor",
    "min_horizon_s",
    "max_plan_deviation_m",
    "collision_horizon_s",
    "drivable_horizon_s",
    "drivable_interval_s",
    "emergency_ttc_s",
    "emergency_decel_mps2",
    "red_light_max_decel_mps2",
];

/// The subtables of `[safety]`.
pub const TABLES: [&str; 3] = ["limits", "stop", "scoring"];

/// The numeric field a key sets.
fn number_field<'a>(c: &'a mut SafetyConfig, key: &str) -> Option<&'a mut f64> {
    Some(match key {
        "min_horizon_s" => &mut c.min_horizon_s,
        "max_plan_deviation_m" => &mut c.max_plan_deviation_m,
        "collision_horizon_s" => &mut c.checks.collision_horizon_s,
        "drivable_horizon_s" => &mut c.checks.drivable_horizon_s,
        "drivable_interval_s" => &mut c.checks.drivable_interval_s,
        "emergency_ttc_s" => &mut c.checks.emergency_ttc_s,
        "emergency_decel_mps2" => &mut c.checks.emergency_decel_mps2,
        "red_light_max_decel_mps2" => &mut c.checks.red_light_max_decel_mps2,
        _ => return None,
    })
}

/// One subtable into its typed config: serde's message names an unknown or mistyped field.
fn table<T: serde::de::DeserializeOwned>(
    key: &str,
    value: &toml::Value,
) -> Result<T, SectionError> {
    if !value.is_table() {
        return Err(SectionError {
            key: key.to_string(),
            problem: format!("expected a table ([safety.{key}])"),
        });
    }
    value
        .clone()
        .try_into()
        .map_err(|e: toml::de::Error| SectionError {
            key: key.to_string(),
            problem: e.message().trim().to_string(),
        })
}

/// The safety library's config from the `[safety]` table; keys not given keep their defaults.
/// Every value is checked against its range here, so a bad file is refused with the key named
/// before any stage starts.
pub fn safety_config_from_section(section: &toml::Table) -> Result<SafetyConfig, SectionError> {
    let mut c = SafetyConfig::default();
    let err = |key: &str, problem: &str| SectionError {
        key: key.to_string(),
        problem: problem.to_string(),
    };
    for (key, value) in section {
        match key.as_str() {
            "limits" => {
                c.limits = table(key, value)?;
                c.limits.validate().map_err(|p| err(key, p))?;
            }
            "stop" => {
                c.stop = table(key, value)?;
                c.stop.validate().map_err(|p| err(key, p))?;
            }
            "scoring" => {
                c.scoring = table(key, value)?;
                c.scoring.validate().map_err(|p| err(key, p))?;
            }
            "post_processor" => {
                c.post_processor = value
                    .as_str()
                    .ok_or_else(|| err(key, "expected a string"))?
                    .to_string();
            }
            other => {
                let Some(field) = number_field(&mut c, other) else {
                    return Err(err(
                        other,
                        &format!(
                            "unknown (known: {}; tables: {})",
                            KEYS.join(", "),
                            TABLES.join(", ")
                        ),
                    ));
                };
                *field = value
                    .as_float()
                    .or(value.as_integer().map(|i| i as f64))
                    .ok_or_else(|| err(key, "expected a number"))?;
            }
        }
    }
    // the ranges of the flat keys: the supervisor's own check, with the key named (its
    // messages start with the key)
    if let Err(e) = crate::Supervisor::check_config(&c) {
        let text = match e {
            crate::SafetyError::InvalidConfig(p) => p.to_string(),
            other => other.to_string(),
        };
        return Err(match text.split_once(' ') {
            Some((key, rest)) if KEYS.contains(&key) => err(key, rest),
            _ => err("", &text),
        });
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
                .contains("tables: limits, stop, scoring")
        );
        assert!(
            safety_config_from_section(&unknown)
                .expect_err("unknown key")
                .to_string()
                .contains("safety.speed")
        );
    }

    #[test]
    fn the_subtables_set_every_limit_and_refuse_unknown_or_out_of_range_values() {
        let t: toml::Table = toml::from_str(
            "[limits]\nmax_speed_mps = 20\nmax_lon_accel_mps2 = 3.0\nwheel_base_m = 2.8\n\
             [stop]\ndecel_mps2 = 2.5\n[scoring]\ntop_k = 6\nkeep_most_probable_when_safe = false\n\
             drive_latest_contact = false",
        )
        .expect("toml");
        let c = safety_config_from_section(&t).expect("valid subtables");
        assert_eq!(c.limits.max_speed_mps, 20.0);
        assert_eq!(c.limits.max_lon_accel_mps2, 3.0);
        assert_eq!(c.limits.wheel_base_m, 2.8);
        // the fields not given keep their defaults
        assert_eq!(
            c.limits.max_jerk_mps3,
            crate::KinematicLimits::default().max_jerk_mps3
        );
        assert_eq!(c.stop.decel_mps2, 2.5);
        assert_eq!(c.scoring.top_k, 6);
        assert!(!c.scoring.keep_most_probable_when_safe);
        assert!(!c.scoring.drive_latest_contact && c.scoring.keep_most_probable_off_road);
        let refused = |text: &str| {
            let t: toml::Table = toml::from_str(text).expect("toml");
            safety_config_from_section(&t).expect_err(text).to_string()
        };
        let e = refused("[limits]\nmax_sped_mps = 20");
        assert!(
            e.contains("safety.limits") && e.contains("max_sped_mps"),
            "{e}"
        );
        let e = refused("[limits]\nmax_speed_mps = -1");
        assert!(
            e.contains("safety.limits") && e.contains("max_speed_mps must be in"),
            "{e}"
        );
        let e = refused("[limits]\nmax_speed_mps = \"fast\"");
        assert!(e.contains("safety.limits"), "{e}");
        let e = refused("[stop]\ndecel_mps2 = 9");
        assert!(e.contains("safety.stop") && e.contains("4.05"), "{e}");
        let e = refused("[scoring]\ntop_k = 0");
        assert!(e.contains("safety.scoring") && e.contains("top_k"), "{e}");
        let e = refused("[scoring]\nprobability_weight = nan");
        assert!(e.contains("probability_weight"), "{e}");
        let e = refused("limits = 3");
        assert!(e.contains("expected a table"), "{e}");
        let e = refused("min_horizon_s = 20");
        assert!(e.contains("safety.min_horizon_s: must be in"), "{e}");
        let e = refused("collision_horizon_s = 0");
        assert!(e.contains("collision_horizon_s"), "{e}");
        // the defaults pass their own checks
        let empty = toml::Table::new();
        assert_eq!(
            safety_config_from_section(&empty).expect("defaults"),
            SafetyConfig::default()
        );
    }

    #[test]
    fn the_defaults_planner_toml_documents_are_the_defaults() {
        // config/planner.toml shows every [safety] key commented out with its default: those
        // lines, uncommented, must give SafetyConfig::default()
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/planner.toml");
        let text = std::fs::read_to_string(path).expect("config/planner.toml");
        let safety = &text[text.find("\n[safety]").expect("a [safety] section")..];
        let mut doc = String::new();
        let mut keys = 0;
        for line in safety.lines().skip(2) {
            let Some(body) = line.strip_prefix("# ") else {
                continue;
            };
            // `key = value   # note` and `[safety.table]   # note`
            let body = body.split(" # ").next().unwrap_or("").trim();
            let is_table = body.starts_with("[safety.") && body.ends_with(']');
            let is_key = body.split_once(" = ").is_some_and(|(k, _)| {
                !k.is_empty()
                    && k.chars()
                        .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
            });
            if is_table {
                doc.push_str(&body.replacen("[safety.", "[", 1));
            } else if is_key {
                keys += 1;
                doc.push_str(body);
            } else {
                continue;
            }
            doc.push('\n');
        }
        let table: toml::Table = toml::from_str(&doc).expect("the documented keys parse");
        assert!(keys >= 30, "{keys} documented keys:\n{doc}");
        assert_eq!(
            safety_config_from_section(&table).expect("documented defaults"),
            SafetyConfig::default(),
            "{doc}"
        );
    }
}
