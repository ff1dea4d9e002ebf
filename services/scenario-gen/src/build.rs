//! What a scene family builds: the map, the ego's plan and the other actors, each with its
//! place in the driving order.

use crate::drive::{DriveParams, DriverSpec, Path, Stop, Track};
use crate::map::MapBuilder;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use scenario::{AgentType, Point2};

/// nuPlan's ego box (front 4.049 m and rear 1.127 m from the rear axle, width 2.297 m).
pub const EGO_LENGTH_M: f64 = 5.176;
pub const EGO_WIDTH_M: f64 = 2.297;
/// Box centre ahead of the rear axle: (4.049 - 1.127) / 2.
pub const EGO_REAR_AXLE_TO_CENTER_M: f64 = 1.461;

/// Scenario length: 15 s at 10 Hz.
pub const NUM_STEPS: usize = 150;
pub const DT_S: f64 = 0.1;

/// Driving order classes: a driver sees the finished tracks of every actor driven before it.
pub mod order {
    pub const STATIC: f64 = 0.0;
    pub const PEDESTRIAN: f64 = 1.0;
    pub const LEAVING: f64 = 2.0;
    pub const CYCLIST: f64 = 3.0;
    pub const PRIORITY: f64 = 4.0;
    pub const YIELDING: f64 = 5.0;
    pub const STOPPED: f64 = 6.0;
    /// Within a class, a rank in [0, 1) from the distance to the conflict (front first).
    pub fn rank(class: f64, distance_m: f64) -> f64 {
        class + (distance_m.max(0.0) / 1000.0).min(0.999)
    }
}

/// One actor of the scene.
#[derive(Debug, Clone)]
pub enum Actor {
    Moving(Box<DriverSpec>),
    Static(Track),
}

/// A scene before simulation.
#[derive(Debug, Clone)]
pub struct Scene {
    pub family: scenario::SceneType,
    /// Sub-kind, for the report (`4-way signal left`, `merge`, ...).
    pub variant: String,
    pub map: MapBuilder,
    pub ego: DriverSpec,
    pub ego_order: f64,
    pub route: Vec<String>,
    pub actors: Vec<(f64, Actor)>,
    /// The traffic lights of a signalised junction, as the drivers obey them.
    pub lights: Vec<scenario::TrafficLight>,
}

/// Builder state shared by the families.
pub struct Ctx<'r> {
    pub rng: &'r mut ChaCha8Rng,
    pub next_id: usize,
}

impl<'r> Ctx<'r> {
    pub fn new(rng: &'r mut ChaCha8Rng) -> Self {
        Self { rng, next_id: 1 }
    }

