//! The live feed's input messages: what a vehicle's localisation ([`EgoStatus`]) and
//! perception ([`ObjectList`]) publish each cycle, in the map frame of the HD map the
//! perception adapter loaded. The adapter keeps the histories itself and builds the
//! PerceptionFrame from the latest of each (`docs/vehicle.md`).
//!
//! Fixed layout like every message: `#[repr(C)]`, explicit counts, `u8` codes and flags.
//!
//! ```
//! use ipc_types::prelude::*;
//! let mut list = ObjectList::boxed_zeroed();
//! list.contract_hash = contract_hash();
//! list.timestamp_us = 100_000;
//! let car = TrackedObject { track_id: 7, length_m: 4.5, width_m: 1.9, ..TrackedObject::default() };
//! assert!(list.push(car));
//! assert_eq!(list.count, 1);
//! assert!(validate_object_list(&list, None).is_ok());
//! ```

use crate::messages::Zeroable;
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Tracked objects an [`ObjectList`] can carry: every agent and static object a
/// PerceptionFrame can hold (`FRAME_AGENTS + FRAME_STATICS`).
pub const OBJECT_LIST_CAP: usize = crate::capacity::FRAME_AGENTS + crate::capacity::FRAME_STATICS;

/// Object type codes (`TrackedObject::object_type`): the frame's [`crate::agent_type`] codes,
/// plus `STATIC` for objects that never move (cones, barriers, bollards: sent as static
/// objects, not agents).
pub mod object_type {
    pub const VEHICLE: u8 = crate::agent_type::VEHICLE;
    pub const PEDESTRIAN: u8 = crate::agent_type::PEDESTRIAN;
    pub const CYCLIST: u8 = crate::agent_type::CYCLIST;
    pub const OTHER: u8 = crate::agent_type::OTHER;
    pub const STATIC: u8 = 4;
    pub const MAX: u8 = STATIC;
}

/// The ego's state from localisation, one per cycle (`emoe/ego_status`). Pose and velocity in
/// the map frame of the loaded map, at the ego's reference point (the point the map's ego
/// log and the planner's trajectories use: scenario files, the box centre).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("emoe::EgoStatus")]
pub struct EgoStatus {
    /// The contract hash the producer was built for (see [`crate::contract_hash`]).
    pub contract_hash: u64,
    /// The producer's message counter: +1 per message (a jump counts as lost messages).
    pub sequence: u64,
    /// Vehicle (or scenario) time of the state, microseconds; strictly increasing. The frame
    /// built from it carries this time.
    pub timestamp_us: i64,
    /// m, map frame
    pub x_m: f64,
    /// m, map frame
    pub y_m: f64,
    /// rad, map frame (the adapter wraps it to (-pi, pi])
    pub heading_rad: f64,
    /// m/s, map frame
    pub vx_mps: f64,
    /// m/s, map frame
    pub vy_mps: f64,
    /// m/s^2, ego frame (longitudinal)
    pub ax_mps2: f64,
    /// m/s^2, ego frame (lateral)
    pub ay_mps2: f64,
    /// rad/s
    pub yaw_rate_radps: f64,
    /// rad, front wheel
    pub steering_rad: f64,
    /// m, the ego's box (> 0)
    pub length_m: f64,
    /// m, the ego's box (> 0)
    pub width_m: f64,
}

/// One tracked object of an [`ObjectList`]: box centre, map frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct TrackedObject {
    /// The tracker's id, stable while the object is tracked; never 0. An id seen again after a
    /// gap continues the same track's history.
    pub track_id: u64,
    /// m, map frame
    pub x_m: f64,
    /// m, map frame
    pub y_m: f64,
    /// rad, map frame (the adapter wraps it to (-pi, pi])
    pub heading_rad: f64,
    /// m/s, map frame
    pub vx_mps: f64,
    /// m/s, map frame
    pub vy_mps: f64,
    /// m (> 0)
    pub length_m: f32,
    /// m (> 0)
    pub width_m: f32,
    /// [`object_type`]
    pub object_type: u8,
    /// 1 where the tracker has no box size and length/width are per-type defaults
    pub size_is_default: u8,
    pub _pad: [u8; 6],
}

/// The tracked objects of one perception cycle (`emoe/object_list`), the ego not among them.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("emoe::ObjectList")]
pub struct ObjectList {
    /// The contract hash the producer was built for (see [`crate::contract_hash`]).
    pub contract_hash: u64,
    /// The producer's message counter: +1 per message.
    pub sequence: u64,
    /// Vehicle (or scenario) time of the detections, microseconds; strictly increasing.
    pub timestamp_us: i64,
    /// Objects in `objects` (at most [`OBJECT_LIST_CAP`]; more is a malformed message).
    pub count: u32,
    /// 1 when the producer had more objects than fit and sent only `OBJECT_LIST_CAP` of them
    /// (the nearest, when it can tell): the frame built from it is flagged TRUNCATED.
    pub over_capacity: u8,
    pub _pad: [u8; 3],
    pub objects: [TrackedObject; OBJECT_LIST_CAP],
}

impl ObjectList {
    /// Appends `object`; when the list is full, drops it, sets `over_capacity` and returns false.
    pub fn push(&mut self, object: TrackedObject) -> bool {
        let n = self.count as usize;
        if n >= OBJECT_LIST_CAP {
            self.over_capacity = 1;
            return false;
        }
        self.objects[n] = object;
        self.count += 1;
        true
    }

    /// The objects in use (`count` clamped to the capacity).
    pub fn objects(&self) -> &[TrackedObject] {
        &self.objects[..(self.count as usize).min(OBJECT_LIST_CAP)]
    }
}

// SAFETY: repr(C), integers, floats and arrays of them only.
unsafe impl Zeroable for EgoStatus {}
// SAFETY: repr(C), integers, floats and arrays of them only.
unsafe impl Zeroable for ObjectList {}

const _: () = {
    use core::mem::{align_of, size_of};
    assert!(size_of::<EgoStatus>() == 8 * 14);
    assert!(size_of::<TrackedObject>() == 64);
    assert!(align_of::<ObjectList>() == 8);
    assert!(size_of::<ObjectList>() == 32 + 64 * OBJECT_LIST_CAP);
};
