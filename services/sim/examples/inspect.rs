//! Prints, per step of one closed-loop run, the ego's deviation from the log and how far its
//! corners are outside the drivable area: `cargo run --release -p sim --example inspect --
//! SCENARIO.json [PLANNER]`.

use anyhow::{Context, Result};

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .context("usage: inspect SCENARIO.json [PLANNER]")?;
    let name = args.next().unwrap_or_else(|| "log_replay".into());
    let world = sim::World::new(scenario::Scenario::load(&path)?)?;
    let mut planner = sim::planners::baseline(&name).context("unknown planner")?;
    let cfg = sim::SimConfig::default();
    let result = sim::simulate(&world, planner.as_mut(), &cfg)?;
    // the logged centre path, to measure the tracker's lateral error (not its lag along it)
    let log_path = world.ego_log.path();
    let mut worst_lat: f64 = 0.0;
    let mut worst_out: f64 = 0.0;
    let mut worst_log_out: f64 = 0.0;
    let start = result.history.start_step;
    for (k, e) in result.history.ego.iter().enumerate() {
        // the log step (the run starts at the first step with a valid ego)
        let i = start + k;
        let c0 = e.center(&cfg.params);
        let lat = log_path
            .project(c0)
            .map(|p| p.lateral_m.abs())
            .unwrap_or(f64::NAN);
        worst_lat = worst_lat.max(lat);
        // the logged box itself
        let log_out = world
            .ego_log
            .state(i)
            .map(|s| {
                let b = sim::OrientedBox::new(
                    sim::Pose2::new(s.x_m, s.y_m, s.heading_rad),
                    cfg.params.length_m(),
                    cfg.params.width_m,
                );
                b.corners()
                    .iter()
                    .map(|p| world.map.distance_outside_drivable_m(*p))
                    .fold(0.0, f64::max)
            })
            .unwrap_or(0.0);
        worst_log_out = worst_log_out.max(log_out);
        let c = e.center(&cfg.params);
        let dev = world
            .ego_log
            .state(i)
            .map(|s| (s.x_m - c[0]).hypot(s.y_m - c[1]))
            .unwrap_or(f64::NAN);
        let out = e
            .footprint(&cfg.params)
            .corners()
            .iter()
            .map(|p| world.map.distance_outside_drivable_m(*p))
            .fold(0.0, f64::max);
        worst_out = worst_out.max(out);
        if out > 0.0 || i % 10 == 0 || k < 20 {
            println!(
                "step {i:3} lat {lat:5.2} log_out {log_out:5.2} x {:8.2} y {:8.2} h {:6.3} v {:5.2} a {:5.2} steer {:6.3} dev_from_log {dev:5.2} outside {out:5.2} lanes {:?}",
                e.pose.x_m,
                e.pose.y_m,
                e.pose.heading_rad,
                e.speed_mps,
                e.accel_mps2,
                e.steering_angle_rad,
                world.map.car_lanes_at(c)
            );
        }
    }
    println!(
        "worst: lateral error from the logged path {worst_lat:.2} m, tracked corner outside {worst_out:.2} m, logged corner outside {worst_log_out:.2} m"
    );
    Ok(())
}
