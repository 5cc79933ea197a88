//! Verification of pointwise robustness (the paper's section 4): for an expert pair `(s*, a*)`,
//! is there a state within `eta` of `s*` (L-infinity, over the chosen dimensions) where the
//! policy does not choose `a*`?
//!
//! Each query goes through, in order: sound bounds ([`bounds`]) that may prove it outright and
//! fix the ReLUs whose sign cannot change; a cheap attack ([`attack`]) on the deployed `f32`
//! network; and Z3 on the (tightened) encoding ([`encode`]) with a time limit, which answers
//! unsat (robust), sat (a witness) or unknown. "Robust" comes only from the bounds or from Z3.
//! Every witness is re-evaluated in `f32` and re-simulated: a witness where the `f32` policy
//! still chooses `a*` is a float artifact; otherwise the policy is rolled out from the perturbed
//! state, and the counterexample is genuine if the serve is missed, benign if it is returned.
//!
//! The box is closed (`|x - x*| <= eta`) and clipped to the game's state domain, so every
//! witness is a state the simulator accepts.

pub mod attack;
pub mod bounds;
pub mod encode;
pub mod repair;

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::dataset::{Dataset, ExpertLabel};
use crate::policy::{ForwardScratch, Policy};
use crate::pong::{Action, Outcome, PongConfig, PongState, OBS_DIM};
use crate::smt::SmtError;
use crate::trajectory::rollout;
use attack::{attack, AttackConfig};
use bounds::{BoundNet, SOUNDNESS_MARGIN};
use encode::{EncodedNet, SmtAnswer, SmtQuery};

/// Lead (in logits) asked of a second Z3 witness when the first one is a float artifact.
pub const WITNESS_MARGIN: f32 = 1e-4;

/// Settings of the verifier.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VerifyConfig {
    /// Radius of the box (field units).
    pub eta: f32,
    /// Observation dimensions the box perturbs (default: ball x and y, as in the paper's figures).
    pub dims: Vec<usize>,
    /// Z3 time limit per query, milliseconds.
    pub timeout_ms: u32,
    /// Use bounds to prove and to tighten the encoding.
    pub use_bounds: bool,
    /// Run the attack before Z3.
    pub use_attack: bool,
    /// Attack effort.
    pub attack: AttackConfig,
    /// Worker threads.
    pub threads: usize,
}

impl Default for VerifyConfig {
    fn default() -> Self {
        VerifyConfig {
            eta: 0.01,
            dims: vec![0, 1],
            timeout_ms: 20_000,
            use_bounds: true,
            use_attack: true,
            attack: AttackConfig::default(),
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }
}

/// Why verification could not run.
#[derive(Debug, thiserror::Error)]
pub enum VerifyError {
    /// A setting is out of range.
    #[error("invalid verification setting: {0}")]
    Config(String),
    /// Z3 failed.
    #[error(transparent)]
    Smt(#[from] SmtError),
}

impl VerifyConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), VerifyError> {
        if !(self.eta.is_finite() && self.eta > 0.0) {
            return Err(VerifyError::Config(format!(
                "eta must be a finite number > 0, got {}",
                self.eta
            )));
        }
        if self.dims.is_empty() || self.dims.iter().any(|&d| d >= OBS_DIM) {
            return Err(VerifyError::Config(format!(
                "box dimensions {:?} must be a non-empty subset of 0..{OBS_DIM}",
                self.dims
            )));
        }
        if self.timeout_ms == 0 {
            return Err(VerifyError::Config("timeout must be at least 1 ms".into()));
        }
        Ok(())
    }
}

/// How a robust verdict was proved.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ProofMethod {
    /// The CROWN bounds alone.
    Bounds,
    /// Z3 answered unsat.
    Smt,
}

/// Who found a counterexample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Finder {
    /// The random/gradient attack (on the `f32` network).
    Attack,
    /// A Z3 model.
    Smt,
}