    pub fn id(&mut self, prefix: &str) -> String {
        self.next_id += 1;
        format!("{prefix}{}", self.next_id)
    }

    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        if hi <= lo {
            return lo;
        }
        self.rng.random_range(lo..hi)
    }

    pub fn chance(&mut self, p: f64) -> bool {
        self.rng.random_bool(p.clamp(0.0, 1.0))
    }

    pub fn int(&mut self, lo: usize, hi_inclusive: usize) -> usize {
        if hi_inclusive <= lo {
            return lo;
        }
        self.rng.random_range(lo..=hi_inclusive)
    }

    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> Option<&'a T> {
        if items.is_empty() {
            return None;
        }
        let i = self.rng.random_range(0..items.len());
        items.get(i)
    }

    /// A vehicle size: mostly cars, some vans, a few trucks and buses.
    pub fn vehicle_size(&mut self) -> (f64, f64) {
        let r = self.uniform(0.0, 1.0);
        if r < 0.75 {
            (self.uniform(4.2, 5.0), self.uniform(1.75, 1.95))
        } else if r < 0.93 {
            (self.uniform(5.0, 6.0), self.uniform(1.95, 2.15))
        } else {
            (self.uniform(8.0, 12.0), self.uniform(2.45, 2.6))
        }
    }

    /// A vehicle driving `pieces` from `start_s_m`.
    pub fn vehicle(
        &mut self,
        pieces: &[(Vec<Point2>, f64)],
        start_s_m: f64,
        start_speed_mps: f64,
    ) -> DriverSpec {
        let (length_m, width_m) = self.vehicle_size();
        let speed_factor = self.uniform(0.8, 1.05);
        let id = self.id("veh");
        DriverSpec {
            id,
            agent_type: AgentType::Vehicle,
            length_m,
            width_m,
            path: Path::new(pieces, true),
            start_s_m,
            start_speed_mps,
            speed_factor,
            max_speed_mps: if length_m > 7.0 { 12.0 } else { 40.0 },
            stops: Vec::new(),
            stop_at_end: false,
            ignore_types: vec![AgentType::Static],
            params: DriveParams::vehicle(),
            rear_axle_to_center_m: 0.0,
        }
    }

    pub fn cyclist(&mut self, points: Vec<Point2>, start_s_m: f64) -> DriverSpec {
        let v = self.uniform(3.5, 6.0);
        let id = self.id("cyc");
        DriverSpec {
            id,
            agent_type: AgentType::Cyclist,
            length_m: self.uniform(1.6, 1.9),
            width_m: self.uniform(0.6, 0.8),
            path: Path::new(&[(points, 13.9)], true),
            start_s_m,
            start_speed_mps: v,
            speed_factor: 1.0,
            max_speed_mps: v,
            stops: Vec::new(),
            stop_at_end: false,
            ignore_types: vec![AgentType::Static, AgentType::Pedestrian],
            params: DriveParams::vulnerable(),
            rear_axle_to_center_m: 0.0,
        }
    }

    /// A pedestrian walking `points` (not yielding to anyone: vehicles give way to it).
    pub fn pedestrian(&mut self, points: Vec<Point2>, start_s_m: f64) -> DriverSpec {
        let v = self.uniform(0.9, 1.6);
        let id = self.id("ped");
        DriverSpec {
            id,
            agent_type: AgentType::Pedestrian,
            length_m: self.uniform(0.45, 0.7),
            width_m: self.uniform(0.45, 0.7),
            path: Path::new(&[(points, 13.9)], false),
            start_s_m,
            start_speed_mps: v,
            speed_factor: 1.0,
            max_speed_mps: v,
            stops: Vec::new(),
            stop_at_end: true,
            ignore_types: vec![
                AgentType::Static,
                AgentType::Pedestrian,
                AgentType::Vehicle,
                AgentType::Cyclist,
                AgentType::Other,
            ],
            params: DriveParams::vulnerable(),
            rear_axle_to_center_m: 0.0,
        }
    }

    /// The expert ego on its path.
    pub fn ego(
        &mut self,
        pieces: &[(Vec<Point2>, f64)],
        start_s_m: f64,
        start_speed_mps: f64,
    ) -> DriverSpec {
        DriverSpec {
            id: "ego".to_string(),
            agent_type: AgentType::Vehicle,
            length_m: EGO_LENGTH_M,
            width_m: EGO_WIDTH_M,
            path: Path::new(pieces, true),
            start_s_m,
            start_speed_mps,
            speed_factor: self.uniform(0.85, 1.0),
            max_speed_mps: 40.0,
            stops: Vec::new(),
            stop_at_end: true,
            ignore_types: Vec::new(),
            params: DriveParams::expert(),
            rear_axle_to_center_m: EGO_REAR_AXLE_TO_CENTER_M,
        }
    }

    /// A static object (parked car, cone) at a pose.
    pub fn static_object(
        &mut self,
        prefix: &str,
        pos: Point2,
        heading_rad: f64,
        length_m: f64,
        width_m: f64,
    ) -> Actor {
        let id = self.id(prefix);
        Actor::Static(crate::drive::static_track(
            &id,
            AgentType::Static,
            pos,
            heading_rad,
            length_m,
            width_m,
            NUM_STEPS,
        ))
    }
}

/// A red-light window for a stop line at `s_m`.
pub fn red(s_m: f64, from_step: usize, to_step: usize) -> Stop {
    Stop {
        s_m,
        from_step,
        to_step,
    }
}

/// Arc length along pieces up to the end of piece `n` (exclusive of later ones).
pub fn length_of(pieces: &[(Vec<Point2>, f64)], n: usize) -> f64 {
    let pts: Vec<Point2> = crate::geom::concat(
        &pieces
            .iter()
            .take(n)
            .map(|p| p.0.as_slice())
            .collect::<Vec<_>>(),
    );
    scenario::polyline_length_m(&pts)
}
