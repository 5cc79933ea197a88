//! Deciding one box: the proof attempt over the ball's tube and the paddle's spans, and the
//! concrete replay of single serves.

use crate::controllers::Oracle;
use crate::policy::{BatchScratch, ForwardScratch, Policy};
use crate::pong::{advance, Action, Outcome, Pong, PongConfig, PongState, OBS_DIM};

use super::ball::Tube;
use super::bound::{NetBound, Scratch};
use super::paddle::{lands_on, moved, normalise, Span};
use super::symbolic::SymbolicNet;
use super::{oracle, serve_state, ActionSet, ServeBox};

/// What is being certified: a network policy or the analytic oracle.
#[derive(Clone, Debug)]
pub enum Subject {
    /// A neural policy, acting greedily through fmrl's forward pass.
    Policy {
        /// The policy.
        policy: Box<Policy>,
        /// Its interval bound, prepared once.
        bound: Box<NetBound>,
        /// Its symbolic bound, prepared once.
        symbolic: Box<SymbolicNet>,
    },
    /// The `oracle` controller.
    Oracle,
}

impl Subject {
    /// A network policy.
    pub fn policy(policy: Policy) -> Subject {
        let bound = Box::new(NetBound::new(&policy.net));
        let symbolic = Box::new(SymbolicNet::new(&policy.net));
        Subject::Policy { policy: Box::new(policy), bound, symbolic }
    }

    /// Plays the serve with coordinates `serve` to its end with the controller's own
    /// computation (the policy's forward pass, or the oracle's prediction).
    pub fn replay(&self, config: &PongConfig, serve: &[f32; 4]) -> Outcome {
        self.play(config, serve).map_or(Outcome::Truncated, |(outcome, _)| outcome)
    }

    /// How far the serve's ball lands beyond the paddle's reach: positive where the serve is
    /// missed, at most zero where it is returned (minus infinity where the paddle returns it
    /// from the end of its range, or the serve does not end in a landing). Played like
    /// [`Self::replay`].
    pub fn miss_distance(&self, config: &PongConfig, serve: &[f32; 4]) -> f32 {
        let mut out = Vec::with_capacity(1);
        self.miss_distances(config, &[*serve], &mut ReplayScratch::default(), &mut out);
        out[0]
    }

    /// [`Self::miss_distance`] of each of `serves`, into `out`. The games are played in
    /// lockstep, so that a policy's actions come from its batched kernel, which chooses as its
    /// one-at-a-time forward pass does ([`Policy::act_rows`]).
    pub fn miss_distances(
        &self,
        config: &PongConfig,
        serves: &[[f32; 4]],
        scratch: &mut ReplayScratch,
        out: &mut Vec<f32>,
    ) {
        out.clear();
        out.resize(serves.len(), f32::NEG_INFINITY);
        if config.validate().is_err() {
            return;
        }
        let ReplayScratch { states, live, observations, logits, actions, batch } = scratch;
        states.clear();
        states.extend(serves.iter().map(|s| serve_state(config, s)));
        live.clear();
        live.extend((0..serves.len()).filter(|&i| states[i].validate(config).is_ok()));
        let oracle = Oracle::new(config.clone());
        let half = config.catch_half_width();
        while !live.is_empty() {
            match self {
                Subject::Policy { policy, .. } => {
                    observations.clear();
                    observations.extend(live.iter().map(|&i| states[i].observation()));
                    policy.act_rows(observations, batch, logits, actions);
                }
                Subject::Oracle => {
                    actions.clear();
                    actions.extend(live.iter().map(|&i| oracle.act(&states[i])));
                }
            }
            let mut kept = 0;
            for j in 0..live.len() {
                let i = live[j];
                let state = &mut states[i];
                match advance(config, state, actions[j]).outcome {
                    None => {
                        live[kept] = i;
                        kept += 1;
                    }
                    Some(outcome) => {
                        let gap = (state.ball_x - state.paddle_x).abs();
                        out[i] = match outcome {
                            Outcome::Missed => gap - half,
                            Outcome::Returned if gap <= half => gap - half,
                            _ => f32::NEG_INFINITY,
                        };
                    }
                }
            }
            live.truncate(kept);
        }
    }

