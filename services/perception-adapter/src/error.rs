//! Errors of the frame builder.

/// Why a frame could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BuildError {
    /// The scenario breaks a rule of the format.
    #[error("scenario is invalid: {0}")]
    InvalidScenario(#[from] scenario::ValidationError),
    /// A prepared map was handed a scenario other than the one it was made from.
    #[error(
        "the prepared map is of scenario {prepared}, not of {given}: prepare one from this \
         scenario (PreparedMap::new)"
    )]
    OtherScenario { prepared: String, given: String },
    /// The step is past the scenario's end.
    #[error("step {step} is outside the scenario's {num_steps} steps")]
    StepOutOfRange { step: usize, num_steps: usize },
    /// The ego is not observed at the requested step (no current state to plan from).
    #[error("the ego is not observed at step {step}")]
    NoEgoState { step: usize },
    /// An ego history passed in (simulator) is empty or holds a non-finite value.
    #[error("ego history: {0}")]
    BadEgoHistory(&'static str),
    /// The frame built does not validate (a bug or a value beyond f32).
    #[error("built frame is invalid: {0}")]
    InvalidFrame(#[from] ipc_types::ValidationError),
}
