//! Evaluation over a scenario set: one record per (scenario, planner), aggregated per scene
//! type and overall, written as markdown and JSON.

use crate::metrics::{MetricConfig, MetricReport, evaluate};
use crate::planner::{Planner, SimConfig, SimError, SimResult, simulate};
use crate::world::World;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// One simulated run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub scenario_id: String,
    pub scene_type: String,
    pub planner: String,
    pub report: MetricReport,
    /// Simulated time, seconds.
    pub simulated_s: f64,
    pub planner_failures: usize,
}

/// Runs `planner` on `world` and scores it.
pub fn run_one(
    world: &World,
    planner: &mut dyn Planner,
    sim: &SimConfig,
    metrics: &MetricConfig,
) -> Result<(RunRecord, SimResult), SimError> {
    let result = simulate(world, planner, sim)?;
    let report = evaluate(world, &result.history, &sim.params, metrics);
    let record = RunRecord {
        scenario_id: world.scenario.id.clone(),
        scene_type: world.scene_type.clone(),
        planner: planner.name().to_string(),
        report,
        simulated_s: (result.history.ego.len().saturating_sub(1)) as f64 * world.dt_s,
        planner_failures: result.planner_failures,
    };
    Ok((record, result))
}

/// Means of every metric over a group of runs, scores scaled to 100.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct GroupRow {
    pub planner: String,
    pub scene_type: String,
    pub count: usize,
    pub score: f64,
    /// 95 % percentile-bootstrap interval of `score` over the group's scenarios (resampled
    /// with replacement, [`BOOTSTRAP_RESAMPLES`] times, fixed seed).
    #[serde(default)]
    pub score_ci95: [f64; 2],
    pub no_at_fault_collisions: f64,
    pub drivable_area_compliance: f64,
    pub driving_direction_compliance: f64,
    pub making_progress: f64,
    pub progress: f64,
    pub time_to_collision: f64,
    pub speed_limit: f64,
    pub comfort: f64,
    pub collisions_per_run: f64,
    pub planner_failures: usize,
}

/// All groups, per planner: each scene type, then "overall" (the mean over all scenarios).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Summary {
    pub rows: Vec<GroupRow>,
}

/// Resamples of the bootstrap interval.
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// The 95 % percentile-bootstrap interval of the mean of `values`: resample with replacement
/// [`BOOTSTRAP_RESAMPLES`] times (a fixed splitmix64 stream, so tables regenerate identically),
/// take the 2.5th and 97.5th percentiles of the resampled means.
pub fn bootstrap_ci95(values: &[f64]) -> [f64; 2] {
    let n = values.len();
    if n == 0 {
        return [f64::NAN, f64::NAN];
    }
    let mut state: u64 = 0x05ee_d0fb_007c_1095;
    let mut next = || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    };
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| {
            (0..n)
                .map(|_| values[(next() % n as u64) as usize])
                .sum::<f64>()
                / n as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (means.len() - 1) as f64).round() as usize).min(means.len() - 1)];
    [at(0.025), at(0.975)]
}

fn row(planner: &str, scene_type: &str, runs: &[&RunRecord]) -> GroupRow {
    let n = runs.len().max(1) as f64;
    let mean = |f: &dyn Fn(&MetricReport) -> f64| {
        100.0 * runs.iter().map(|r| f(&r.report)).sum::<f64>() / n
    };
    GroupRow {
        planner: planner.to_string(),
        scene_type: scene_type.to_string(),
        count: runs.len(),
        score: mean(&|r| r.score),
        score_ci95: {
            let scores: Vec<f64> = runs.iter().map(|r| 100.0 * r.report.score).collect();
            bootstrap_ci95(&scores)
        },
        no_at_fault_collisions: mean(&|r| r.no_at_fault_collisions),
        drivable_area_compliance: mean(&|r| r.drivable_area_compliance),
        driving_direction_compliance: mean(&|r| r.driving_direction_compliance),
        making_progress: mean(&|r| r.making_progress),
        progress: mean(&|r| r.progress),
        time_to_collision: mean(&|r| r.time_to_collision),
        speed_limit: mean(&|r| r.speed_limit),
        comfort: mean(&|r| r.comfort),
        collisions_per_run: runs
            .iter()
            .map(|r| r.report.collisions.len() as f64)
            .sum::<f64>()
            / n,
        planner_failures: runs.iter().map(|r| r.planner_failures).sum(),
    }
}

/// Aggregates records; planners keep the order given, scene types sort by name.
pub fn summarize(records: &[RunRecord], planners: &[String]) -> Summary {
    let mut rows = Vec::new();
    for p in planners {
        let mine: Vec<&RunRecord> = records.iter().filter(|r| &r.planner == p).collect();
        if mine.is_empty() {
            continue;
        }
        let mut by_type: BTreeMap<&str, Vec<&RunRecord>> = BTreeMap::new();
        for r in &mine {
            by_type.entry(r.scene_type.as_str()).or_default().push(r);
        }
        for (t, runs) in &by_type {
            rows.push(row(p, t, runs));
        }
        rows.push(row(p, "overall", &mine));
    }
    Summary { rows }
}

