//! Recorded serves: an initial state and the actions taken, enough to replay the serve bit for
//! bit, and the trajectory file format diagnosis reads.
//!
//! File format (JSON, one object):
//! `{"format": "fmrl-trajectory", "version": 1, "id": 7, "serve_seed": 123, "policy_version": 4,
//!   "initial_state": {...PongState...}, "actions": "LLSSRR..."}` with one letter per tick
//! (`L`eft, `S`tay, `R`ight). `serve_seed` is optional (absent for states that are not serves,
//! such as counterexamples). `f32` values are written in their shortest round-trip form.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::policy::{ForwardScratch, Policy};
use crate::pong::{advance, serve, Action, Outcome, PongConfig, PongError, PongState};

/// Format name in trajectory files.
pub const TRAJECTORY_FORMAT: &str = "fmrl-trajectory";
/// Trajectory file version this build reads and writes.
pub const TRAJECTORY_VERSION: u32 = 1;

/// A recorded serve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Identifier of the trajectory (unique per producer).
    pub id: u64,
    /// Seed of the serve, when it started from one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub serve_seed: Option<u64>,
    /// Version of the policy that chose the actions.
    pub policy_version: u64,
    /// State before the first action.
    pub initial_state: PongState,
    /// One action per tick.
    #[serde(with = "action_letters")]
    pub actions: Vec<Action>,
}

/// Why a trajectory is not what its user needs.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    /// The initial state is not a game state.
    #[error("the initial state is invalid: {0}")]
    InvalidState(#[from] PongError),
    /// The serve ends before the recorded actions do.
    #[error("the serve ends after {ended_at} ticks but {recorded} actions are recorded: the trajectory does not match the simulator")]
    EndsEarly {
        /// Tick at which the simulation ended.
        ended_at: usize,
        /// Number of recorded actions.
        recorded: usize,
    },
    /// The actions run out before the serve ends.
    #[error("the serve is still in play after all {0} recorded actions: the trajectory does not match the simulator")]
    Unfinished(usize),
    /// The serve ends without a miss.
    #[error("the trajectory does not end in a failure: the serve is {0:?}")]
    NotAFailure(Outcome),
    /// The file is not a trajectory file.
    #[error("not a valid trajectory file: {0}")]
    Format(String),
    /// Reading the file failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

/// A replayed trajectory: `states[t]` is the state before action `t`, `states[T]` the last.
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    /// The visited states, one more than the actions.
    pub states: Vec<PongState>,
    /// How the serve ended.
    pub outcome: Outcome,
}

/// What re-simulating a recorded serve found.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Resimulation {
    /// Ticks of the serve.
    pub ticks: usize,
    /// The outcome of the replay.
    pub outcome: Outcome,
    /// Whether it is the recorded outcome.
    pub outcome_matches: bool,
    /// With a recorded seed: the first tick whose state differs from the serve dealt from the
    /// seed (`None` inside: identical, bit for bit). Without a seed: `None`.
    pub from_seed: Option<Option<usize>>,
}

impl Resimulation {
    /// Whether everything matched.
    pub fn identical(&self) -> bool {
        self.outcome_matches && !matches!(self.from_seed, Some(Some(_)))
    }
}

fn state_bits(s: &PongState) -> [u32; 7] {
    [
        s.ball_x.to_bits(),
        s.ball_y.to_bits(),
        s.ball_vx.to_bits(),
        s.ball_vy.to_bits(),
        s.paddle_x.to_bits(),
        s.opponent_x.to_bits(),
        s.step,
    ]
}

impl Trajectory {
    /// Replays the actions; the serve must end exactly at the last action.
    pub fn replay(&self, config: &PongConfig) -> Result<Replay, TrajectoryError> {
        self.initial_state.validate(config)?;
        let mut state = self.initial_state;
        let mut states = Vec::with_capacity(self.actions.len() + 1);
        states.push(state);
        for (t, &action) in self.actions.iter().enumerate() {
            let result = advance(config, &mut state, action);
            states.push(state);
            if let Some(outcome) = result.outcome {
                if t + 1 != self.actions.len() {
                    return Err(TrajectoryError::EndsEarly {
                        ended_at: t + 1,
                        recorded: self.actions.len(),
                    });
                }
                return Ok(Replay { states, outcome });
            }
        }
        Err(TrajectoryError::Unfinished(self.actions.len()))
    }

    /// Re-simulates the serve and checks it bit for bit: the replay from the recorded initial
    /// state must end with `recorded` outcome, and, if the serve seed was recorded, the serve
    /// dealt from that seed followed by the recorded actions must visit exactly the same states.
    pub fn resimulate(
        &self,
        config: &PongConfig,
        recorded: Outcome,
    ) -> Result<Resimulation, TrajectoryError> {
        let replay = self.replay(config)?;
        let from_seed = self.serve_seed.map(|seed| {
            let mut state = crate::pong::serve(config, seed);
            let mut first_difference = None;
            for (t, expected) in replay.states.iter().enumerate() {
                if state_bits(&state) != state_bits(expected) {
                    first_difference = Some(t);
                    break;
                }
                if let Some(&action) = self.actions.get(t) {
                    advance(config, &mut state, action);
                }
            }
            first_difference
        });
        Ok(Resimulation {
            ticks: self.actions.len(),
            outcome_matches: replay.outcome == recorded,
            outcome: replay.outcome,
            from_seed,
        })
    }