/// What a counterexample means for the game.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum CounterexampleClass {
    /// The policy misses the serve from the perturbed state.
    Genuine,
    /// The action differs but the serve is still returned.
    Benign,
    /// Only the exact-real network changes action; the deployed `f32` policy does not.
    FloatArtifact,
}

/// The verdict of one query.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Verdict {
    /// No state in the box changes the action (a proof).
    Robust {
        /// How it was proved.
        method: ProofMethod,
    },
    /// A state in the box where the action changes.
    Counterexample {
        /// The perturbed state.
        state: PongState,
        /// The deployed policy's action there (`a*` itself for a float artifact).
        action: Action,
        /// Who found it.
        found_by: Finder,
        /// Its meaning for the game.
        class: CounterexampleClass,
    },
    /// Z3 gave up within the time limit.
    Unknown {
        /// Z3's reason.
        reason: String,
    },
}

/// One query and its answer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QueryResult {
    /// Index of the pair in D.
    pub index: usize,
    /// The expert state `s*`.
    pub state: PongState,
    /// The expert action `a*`.
    pub action: Action,
    /// The answer.
    pub verdict: Verdict,
    /// Unstable ReLUs after bounds (all of them without bounds).
    pub unstable_relus: usize,
    /// Wall time of the query, seconds.
    pub seconds: f64,
}

/// The input box of a query: the chosen dimensions within `eta` of the state, clipped to the
/// game's state domain; the others fixed.
pub fn query_box(
    config: &PongConfig,
    state: &PongState,
    eta: f32,
    dims: &[usize],
) -> ([f32; OBS_DIM], [f32; OBS_DIM]) {
    let obs = state.observation();
    let (paddle_lo, paddle_hi) = config.paddle_range();
    let tiny = f32::EPSILON;
    let domain = [
        (0.0, config.width),
        (tiny, config.height),
        (-config.ball_speed_x_max, config.ball_speed_x_max),
        (-config.ball_speed_y_max, -tiny),
        (paddle_lo, paddle_hi),
    ];
    let (mut lo, mut hi) = (obs, obs);
    for &d in dims {
        lo[d] = (obs[d] - eta).max(domain[d].0).min(obs[d]);
        hi[d] = (obs[d] + eta).min(domain[d].1).max(obs[d]);
    }
    (lo, hi)
}

/// Answers queries for one policy; holds Z3 state, so use one per thread.
pub struct Verifier<'a> {
    pong: PongConfig,
    policy: &'a Policy,
    config: VerifyConfig,
    bounds_net: BoundNet,
    encoded: EncodedNet,
    scratch: ForwardScratch,
}

