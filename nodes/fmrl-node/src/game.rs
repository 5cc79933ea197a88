//! The game a node trains in. The simulators, the diagnosers and the learner declare the same
//! `catch_margin` parameter and must agree on it (the recorder declares it too, to name the game
//! in its bag): the learner replays every trajectory and validates every policy in its own
//! training game, so a simulator playing another one is caught by the outcomes it claims.
//! Certification and the verifiers play the game itself.

use fmrl_core::pong::PongConfig;

use crate::node::{Check, Param, StartError, Started};
use crate::ros_args::ParamValue;

/// The parameter's name.
pub const CATCH_MARGIN: &str = "catch_margin";

/// The declaration every training node shares.
pub fn catch_margin_param() -> Param {
    Param {
        name: CATCH_MARGIN,
        default: ParamValue::Double(0.0),
        description: "train in a stricter game: a return needs the ball within the paddle's half width less this margin (set the same on the simulators, diagnosers, learner and recorder; the certificate is about the game itself)",
        check: Check::NonNegativeReal,
        live: false,
    }
}

/// The node's training game: the default game with its `catch_margin`, refused if the margin
/// leaves no catch.
pub fn training_game(s: &Started) -> Result<PongConfig, StartError> {
    let margin = s.double(CATCH_MARGIN)?;
    PongConfig::default()
        .with_catch_margin(margin as f32)
        .map_err(|e| StartError::Parameter { name: CATCH_MARGIN.into(), reason: e.to_string() })
}
