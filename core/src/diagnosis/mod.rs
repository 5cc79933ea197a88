//! Algorithm 2: counterexample-driven diagnosis of a failed serve.
//!
//! Given a failed trajectory `s_0, a_0, ..., s_T` (a miss at tick `T`) and the current policy,
//! search backward from the failure for actions that avoid it:
//!
//! ```text
//! for i = T-1 down to T-max_depth:                 # where the correction starts
//!   for a in [Left, Stay, Right]:                  # the forced action
//!     s = s_i
//!     for j = i .. T-1:                            # hold a over ticks i..=j
//!       if Z3 says the program may not choose a in box(s): give up this (i, a)
//!       s = step(s, a)
//!       roll out the current policy from s to the end of the serve
//!       if the serve is returned: return labels (s_k, a) for k in i..=j
//! report the failure as unavoidable within max_depth
//! ```
//!
//! This reads the paper's inner loop "for j = i to T ... transit to s_{j+1} by choosing a at
//! s_j" as holding one action over a growing segment: the shortest fix at the latest start is
//! found first, which is the lazy, counterexample-driven order the paper describes, and a
//! Pong miss is fixed by moving one way for long enough. Because the ball's motion does not
//! depend on the paddle, every branch ends at the same tick `T`, and so do the rollouts. The Z3
//! check is [`crate::smt::ProgramChecker::may_choose`]. Every simulated tick, rollout and Z3
//! check is counted.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::dataset::{ExpertLabel, LabelSource, Provenance};
use crate::policy::{ForwardScratch, Policy};
use crate::pong::{advance, Action, Outcome, PongConfig};
use crate::smt::{ProgramChecker, ProgramLogic, SmtError, SymbolicBox};
use crate::trajectory::{rollout, Trajectory, TrajectoryError};

/// Settings of the search.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosisConfig {
    /// How many ticks before the failure a correction may start (`None`: anywhere).
    pub max_depth: Option<usize>,
    /// The symbolic box around each state for the Z3 check.
    pub symbolic: SymbolicBox,
    /// The control program's rules.
    pub logic: ProgramLogic,
}

/// What the search cost.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosisCost {
    /// Simulator ticks: the replay, forced segments and policy rollouts.
    pub sim_steps: u64,
    /// Policy rollouts started.
    pub rollouts: u64,
    /// Z3 satisfiability checks.
    pub smt_checks: u64,
    /// Z3 checks that refused the action.
    pub smt_refusals: u64,
    /// Wall time in seconds.
    pub wall_seconds: f64,
}

impl DiagnosisCost {
    /// Adds `other` into `self`.
    pub fn add(&mut self, other: &DiagnosisCost) {
        self.sim_steps += other.sim_steps;
        self.rollouts += other.rollouts;
        self.smt_checks += other.smt_checks;
        self.smt_refusals += other.smt_refusals;
        self.wall_seconds += other.wall_seconds;
    }
}

/// The found correction.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Correction {
    /// First tick whose action is replaced.
    pub start_step: u32,
    /// Last tick whose action is replaced.
    pub end_step: u32,
    /// The action held over the segment.
    pub action: Action,
    /// Ticks between the start of the segment and the failure (`T - 1 - start_step`).
    pub depth: u32,
}

/// The result of diagnosing one failure.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Diagnosis {
    /// The diagnosed trajectory's id.
    pub failure_id: u64,
    /// Length of the failed trajectory in ticks.
    pub failure_length: u32,
    /// The correction, or `None` if the failure is unavoidable within the search depth.
    pub correction: Option<Correction>,
    /// Expert labels of the corrected segment (empty when unavoidable).
    pub labels: Vec<ExpertLabel>,
    /// What the search cost.
    pub cost: DiagnosisCost,
}

impl Diagnosis {
    /// Whether no correction was found.
    pub fn unavoidable(&self) -> bool {
        self.correction.is_none()
    }
}

/// Why a diagnosis could not run.
#[derive(Debug, thiserror::Error)]
pub enum DiagnosisError {
    /// The input is not a failed trajectory of this game.
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// Z3 failed.
    #[error(transparent)]
    Smt(#[from] SmtError),
}

/// Runs Algorithm 2; holds a Z3 solver, so use one per thread.
pub struct Diagnoser {
    config: PongConfig,
    settings: DiagnosisConfig,
    checker: ProgramChecker,
    scratch: ForwardScratch,
}

impl Diagnoser {
    /// A diagnoser for games with `config`.
    pub fn new(config: PongConfig, settings: DiagnosisConfig) -> Result<Diagnoser, DiagnosisError> {
        let checker =
            ProgramChecker::new(&config, settings.symbolic.clone(), settings.logic.clone())?;
        Ok(Diagnoser { config, settings, checker, scratch: ForwardScratch::default() })
    }

    /// Diagnoses `failure` against the current `policy`; `source` tags the labels.
    pub fn diagnose(
        &mut self,
        policy: &Policy,
        failure: &Trajectory,
        source: LabelSource,
    ) -> Result<Diagnosis, DiagnosisError> {
        let started = Instant::now();
        let checks_before = self.checker.checks();
        let replay = failure.replay_failure(&self.config)?;
        let horizon = failure.actions.len();
        let mut cost = DiagnosisCost { sim_steps: horizon as u64, ..DiagnosisCost::default() };
        let lowest = self.settings.max_depth.map_or(0, |d| horizon.saturating_sub(d));
        let mut found = None;
        'search: for start in (lowest..horizon).rev() {
            for action in Action::ALL {
                let mut state = replay.states[start];
                let mut segment = Vec::new();
                for end in start..horizon {
                    if !self.checker.may_choose(&state, action)? {
                        cost.smt_refusals += 1;
                        break;
                    }
                    segment.push(state);
                    let step = advance(&self.config, &mut state, action);
                    cost.sim_steps += 1;
                    let outcome = match step.outcome {
                        Some(outcome) => outcome,
                        None => {
                            cost.rollouts += 1;
                            let (actions, outcome) =
                                rollout(&self.config, policy, state, &mut self.scratch);
                            cost.sim_steps += actions.len() as u64;
                            outcome
                        }
                    };
                    if outcome == Outcome::Returned {
                        found = Some((start, end, action, segment));
                        break 'search;
                    }
                }
            }
        }
        cost.smt_checks = self.checker.checks() - checks_before;
        let (correction, labels) = match found {
            None => (None, Vec::new()),
            Some((start, end, action, segment)) => {
                let depth = (horizon - 1 - start) as u32;
                let labels = segment
                    .into_iter()
                    .enumerate()
                    .map(|(k, state)| ExpertLabel {
                        state,
                        action,
                        provenance: Provenance {
                            failure_id: failure.id,
                            step: (start + k) as u32,
                            alternative: action,
                            depth,
                            policy_version: policy.version,
                            source,
                        },
                    })
                    .collect();
                let correction =
                    Correction { start_step: start as u32, end_step: end as u32, action, depth };
                (Some(correction), labels)
            }
        };
        cost.wall_seconds = started.elapsed().as_secs_f64();
        Ok(Diagnosis {
            failure_id: failure.id,
            failure_length: horizon as u32,
            correction,
            labels,
            cost,
        })
    }
}

#[cfg(test)]
mod tests;