impl<'a> Verifier<'a> {
    /// A verifier of `policy` for games with `pong`.
    pub fn new(
        pong: PongConfig,
        policy: &'a Policy,
        config: VerifyConfig,
    ) -> Result<Verifier<'a>, VerifyError> {
        config.validate()?;
        Ok(Verifier {
            bounds_net: BoundNet::new(&policy.net),
            encoded: EncodedNet::new(&policy.net)?,
            pong,
            policy,
            config,
            scratch: ForwardScratch::default(),
        })
    }

    /// Verifies one pair `(state, action)`; `index` names it in the result.
    pub fn verify(
        &mut self,
        index: usize,
        state: &PongState,
        action: Action,
    ) -> Result<QueryResult, VerifyError> {
        let started = Instant::now();
        let (lo, hi) = query_box(&self.pong, state, self.config.eta, &self.config.dims);
        let a_star = action.index();
        let total_relus = self.policy.net.hidden_units();
        let mut unstable = total_relus;
        let mut layer_bounds = None;
        let mut verdict = None;
        if self.config.use_bounds {
            let (l64, h64) = (lo.map(f64::from), hi.map(f64::from));
            let b = self.bounds_net.layer_bounds(&l64, &h64);
            unstable = b.unstable();
            let proved = (0..self.policy.net.output_dim()).filter(|&a| a != a_star).all(|a| {
                self.bounds_net.logit_gap_upper(a, a_star, &b, &l64, &h64) < -SOUNDNESS_MARGIN
            });
            if proved {
                verdict = Some(Verdict::Robust { method: ProofMethod::Bounds });
            }
            layer_bounds = Some(b);
        }
        if verdict.is_none() && self.config.use_attack {
            let seed = crate::seeds::mix(index as u64 ^ u64::from(state.ball_x.to_bits()));
            if let Some(x) = attack(&self.policy.net, &lo, &hi, a_star, &self.config.attack, seed) {
                verdict = Some(self.counterexample(state, &x, action, Finder::Attack));
            }
        }
        if verdict.is_none() {
            let mut query = SmtQuery {
                lo: &lo,
                hi: &hi,
                action: a_star,
                bounds: layer_bounds.as_ref(),
                timeout_ms: self.config.timeout_ms,
                margin: 0.0,
            };
            verdict = Some(match self.encoded.check(&query)? {
                SmtAnswer::Unsat => Verdict::Robust { method: ProofMethod::Smt },
                SmtAnswer::Unknown(reason) => Verdict::Unknown { reason },
                SmtAnswer::Sat(w) => {
                    let found = self.smt_counterexample(state, &w, &lo, &hi, action);
                    if matches!(
                        found,
                        Verdict::Counterexample { class: CounterexampleClass::FloatArtifact, .. }
                    ) {
                        // Z3 likes witnesses on ties, where f32 rounding decides; ask for one
                        // with a lead before calling the query a float artifact.
                        query.margin = WITNESS_MARGIN;
                        match self.encoded.check(&query)? {
                            SmtAnswer::Sat(w) => {
                                self.smt_counterexample(state, &w, &lo, &hi, action)
                            }
                            _ => found,
                        }
                    } else {
                        found
                    }
                }
            });
        }
        let verdict = verdict.unwrap_or(Verdict::Unknown { reason: "no method ran".into() });
        Ok(QueryResult {
            index,
            state: *state,
            action,
            verdict,
            unstable_relus: unstable,
            seconds: started.elapsed().as_secs_f64(),
        })
    }

    fn smt_counterexample(
        &mut self,
        state: &PongState,
        w: &[f64],
        lo: &[f32],
        hi: &[f32],
        expert: Action,
    ) -> Verdict {
        // Nearest f32 of each coordinate, kept inside the (f32) box.
        let x: Vec<f32> =
            w.iter().enumerate().map(|(d, &v)| (v as f32).clamp(lo[d], hi[d])).collect();
        self.counterexample(state, &x, expert, Finder::Smt)
    }

    /// Classifies the witness observation `x` near `state`.
    fn counterexample(
        &mut self,
        state: &PongState,
        x: &[f32],
        expert: Action,
        found_by: Finder,
    ) -> Verdict {
        let perturbed = with_observation(state, x);
        let acted = self.policy.act(&perturbed.observation(), &mut self.scratch);
        let class = if acted == expert {
            CounterexampleClass::FloatArtifact
        } else {
            // The witness's first tick uses the policy's changed action, then the policy plays on.
            let (_, outcome) = rollout(&self.pong, self.policy, perturbed, &mut self.scratch);
            if outcome == Outcome::Missed {
                CounterexampleClass::Genuine
            } else {
                CounterexampleClass::Benign
            }
        };
        Verdict::Counterexample { state: perturbed, action: acted, found_by, class }
    }
}

/// `state` with its observation components replaced by `x` (the opponent and step stay).
pub fn with_observation(state: &PongState, x: &[f32]) -> PongState {
    PongState { ball_x: x[0], ball_y: x[1], ball_vx: x[2], ball_vy: x[3], paddle_x: x[4], ..*state }
}

/// Verifies every label of D on `config.threads` threads; results are in D's order.
pub fn verify_dataset(
    pong: &PongConfig,
    policy: &Policy,
    dataset: &Dataset,
    config: &VerifyConfig,
    on_result: &(dyn Fn(&QueryResult) + Sync),
) -> Result<Vec<QueryResult>, VerifyError> {
    verify_share(pong, policy, dataset.labels(), Share::ALL, config, on_result)
}

