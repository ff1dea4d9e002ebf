//! The planning pipeline's contract: fixed-layout messages, capacities, channel tables,
//! validation and the contract hash. The one source of truth for shapes, channel order and units.
//!
//! ```
//! use ipc_types::prelude::*;
//! let mut frame = PerceptionFrame::boxed_zeroed();
//! frame.header.contract_hash = contract_hash();
//! frame.ego.history_valid[T_H - 1] = 1;
//! assert!(validate_perception_frame(&frame, None).is_ok());
//! ```

mod c_header;
mod capacity;
mod channels;
mod contract;
mod control;
mod inputs;
pub mod latency;
mod layout;
mod messages;
mod validate;

pub use c_header::{C_HEADER_PATH, c_header};
pub use capacity::*;
pub use channels::*;
pub use contract::{
    CONTRACT_JSON_PATH, CONTRACT_VERSION, TensorSpec, contract_hash, contract_hash_hex,
    contract_json, model_inputs, model_outputs,
};
pub use control::*;
pub use inputs::*;
pub use layout::{
    FieldLayout, MESSAGE_TYPE_NAMES, PrimitiveRun, StructLayout, layouts, primitive_runs,
    primitive_size,
};
pub use messages::*;
pub use validate::*;

/// Re-exported so users of the contract need not name the iceoryx2 building block crates.
pub use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// What every user of the contract imports.
pub mod prelude {
    pub use crate::capacity::*;
    pub use crate::channels::*;
    pub use crate::contract::{contract_hash, contract_hash_hex};
    pub use crate::control::*;
    pub use crate::inputs::*;
    pub use crate::messages::*;
    pub use crate::validate::*;
}

const _: () = assert!(SCENE_NAMES.len() == N_SCENE);

/// Monotonic clock in nanoseconds (`CLOCK_MONOTONIC`, shared by every process on the host):
/// the clock of every stamp in [`Header::stamps`]. A vDSO call, tens of nanoseconds.
pub fn monotonic_ns() -> u64 {
    raw_monotonic_ns()
}

fn raw_monotonic_ns() -> u64 {
    let mut ts = libc_timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into the pointer we pass.
    unsafe {
        clock_gettime(1 /* CLOCK_MONOTONIC */, &mut ts)
    };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[repr(C)]
struct libc_timespec {
    tv_sec: i64,
    tv_nsec: i64,
}

unsafe extern "C" {
    fn clock_gettime(clk: i32, ts: *mut libc_timespec) -> i32;
}
