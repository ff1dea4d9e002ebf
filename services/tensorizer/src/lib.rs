//! PerceptionFrame -> FeatureTensors: ego-frame transform, nearest-N selection, polyline
//! resampling, padding and masks; also the frame helpers that build training samples (the
//! `dataset` crate cuts them).
//!
//! The service binary, the in-process reference path, the benchmark and the dataset builder
//! all call [`Tensorizer::tensorize`], so serving and training cannot disagree. Ground-truth
//! futures go through the same transform ([`ego_future_in_ego_frame`],
//! [`agent_futures_in_ego_frame`]).
//!
//! ```
//! use ipc_types::prelude::*;
//! use tensorizer::{Tensorizer, TensorizerConfig};
//! let mut frame = PerceptionFrame::boxed_zeroed();
//! frame.header.contract_hash = contract_hash();
//! frame.ego.history_valid[T_H - 1] = 1;
//! let mut out = FeatureTensors::boxed_zeroed();
//! let mut tensorizer = Tensorizer::new(TensorizerConfig::default());
//! let stats = tensorizer.tensorize(&frame, &mut out)?;
//! assert_eq!(stats.agents_kept, 0);
//! # Ok::<(), tensorizer::TensorizeError>(())
//! ```

mod config;
mod error;
mod frames;
mod future;
mod polyline;
pub mod reference;
mod tensorize;

pub use config::{ConfigError, Expected, SectionError, TensorizerConfig};
pub use error::TensorizeError;
pub use frames::{EgoFrameState, map_from_ego_of, map_from_ego_pose, to_ego_frame};
pub use future::{agent_futures_in_ego_frame, ego_future_in_ego_frame};
pub use tensorize::{TensorizeStats, Tensorizer};