/// A verifier's part of a round: worker `worker` of `workers` answers the queries whose index
/// `i` has `i % workers == worker`, so N verifiers cover D exactly once between them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Share {
    /// This worker, from 0.
    pub worker: usize,
    /// Workers in all (at least 1).
    pub workers: usize,
}

impl Share {
    /// The whole of D.
    pub const ALL: Share = Share { worker: 0, workers: 1 };

    /// Whether query `index` belongs to this share.
    pub fn contains(&self, index: usize) -> bool {
        index % self.workers.max(1) == self.worker
    }
}

/// Verifies the pairs of `labels` in `share` on `config.threads` threads; results carry their
/// index in `labels` and come in that order.
pub fn verify_share(
    pong: &PongConfig,
    policy: &Policy,
    labels: &[ExpertLabel],
    share: Share,
    config: &VerifyConfig,
    on_result: &(dyn Fn(&QueryResult) + Sync),
) -> Result<Vec<QueryResult>, VerifyError> {
    config.validate()?;
    if share.workers == 0 || share.worker >= share.workers {
        return Err(VerifyError::Config(format!(
            "worker {} of {} does not exist: the worker index must be below the worker count",
            share.worker, share.workers
        )));
    }
    let labels: Vec<(usize, &ExpertLabel)> =
        labels.iter().enumerate().filter(|(i, _)| share.contains(*i)).collect();
    let threads = config.threads.clamp(1, labels.len().max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| -> Result<Vec<QueryResult>, VerifyError> {
                    let mut verifier = Verifier::new(pong.clone(), policy, config.clone())?;
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some((index, label)) = labels.get(i) else { break };
                        let result = verifier.verify(*index, &label.state, label.action)?;
                        on_result(&result);
                        mine.push(result);
                    }
                    Ok(mine)
                })
            })
            .collect();
        let mut all = Vec::with_capacity(labels.len());
        for worker in workers {
            match worker.join() {
                Ok(result) => all.extend(result?),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
        Ok::<_, VerifyError>(all)
    })?;
    let mut results = results;
    results.sort_by_key(|r| r.index);
    Ok(results)
}

/// Counts of a verification run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct VerifySummary {
    /// Queries answered.
    pub queries: usize,
    /// Proved robust by the bounds.
    pub robust_by_bounds: usize,
    /// Proved robust by Z3.
    pub robust_by_smt: usize,
    /// Genuine counterexamples.
    pub genuine: usize,
    /// Benign counterexamples.
    pub benign: usize,
    /// Float artifacts.
    pub float_artifacts: usize,
    /// Counterexamples found by the attack.
    pub found_by_attack: usize,
    /// Counterexamples found by Z3.
    pub found_by_smt: usize,
    /// Z3 gave up.
    pub unknown: usize,
    /// Sum of query times, seconds.
    pub query_seconds: f64,
}

impl VerifySummary {
    /// Tallies results.
    pub fn of(results: &[QueryResult]) -> VerifySummary {
        let mut s = VerifySummary { queries: results.len(), ..VerifySummary::default() };
        for r in results {
            s.query_seconds += r.seconds;
            match &r.verdict {
                Verdict::Robust { method: ProofMethod::Bounds } => s.robust_by_bounds += 1,
                Verdict::Robust { method: ProofMethod::Smt } => s.robust_by_smt += 1,
                Verdict::Unknown { .. } => s.unknown += 1,
                Verdict::Counterexample { found_by, class, .. } => {
                    match class {
                        CounterexampleClass::Genuine => s.genuine += 1,
                        CounterexampleClass::Benign => s.benign += 1,
                        CounterexampleClass::FloatArtifact => s.float_artifacts += 1,
                    }
                    match found_by {
                        Finder::Attack => s.found_by_attack += 1,
                        Finder::Smt => s.found_by_smt += 1,
                    }
                }
            }
        }
        s
    }
}

#[cfg(test)]
mod tests;
