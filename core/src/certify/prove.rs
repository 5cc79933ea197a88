//! Deciding one box: the proof attempt over the ball's tube and the paddle's spans, and the
//! concrete replay of single serves.

use crate::controllers::Oracle;
use crate::policy::{ForwardScratch, Policy};
use crate::pong::{Outcome, Pong, PongConfig, OBS_DIM};

use super::ball::Tube;
use super::bound::{NetBound, Scratch};
use super::paddle::{lands_on, moved, normalise, Span};
use super::{oracle, serve_state, ActionSet, ServeBox};

/// What is being certified: a network policy or the analytic oracle.
#[derive(Clone, Debug)]
pub enum Subject {
    /// A neural policy, acting greedily through fmrl's forward pass.
    Policy {
        /// The policy.
        policy: Box<Policy>,
        /// Its bound, prepared once.
        bound: Box<NetBound>,
    },
    /// The `oracle` controller.
    Oracle,
}

impl Subject {
    /// A network policy.
    pub fn policy(policy: Policy) -> Subject {
        let bound = Box::new(NetBound::new(&policy.net));
        Subject::Policy { policy: Box::new(policy), bound }
    }

    /// Plays the serve with coordinates `serve` to its end with the controller's own
    /// computation (the policy's forward pass, or the oracle's prediction).
    pub fn replay(&self, config: &PongConfig, serve: &[f32; 4]) -> Outcome {
        let mut pong = match Pong::new(config.clone()) {
            Ok(pong) => pong,
            Err(_) => return Outcome::Truncated,
        };
        if pong.reset_to(serve_state(config, serve)).is_err() {
            return Outcome::Truncated;
        }
        let oracle = Oracle::new(config.clone());
        let mut scratch = ForwardScratch::default();
        loop {
            let state = *pong.state();
            let action = match self {
                Subject::Policy { policy, .. } => policy.act(&state.observation(), &mut scratch),
                Subject::Oracle => oracle.act(&state),
            };
            if let Some(outcome) = pong.step(action).outcome {
                return outcome;
            }
        }
    }

    /// The actions the controller may choose on tick `tick` of `tube` with the paddle in
    /// `span`.
    fn actions(
        &self,
        config: &PongConfig,
        tube: &Tube,
        tick: usize,
        span: Span,
        scratch: &mut Scratch,
    ) -> ActionSet {
        match self {
            Subject::Policy { bound, .. } => {
                let mut possible = ActionSet::EMPTY;
                for piece in &tube.pieces[tick] {
                    let lo: [f32; OBS_DIM] =
                        [piece.x[0], tube.y[tick][0], piece.vx[0], tube.vy[0], span[0]];
                    let hi: [f32; OBS_DIM] =
                        [piece.x[1], tube.y[tick][1], piece.vx[1], tube.vy[1], span[1]];
                    possible = possible.union(bound.actions(&lo, &hi, scratch));
                    if possible == ActionSet::ALL {
                        break;
                    }
                }
                possible
            }
            Subject::Oracle => oracle::actions(config, span, tube.landing_x()),
        }
    }
}

/// Limits of one proof attempt.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProofLimits {
    /// Most paddle spans tracked at once; more and the attempt gives up (the box is split).
    pub max_spans: usize,
}

impl Default for ProofLimits {
    fn default() -> Self {
        ProofLimits { max_spans: 24 }
    }
}

/// A successful proof: per tick, the union of the actions the controller may choose.
#[derive(Clone, Debug, PartialEq)]
pub struct Proof {
    /// The landing tick of every serve of the box.
    pub landing_tick: usize,
    /// `actions[k]`: every action possible on tick `k`, `0..landing_tick`.
    pub actions: Vec<ActionSet>,
    /// The most paddle spans on any tick.
    pub widest: usize,
}

/// Why a proof attempt failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refusal {
    /// The box spans more than one landing tick (or a serve would be truncated).
    NoBand,
    /// The paddle's reachable set grew past [`ProofLimits::max_spans`] on this tick.
    TooManySpans(usize),
    /// Some reachable paddle position may miss some ball position on landing.
    Landing,
}

/// Reusable buffers of [`attempt`].
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    bound: Scratch,
    spans: Vec<Span>,
    next: Vec<Span>,
}

/// Tries to prove that every serve of `serves` is returned. Also counts the bound passes.
pub fn attempt(
    config: &PongConfig,
    subject: &Subject,
    serves: &ServeBox,
    limits: ProofLimits,
    work: &mut Workspace,
    bound_passes: &mut u64,
) -> Result<Proof, Refusal> {
    let tube = Tube::new(config, serves).ok_or(Refusal::NoBand)?;
    let Workspace { bound, spans, next } = work;
    spans.clear();
    spans.push([serves.lo[3], serves.hi[3]]);
    let mut actions = Vec::with_capacity(tube.landing_tick);
    let mut widest = 1;
    for tick in 0..tube.landing_tick {
        let mut union = ActionSet::EMPTY;
        next.clear();
        for &span in spans.iter() {
            let possible = subject.actions(config, &tube, tick, span, bound);
            *bound_passes += tube.pieces[tick].len() as u64;
            union = union.union(possible);
            for a in possible.iter() {
                next.push(moved(config, span, a));
            }
        }
        normalise(next);
        if next.len() > limits.max_spans {
            return Err(Refusal::TooManySpans(tick));
        }
        widest = widest.max(next.len());
        std::mem::swap(spans, next);
        actions.push(union);
    }
    let landing = &tube.pieces[tube.landing_tick];
    for piece in landing {
        for &span in spans.iter() {
            if !lands_on(config, piece.x, span) {
                return Err(Refusal::Landing);
            }
        }
    }
    Ok(Proof { landing_tick: tube.landing_tick, actions, widest })
}

/// The serves a failed box is searched for a miss at: its centre and its corners.
pub fn probes(serves: &ServeBox) -> Vec<[f32; 4]> {
    let mut out = vec![serves.centre()];
    for corner in 0..16u32 {
        out.push(std::array::from_fn(|d| {
            if corner & (1 << d) != 0 {
                serves.hi[d]
            } else {
                serves.lo[d]
            }
        }));
    }
    out
}

/// A serve of `serves` that `subject` misses, among the [`probes`].
pub fn find_miss(config: &PongConfig, subject: &Subject, serves: &ServeBox) -> Option<[f32; 4]> {
    probes(serves).into_iter().find(|s| subject.replay(config, s) == Outcome::Missed)
}

/// The dimension to cut a box along: the one whose width moves the network's inputs most,
/// measured in paddle widths (`x0` and `p0` directly, `vx` by the landing tick, `vy` by the
/// larger of its own input scale and its effect on `y` over the serve).
pub fn split_dimension(config: &PongConfig, serves: &ServeBox, landing_tick: usize) -> usize {
    let ticks = landing_tick.max(1) as f64;
    let vy_half = f64::from(config.ball_speed_y_max - config.ball_speed_y_min).max(1e-9) / 2.0;
    let w = f64::from(config.width);
    let weights = [
        1.0,
        ticks.max(w / f64::from(config.ball_speed_x_max) / 2.0),
        ticks.max(w / vy_half / 2.0),
        1.0,
    ];
    let mut best = 0;
    let mut best_score = -1.0;
    for d in 0..4 {
        let width = f64::from(serves.hi[d]) - f64::from(serves.lo[d]);
        let score = width * weights[d];
        // A dimension that cannot be cut any more scores nothing.
        if score > best_score && serves.split(d).is_some() {
            best = d;
            best_score = score;
        }
    }
    best
}