/// The summary as a markdown table, plus a per-scenario score table.
pub fn to_markdown(
    title: &str,
    summary: &Summary,
    records: &[RunRecord],
    planners: &[String],
) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# {title}\n");
    let _ = writeln!(
        md,
        "nuPlan CLS-NR rules (see `services/sim`), scores x100. Multipliers: NC (no at-fault collisions), DAC \
         (drivable area), DDC (driving direction), MP (making progress); weighted: EP (progress, 5), TTC (5), \
         SLC (speed limit, 4), C (comfort, 2). `coll/run` counts every first contact, at fault or not.\n"
    );
    let _ = writeln!(
        md,
        "| planner | scene type | n | score | 95 % CI | NC | DAC | DDC | MP | EP | TTC | SLC | C | coll/run | planner failures |"
    );
    let _ = writeln!(
        md,
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
    );
    for r in &summary.rows {
        let label = if r.scene_type == "overall" {
            "**overall**".to_string()
        } else {
            r.scene_type.clone()
        };
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.2} | {:.1}-{:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} | {} |",
            r.planner,
            label,
            r.count,
            r.score,
            r.score_ci95[0],
            r.score_ci95[1],
            r.no_at_fault_collisions,
            r.drivable_area_compliance,
            r.driving_direction_compliance,
            r.making_progress,
            r.progress,
            r.time_to_collision,
            r.speed_limit,
            r.comfort,
            r.collisions_per_run,
            r.planner_failures
        );
    }
    let mut ids: Vec<&str> = records.iter().map(|r| r.scenario_id.as_str()).collect();
    ids.sort_unstable();
    ids.dedup();
    if ids.len() <= 50 {
        let _ = writeln!(md, "\n## Per scenario (score x100)\n");
        let _ = write!(md, "| scenario | scene type |");
        for p in planners {
            let _ = write!(md, " {p} |");
        }
        let _ = write!(md, "\n| --- | --- |");
        for _ in planners {
            let _ = write!(md, " ---: |");
        }
        let _ = writeln!(md);
        for id in ids {
            let scene = records
                .iter()
                .find(|r| r.scenario_id == id)
                .map(|r| r.scene_type.as_str())
                .unwrap_or("");
            let _ = write!(md, "| {id} | {scene} |");
            for p in planners {
                match records
                    .iter()
                    .find(|r| r.scenario_id == id && &r.planner == p)
                {
                    Some(r) => {
                        let _ = write!(md, " {:.1} |", 100.0 * r.report.score);
                    }
                    None => {
                        let _ = write!(md, " - |");
                    }
                }
            }
            let _ = writeln!(md);
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(planner: &str, scene: &str, score: f64) -> RunRecord {
        RunRecord {
            scenario_id: format!("{scene}-{score}"),
            scene_type: scene.into(),
            planner: planner.into(),
            report: MetricReport {
                score,
                progress: score,
                ..Default::default()
            },
            simulated_s: 15.0,
            planner_failures: 0,
        }
    }

    #[test]
    fn overall_is_the_mean_over_scenarios_not_over_types() {
        let records = vec![
            record("a", "x", 1.0),
            record("a", "x", 1.0),
            record("a", "y", 0.0),
        ];
        let s = summarize(&records, &["a".to_string()]);
        assert_eq!(s.rows.len(), 3);
        let overall = s
            .rows
            .iter()
            .find(|r| r.scene_type == "overall")
            .expect("overall");
        assert!((overall.score - 200.0 / 3.0).abs() < 1e-9);
        let x = s.rows.iter().find(|r| r.scene_type == "x").expect("x");
        assert_eq!(x.count, 2);
        assert!((x.score - 100.0).abs() < 1e-9);
        let md = to_markdown("t", &s, &records, &["a".to_string()]);
        assert!(md.contains("| a | **overall** | 3 | 66.67 |"), "{md}");
    }

    #[test]
    fn bootstrap_interval_covers_the_mean_and_narrows_with_more_scenarios() {
        let few: Vec<f64> = (0..10)
            .map(|i| if i % 2 == 0 { 100.0 } else { 0.0 })
            .collect();
        let many: Vec<f64> = (0..1000)
            .map(|i| if i % 2 == 0 { 100.0 } else { 0.0 })
            .collect();
        let [lo, hi] = bootstrap_ci95(&few);
        assert!(
            lo < 50.0 && hi > 50.0 && lo >= 0.0 && hi <= 100.0,
            "{lo} {hi}"
        );
        let [lo2, hi2] = bootstrap_ci95(&many);
        assert!(lo2 < 50.0 && hi2 > 50.0);
        assert!(hi2 - lo2 < (hi - lo) / 3.0, "{lo2}-{hi2} vs {lo}-{hi}");
        // all equal: a point
        assert_eq!(bootstrap_ci95(&[70.0; 5]), [70.0, 70.0]);
        // deterministic
        assert_eq!(bootstrap_ci95(&few), bootstrap_ci95(&few));
    }
}
