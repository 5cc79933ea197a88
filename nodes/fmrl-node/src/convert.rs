//! Conversions between pong_msgs messages and fmrl-core types. Everything read from the network
//! is checked here: an action code that is not an action, weights whose shape does not match
//! their layer sizes or that hold NaN, a state outside the game. A refused message yields an
//! error naming the problem; nothing panics.

use fmrl_core::dataset::{ExpertLabel, LabelSource, Provenance};
use fmrl_core::policy::{Dense, Mlp, Policy, PolicyError, MAX_LAYER_WIDTH};
use fmrl_core::pong::{Action, Outcome, PongConfig, PongError, PongState};
use fmrl_core::trajectory::Trajectory;
use ndarray::{Array1, Array2};
use pong_msgs as msg;

/// Why a message was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConversionError {
    /// An action code outside LEFT, STAY, RIGHT.
    #[error("action code {0} is not LEFT (0), STAY (1) or RIGHT (2)")]
    Action(u8),
    /// An outcome code outside RETURNED, MISSED, TRUNCATED.
    #[error("outcome code {0} is not RETURNED (0), MISSED (1) or TRUNCATED (2)")]
    Outcome(u8),
    /// A label source code outside ROLLOUT, COUNTEREXAMPLE.
    #[error("label source {0} is not ROLLOUT (0) or COUNTEREXAMPLE (1)")]
    Source(u8),
    /// Weights that do not form a Pong policy.
    #[error("policy weights refused: {0}")]
    Weights(#[from] PolicyError),
    /// A state that is not a state of the game.
    #[error(transparent)]
    State(#[from] PongError),
    /// Fields that contradict each other or an unknown code.
    #[error("{0}")]
    Inconsistent(String),
}

/// The core state of a message state.
pub fn state(m: &msg::GameState) -> PongState {
    PongState {
        ball_x: m.ball_x,
        ball_y: m.ball_y,
        ball_vx: m.ball_vx,
        ball_vy: m.ball_vy,
        paddle_x: m.paddle_x,
        opponent_x: m.opponent_x,
        step: m.step,
    }
}

/// The message of a core state.
pub fn game_state(s: &PongState) -> msg::GameState {
    msg::GameState {
        ball_x: s.ball_x,
        ball_y: s.ball_y,
        ball_vx: s.ball_vx,
        ball_vy: s.ball_vy,
        paddle_x: s.paddle_x,
        opponent_x: s.opponent_x,
        step: s.step,
    }
}

/// A state from the network, checked against the game.
pub fn valid_state(m: &msg::GameState, config: &PongConfig) -> Result<PongState, ConversionError> {
    let s = state(m);
    s.validate(config)?;
    Ok(s)
}

/// An action code from the network.
pub fn action(code: u8) -> Result<Action, ConversionError> {
    Action::from_index(usize::from(code)).ok_or(ConversionError::Action(code))
}

/// The code of an action.
pub fn action_code(a: Action) -> u8 {
    a as u8
}

/// The message code of an outcome.
pub fn outcome_code(o: Outcome) -> u8 {
    match o {
        Outcome::Returned => msg::Trajectory::RETURNED,
        Outcome::Missed => msg::Trajectory::MISSED,
        Outcome::Truncated => msg::Trajectory::TRUNCATED,
    }
}

/// The outcome of a message code.
pub fn outcome(code: u8) -> Result<Outcome, ConversionError> {
    match code {
        msg::Trajectory::RETURNED => Ok(Outcome::Returned),
        msg::Trajectory::MISSED => Ok(Outcome::Missed),
        msg::Trajectory::TRUNCATED => Ok(Outcome::Truncated),
        other => Err(ConversionError::Outcome(other)),
    }
}

/// The weights message of a policy.
pub fn weights(policy: &Policy, id: msg::MessageId) -> msg::PolicyWeights {
    let net = &policy.net;
    let mut parameters = Vec::with_capacity(net.parameter_count());
    for layer in net.layers() {
        parameters.extend(layer.weights.iter().copied());
        parameters.extend(layer.bias.iter().copied());
    }
    msg::PolicyWeights {
        id,
        version: policy.version,
        layer_sizes: net.layer_sizes().iter().map(|&s| s as u32).collect(),
        input_offset: net.input_offset().to_vec(),
        input_scale: net.input_scale().to_vec(),
        parameters,
        info_json: serde_json_string(&policy.info),
    }
}

fn serde_json_string(info: &std::collections::BTreeMap<String, serde_json::Value>) -> String {
    serde_json::to_string(info).unwrap_or_else(|_| "{}".into())
}

/// The policy of a weights message, refusing wrong shapes, non-finite numbers and networks that
/// do not map Pong observations to Pong actions.
pub fn policy(m: &msg::PolicyWeights) -> Result<Policy, ConversionError> {
    let sizes: Vec<usize> = m.layer_sizes.iter().map(|&s| s as usize).collect();
    let shape = |text: String| ConversionError::Weights(PolicyError::Shape(text));
    if sizes.len() < 2 || sizes.iter().any(|&s| s == 0 || s > MAX_LAYER_WIDTH) {
        return Err(shape(format!("unusable layer sizes {sizes:?}")));
    }
    let expected: usize = sizes.windows(2).map(|p| p[0] * p[1] + p[1]).sum();
    if m.parameters.len() != expected {
        return Err(shape(format!(
            "layer sizes {sizes:?} need {expected} parameters, the message has {}",
            m.parameters.len()
        )));
    }
    let mut rest = m.parameters.as_slice();
    let mut layers = Vec::with_capacity(sizes.len() - 1);
    for pair in sizes.windows(2) {
        let (inputs, outputs) = (pair[0], pair[1]);
        let (w, tail) = rest.split_at(inputs * outputs);
        let (b, tail) = tail.split_at(outputs);
        rest = tail;
        let weights = Array2::from_shape_vec((outputs, inputs), w.to_vec())
            .map_err(|e| shape(e.to_string()))?;
        layers.push(Dense { weights, bias: Array1::from(b.to_vec()) });
    }
    let net = Mlp::from_parts(layers, m.input_offset.clone(), m.input_scale.clone())?;
    let mut policy = Policy::from_net(net)?;
    policy.version = m.version;
    policy.info = serde_json::from_str(&m.info_json).unwrap_or_default();
    Ok(policy)
}

/// The message of a core trajectory.
pub fn trajectory_msg(t: &Trajectory, outcome: Outcome, id: msg::MessageId) -> msg::Trajectory {
    msg::Trajectory {
        id,
        trajectory_id: t.id,
        has_serve_seed: t.serve_seed.is_some(),
        serve_seed: t.serve_seed.unwrap_or(0),
        policy_version: t.policy_version,
        initial_state: game_state(&t.initial_state),
        actions: t.actions.iter().map(|&a| action_code(a)).collect(),
        outcome: outcome_code(outcome),
    }
}

/// The core trajectory of a message, with its recorded outcome.
pub fn trajectory(m: &msg::Trajectory) -> Result<(Trajectory, Outcome), ConversionError> {
    let actions = m.actions.iter().map(|&a| action(a)).collect::<Result<Vec<_>, _>>()?;
    let t = Trajectory {
        id: m.trajectory_id,
        serve_seed: m.has_serve_seed.then_some(m.serve_seed),
        policy_version: m.policy_version,
        initial_state: state(&m.initial_state),
        actions,
    };
    Ok((t, outcome(m.outcome)?))
}

/// The message of an expert label.
pub fn label_msg(l: &ExpertLabel) -> msg::ExpertLabel {
    let p = &l.provenance;
    msg::ExpertLabel {
        state: game_state(&l.state),
        action: action_code(l.action),
        provenance: msg::Provenance {
            failure_id: p.failure_id,
            step: p.step,
            alternative: action_code(p.alternative),
            depth: p.depth,
            policy_version: p.policy_version,
            source: match p.source {
                LabelSource::Rollout => msg::Provenance::ROLLOUT,
                LabelSource::Counterexample => msg::Provenance::COUNTEREXAMPLE,
            },
        },
    }
}

/// The expert label of a message, checked against the game.
pub fn label(m: &msg::ExpertLabel, config: &PongConfig) -> Result<ExpertLabel, ConversionError> {
    let p = &m.provenance;
    let source = match p.source {
        msg::Provenance::ROLLOUT => LabelSource::Rollout,
        msg::Provenance::COUNTEREXAMPLE => LabelSource::Counterexample,
        other => return Err(ConversionError::Source(other)),
    };
    Ok(ExpertLabel {
        state: valid_state(&m.state, config)?,
        action: action(m.action)?,
        provenance: Provenance {
            failure_id: p.failure_id,
            step: p.step,
            alternative: action(p.alternative)?,
            depth: p.depth,
            policy_version: p.policy_version,
            source,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use fmrl_core::policy::DEFAULT_HIDDEN;
    use fmrl_core::trajectory::record_serve;

    fn id() -> msg::MessageId {
        msg::MessageId { producer: "/test".into(), sequence: 3 }
    }

    #[test]
    fn weights_round_trip_and_bad_weights_are_refused() {
        let mut p = Policy::new_random(&PongConfig::default(), &DEFAULT_HIDDEN, 4).unwrap();
        p.version = 17;
        let m = weights(&p, id());
        assert_eq!(policy(&m).unwrap().net, p.net);
        assert_eq!(policy(&m).unwrap().version, 17);
        let mut short = m.clone();
        short.parameters.pop();
        assert!(policy(&short).unwrap_err().to_string().contains("need"));
        let mut nan = m.clone();
        nan.parameters[10] = f32::NAN;
        assert!(policy(&nan).unwrap_err().to_string().contains("non-finite"));
        let mut wrong = m.clone();
        wrong.layer_sizes = vec![4, 32, 32, 3];
        assert!(policy(&wrong).is_err());
        let mut huge = m;
        huge.layer_sizes = vec![5, u32::MAX, 3];
        assert!(policy(&huge).unwrap_err().to_string().contains("unusable"));
    }

    #[test]
    fn trajectories_and_labels_round_trip_and_bad_codes_are_refused() {
        let config = PongConfig::default();
        let p = Policy::new_random(&config, &DEFAULT_HIDDEN, 4).unwrap();
        let (t, o) = record_serve(&config, &p, 9, 9);
        let m = trajectory_msg(&t, o, id());
        assert_eq!(trajectory(&m).unwrap(), (t.clone(), o));
        let mut bad = m.clone();
        bad.actions[0] = 7;
        assert!(trajectory(&bad).unwrap_err().to_string().contains("action code 7"));
        let mut bad = m;
        bad.outcome = 9;
        assert!(trajectory(&bad).is_err());
        let l = ExpertLabel {
            state: t.initial_state,
            action: Action::Left,
            provenance: Provenance {
                failure_id: 1,
                step: 2,
                alternative: Action::Left,
                depth: 3,
                policy_version: 4,
                source: LabelSource::Counterexample,
            },
        };
        assert_eq!(label(&label_msg(&l), &config).unwrap(), l);
        let mut outside = label_msg(&l);
        outside.state.ball_x = 5.0;
        assert!(label(&outside, &config).is_err());
    }
}