    /// Replays and insists on a miss at the end: the input diagnosis accepts.
    pub fn replay_failure(&self, config: &PongConfig) -> Result<Replay, TrajectoryError> {
        let replay = self.replay(config)?;
        match replay.outcome {
            Outcome::Missed => Ok(replay),
            other => Err(TrajectoryError::NotAFailure(other)),
        }
    }

    /// Writes the trajectory file.
    pub fn save(&self, path: &Path) -> Result<(), TrajectoryError> {
        let file = File {
            format: TRAJECTORY_FORMAT.into(),
            version: TRAJECTORY_VERSION,
            trajectory: self.clone(),
        };
        let text = serde_json::to_string_pretty(&file)
            .map_err(|e| TrajectoryError::Format(e.to_string()))?;
        crate::files::write_atomically(path, text.as_bytes())?;
        Ok(())
    }

    /// Reads a trajectory file.
    pub fn load(path: &Path) -> Result<Trajectory, TrajectoryError> {
        let bytes = std::fs::read(path)?;
        let file: File =
            serde_json::from_slice(&bytes).map_err(|e| TrajectoryError::Format(e.to_string()))?;
        if file.format != TRAJECTORY_FORMAT {
            return Err(TrajectoryError::Format(format!(
                "format is '{}', expected '{TRAJECTORY_FORMAT}'",
                file.format
            )));
        }
        if file.version != TRAJECTORY_VERSION {
            return Err(TrajectoryError::Format(format!(
                "version {} is not supported (this build reads {TRAJECTORY_VERSION})",
                file.version
            )));
        }
        Ok(file.trajectory)
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    format: String,
    version: u32,
    #[serde(flatten)]
    trajectory: Trajectory,
}

/// Plays `policy` greedily from `initial` to the end of the serve; returns the actions, the
/// final outcome and the number of ticks simulated.
pub fn rollout(
    config: &PongConfig,
    policy: &Policy,
    initial: PongState,
    scratch: &mut ForwardScratch,
) -> (Vec<Action>, Outcome) {
    let mut state = initial;
    let mut actions = Vec::new();
    loop {
        let action = policy.act(&state.observation(), scratch);
        actions.push(action);
        if let Some(outcome) = advance(config, &mut state, action).outcome {
            return (actions, outcome);
        }
    }
}

/// Plays the serve of `seed` with `policy` and records it.
pub fn record_serve(
    config: &PongConfig,
    policy: &Policy,
    seed: u64,
    id: u64,
) -> (Trajectory, Outcome) {
    let initial_state = serve(config, seed);
    let (actions, outcome) = rollout(config, policy, initial_state, &mut ForwardScratch::default());
    let trajectory = Trajectory {
        id,
        serve_seed: Some(seed),
        policy_version: policy.version,
        initial_state,
        actions,
    };
    (trajectory, outcome)
}

mod action_letters {
    use serde::{de::Error, Deserialize, Deserializer, Serializer};

    use crate::pong::Action;

    pub fn serialize<S: Serializer>(actions: &[Action], s: S) -> Result<S::Ok, S::Error> {
        let text: String = actions
            .iter()
            .map(|a| match a {
                Action::Left => 'L',
                Action::Stay => 'S',
                Action::Right => 'R',
            })
            .collect();
        s.serialize_str(&text)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Action>, D::Error> {
        let text = String::deserialize(d)?;
        text.chars()
            .enumerate()
            .map(|(i, c)| match c {
                'L' => Ok(Action::Left),
                'S' => Ok(Action::Stay),
                'R' => Ok(Action::Right),
                other => {
                    Err(D::Error::custom(format!("action {i} is '{other}', expected L, S or R")))
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod resimulation_tests {
    use super::*;
    use crate::policy::DEFAULT_HIDDEN;

    #[test]
    fn recorded_serves_resimulate_bit_for_bit_and_tampering_shows() {
        let config = PongConfig::default();
        let policy = Policy::new_random(&config, &DEFAULT_HIDDEN, 2).unwrap();
        let (t, outcome) = record_serve(&config, &policy, 77, 0);
        let r = t.resimulate(&config, outcome).unwrap();
        assert!(r.identical() && r.from_seed == Some(None) && r.ticks == t.actions.len());
        let wrong = if outcome == Outcome::Missed { Outcome::Returned } else { Outcome::Missed };
        assert!(!t.resimulate(&config, wrong).unwrap().identical());
        let mut nudged = t.clone();
        nudged.initial_state.ball_x = f32::from_bits(nudged.initial_state.ball_x.to_bits() + 1);
        // One ulp off: the replay may still end the same way, but not from the same serve.
        if let Ok(r) = nudged.resimulate(&config, outcome) {
            assert_eq!(r.from_seed, Some(Some(0)));
        }
        let unseeded = Trajectory { serve_seed: None, ..t };
        assert_eq!(unseeded.resimulate(&config, outcome).unwrap().from_seed, None);
    }
}