    /// The outcome of a serve and `ball x - paddle x` at its end.
    fn play(&self, config: &PongConfig, serve: &[f32; 4]) -> Option<(Outcome, f32)> {
        let mut pong = Pong::new(config.clone()).ok()?;
        pong.reset_to(serve_state(config, serve)).ok()?;
        let oracle = Oracle::new(config.clone());
        let mut scratch = ForwardScratch::default();
        loop {
            let state = *pong.state();
            let action = match self {
                Subject::Policy { policy, .. } => policy.act(&state.observation(), &mut scratch),
                Subject::Oracle => oracle.act(&state),
            };
            if let Some(outcome) = pong.step(action).outcome {
                let end = pong.state();
                return Some((outcome, end.ball_x - end.paddle_x));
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

/// Reusable buffers of [`Subject::miss_distances`].
#[derive(Clone, Debug, Default)]
pub struct ReplayScratch {
    states: Vec<PongState>,
    live: Vec<usize>,
    observations: Vec<[f32; OBS_DIM]>,
    logits: Vec<f32>,
    actions: Vec<Action>,
    batch: BatchScratch,
}

/// Limits of one proof attempt.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProofLimits {
    /// Most paddle spans tracked at once; more and the attempt gives up (the box is split).
    pub max_spans: usize,
    /// A span on which several actions are possible is halved down to this width.
    pub paddle_resolution: f32,
}

impl ProofLimits {
    /// The defaults for a game.
    pub fn for_game(config: &PongConfig) -> ProofLimits {
        ProofLimits { max_spans: 24, paddle_resolution: config.paddle_speed / 8.0 }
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
    /// For a relational proof, the landing map `(sign, shift)` its relative spans refer to.
    pub anchor: Option<[f32; 2]>,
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
    pending: Vec<Span>,
    /// The relational attempt's buffers.
    pub(super) relational: super::relational::RelWorkspace,
}

/// The two halves of a span at its `f32` midpoint (sharing it), if it holds more than two
/// values. The checker halves spans by the same rule.
pub fn halve(span: Span) -> Option<(Span, Span)> {
    let m = span[0] + (span[1] - span[0]) * 0.5;
    (span[0] < m && m < span[1]).then_some(([span[0], m], [m, span[1]]))
}

/// A failed attempt: why, and the ticks from the serve on which the controller's action was
/// one and the same for the whole box (a sub-box replays them instead of bounding them again).
#[derive(Clone, Debug, PartialEq)]
pub struct Failure {
    /// Why.
    pub refusal: Refusal,
    /// How far from a proof, for choosing where to cut: the largest miss distance beyond the
    /// paddle's half width on landing, or above 1 when the spans grew too many (the earlier,
    /// the larger).
    pub badness: f64,
    /// The action of each tick of the decided prefix.
    pub prefix: Vec<Action>,
}

/// Tries to prove that every serve of `serves` is returned. `prefix` holds actions already
/// proved to be the only ones possible on the first ticks for a box enclosing this one; they
/// are replayed, not bounded again. Counts the bound passes.
pub fn attempt(
    config: &PongConfig,
    subject: &Subject,
    serves: &ServeBox,
    prefix: &[Action],
    limits: ProofLimits,
    work: &mut Workspace,
    bound_passes: &mut u64,
) -> Result<Proof, Failure> {
    let fail = |refusal, badness, prefix: Vec<Action>| Failure { refusal, badness, prefix };
    let tube = Tube::new(config, serves)
        .ok_or_else(|| fail(Refusal::NoBand, f64::INFINITY, Vec::new()))?;
    let Workspace { bound, spans, next, pending, .. } = work;
    let mut decided: Vec<Action> = prefix.iter().copied().take(tube.landing_tick).collect();
    let mut single = [serves.lo[3], serves.hi[3]];
    let mut actions = Vec::with_capacity(tube.landing_tick);
    for &a in &decided {
        single = moved(config, single, a);
        actions.push(ActionSet::EMPTY.with(a));
    }
    spans.clear();
    spans.push(single);
    let mut widest = 1;
    let mut deciding = true;
    for tick in decided.len()..tube.landing_tick {
        let mut union = ActionSet::EMPTY;
        let mut evaluations = 0;
        next.clear();
        for &span in spans.iter() {
            // A span on which several actions are possible is halved until each part is
            // decided or narrower than the resolution: parts on either side of the policy's
            // switching point move toward each other, so the reachable set can contract.
            pending.clear();
            pending.push(span);
            while let Some(part) = pending.pop() {
                let possible = subject.actions(config, &tube, tick, part, bound);
                *bound_passes += tube.pieces[tick].len() as u64;
                evaluations += 1;
                if evaluations > limits.max_spans * 16 {
                    let late = tick as f64 / tube.landing_tick as f64;
                    return Err(fail(Refusal::TooManySpans(tick), 2.0 - late, decided));
                }
                if possible.len() > 1 && part[1] - part[0] > limits.paddle_resolution {
                    if let Some((a, b)) = halve(part) {
                        pending.push(b);
                        pending.push(a);
                        continue;
                    }
                }
                union = union.union(possible);
                for a in possible.iter() {
                    next.push(moved(config, part, a));
                }
            }
        }
        // Only a tick decided in one evaluation of one span: a sub-box's span then lies in
        // that span, and the checker, bounding it afresh, reaches the same single action.
        if deciding && spans.len() == 1 && union.len() == 1 && evaluations == 1 {
            decided.extend(union.iter());
        } else {
            deciding = false;
        }
        normalise(next);
        if next.len() > limits.max_spans {
            let late = tick as f64 / tube.landing_tick as f64;
            return Err(fail(Refusal::TooManySpans(tick), 2.0 - late, decided));
        }
        widest = widest.max(next.len());
        std::mem::swap(spans, next);
        actions.push(union);
    }
    let landing = &tube.pieces[tube.landing_tick];
    let mut excess: f64 = 0.0;
    let mut missed = false;
    for piece in landing {
        for &span in spans.iter() {
            if !lands_on(config, piece.x, span) {
                missed = true;
                let far = f64::from(piece.x[1] - span[0]).max(f64::from(span[1] - piece.x[0]));
                excess = excess.max(far - f64::from(config.catch_half_width()));
            }
        }
    }
    if missed {
        return Err(fail(Refusal::Landing, excess.clamp(0.0, 1.0), decided));
    }
    Ok(Proof { landing_tick: tube.landing_tick, actions, widest, anchor: None })
}

/// Serves drawn at random from a failed box, besides its centre and corners, when it is
/// searched for a miss: a policy's misses fill regions whose corners are rarely among them.
pub const RANDOM_PROBES: usize = 40;

/// The serves a failed box is searched for a miss at: its centre, its corners, and
/// [`RANDOM_PROBES`] serves drawn uniformly from it by a generator seeded with the box's
/// corners, so that a run is reproducible.
pub fn probes(serves: &ServeBox) -> Vec<[f32; 4]> {
    use rand::{Rng, SeedableRng};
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
    let seed = serves.lo.iter().chain(&serves.hi).fold(0u64, |h, v| {
        (h ^ u64::from(v.to_bits())).wrapping_mul(0x0100_0000_01b3).rotate_left(17)
    });
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..RANDOM_PROBES {
        out.push(std::array::from_fn(|d| {
            let (lo, hi) = (serves.lo[d], serves.hi[d]);
            if lo < hi {
                rng.random_range(lo..=hi)
            } else {
                lo
            }
        }));
    }
    out
}

/// Replays of the local search for a miss that follows the [`probes`] of a box.
pub const SEARCH_REPLAYS: u64 = 24;

/// A serve of `serves` that `subject` misses: among the [`probes`], else found by a local
/// search from the probe whose ball lands furthest beyond the paddle's reach (a pattern
/// search on [`Subject::miss_distance`] within the box, at most [`SEARCH_REPLAYS`] replays).
/// A policy's misses fill thin regions, short of reach by a little on their edges, that the
/// probes alone rarely hit. Deterministic; counts the serves replayed in `replays`.
pub fn find_miss(
    config: &PongConfig,
    subject: &Subject,
    serves: &ServeBox,
    replays: &mut u64,
) -> Option<[f32; 4]> {
    let mut scratch = ReplayScratch::default();
    let mut distances = Vec::new();
    let probes = probes(serves);
    subject.miss_distances(config, &probes, &mut scratch, &mut distances);
    *replays += probes.len() as u64;
    let mut best = (f32::NEG_INFINITY, serves.centre());
    for (&serve, &distance) in probes.iter().zip(&distances) {
        if distance > 0.0 {
            return Some(serve);
        }
        if distance > best.0 {
            best = (distance, serve);
        }
    }
    if best.0 == f32::NEG_INFINITY {
        return None;
    }
    let (mut distance, mut at) = best;
    let mut step: [f32; 4] = std::array::from_fn(|d| (serves.hi[d] - serves.lo[d]) / 8.0);
    let mut left = SEARCH_REPLAYS;
    while left > 0 && step.iter().any(|&s| s > 0.0) {
        let mut moved = false;
        'sweep: for d in 0..4 {
            for sign in [1.0f32, -1.0] {
                if step[d] == 0.0 || left == 0 {
                    continue;
                }
                let mut next = at;
                next[d] = (at[d] + sign * step[d]).clamp(serves.lo[d], serves.hi[d]);
                if next[d] == at[d] {
                    continue;
                }
                left -= 1;
                *replays += 1;
                subject.miss_distances(config, &[next], &mut scratch, &mut distances);
                let d_next = distances[0];
                if d_next > 0.0 {
                    return Some(next);
                }
                if d_next > distance {
                    (distance, at, moved) = (d_next, next, true);
                    break 'sweep;
                }
            }
        }
        if !moved {
            // Narrower steps; below an f32 step of the coordinate they stop.
            for (d, s) in step.iter_mut().enumerate() {
                *s *= 0.5;
                if at[d] + *s == at[d] && at[d] - *s == at[d] {
                    *s = 0.0;
                }
            }
        }
    }
    None
}

/// Field units per unit of paddle-start width when choosing the dimension to cut: the paddle
/// start is cut only once every other dimension is this much narrower.
pub const PADDLE_START_WEIGHT: f64 = 1.0 / 256.0;

/// The dimension to cut a box along: the one whose width moves the ball's landing point or the
/// network's inputs most, in field units (`x0` directly, `vx` and `vy` by the landing tick: over
/// the serve they move `x` and `y` by at most `K` times their width). The network's own scaled
/// `vy` input is not weighed: counting it made `vy` the cut of choice where the ball lands near
/// a wall, and there the `x0` and `vx` cuts decide the proofs (docs/PERFORMANCE.md). The
/// paddle start weighs little ([`PADDLE_START_WEIGHT`]): spans are halved inside a proof, so
/// the paddle's reachable set contracts by itself, and a proof over every start costs far
/// fewer bound passes than proofs over its parts. Within a landing band `vy` moves neither the
/// landing point nor anything the oracle reads, so for the oracle it is cut last.
pub fn split_dimension(subject: &Subject, serves: &ServeBox, landing_tick: usize) -> usize {
    let reads_vy = matches!(subject, Subject::Policy { .. });
    split_dimension_for(reads_vy, serves, landing_tick)
}

/// [`split_dimension`] for a controller that reads the ball's `vy` (a policy) or not (the
/// oracle, for which it is cut last).
pub fn split_dimension_for(reads_vy: bool, serves: &ServeBox, landing_tick: usize) -> usize {
    let ticks = landing_tick.max(1) as f64;
    let vy_weight = if reads_vy { ticks } else { 1e-9 };
    let weights = [1.0, ticks, vy_weight, PADDLE_START_WEIGHT];
    let mut best = 0;
    let mut best_score = -1.0;
    for (d, weight) in weights.iter().enumerate() {
        let width = f64::from(serves.hi[d]) - f64::from(serves.lo[d]);
        let score = width * weight;
        // A dimension that cannot be cut any more scores nothing.
        if score > best_score && serves.split(d).is_some() {
            best = d;
            best_score = score;
        }
    }
    best
}
