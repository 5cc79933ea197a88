//! Closed-loop certification over the whole serve space: does a controller return *every* serve?
//!
//! The serve space `S` is the box every [`crate::pong::serve`] draw lies in: ball `x0` and
//! paddle `p0` in the paddle range, `vx` in `[-ball_speed_x_max, ball_speed_x_max]`, `vy` in
//! `[-ball_speed_y_max, -ball_speed_y_min]` ([`ServeSpace`]). Branch and bound ([`search`])
//! partitions `S` into closed boxes (neighbours share a face) labelled *certified* (every serve
//! whose four `f32` values lie in the box is returned), *failing* (the box holds a concrete
//! serve that the simulator misses, recorded with it) or *open* (undecided within the budget).
//! A certificate ([`cert`]) records them with the evidence an independent checker ([`check`])
//! re-verifies with its own code.
//!
//! # Why a certified box is sound for the program that runs
//!
//! The claim is about the `f32` program: [`crate::pong::advance`] and the policy's forward pass
//! as every kernel of fmrl may compute it.
//!
//! * **Ball.** The ball's path does not depend on the paddle. Per tick the ball is a short list
//!   of *pieces*, boxes of `(x, vx)` ([`ball`]), plus one interval for `y` and the serve's `vy`.
//!   IEEE round-to-nearest is monotone, so `fl(x + vx)` over a box lies between its values at
//!   the two extreme corners, computed with the simulator's own `f32` operations: the hull is
//!   exact, not widened. A piece that may reflect off a wall is cut into the part that does and
//!   the part that does not, each with the velocities (found by bisection over the ordered
//!   `f32` values, again by monotonicity) that can lead there. Reflections negate exactly.
//!   `y` is monotone in `vy`; every box lies in one *landing band*: all its serves reach `y <= 0`
//!   on the same tick `K` ([`ball::landing_bands`]).
//! * **Policy.** Over an input box, each layer's pre-activations are bounded by interval
//!   arithmetic on the exact real values ([`bound`]); on top, the computed `f32` value of an
//!   inner product of `n` terms plus a bias differs from the real one by at most
//!   `gamma(n + 1) * (|b| + sum |w| |h|)` with `gamma(m) = m u / (1 - m u)`, `u = 2^-24`, in any
//!   summation order and with or without fused multiply-add (Higham, *Accuracy and Stability of
//!   Numerical Algorithms*, 2nd ed., section 3.1), plus `(n + 1) 2^-149` for underflow. The
//!   input normalisation `(v - o) * s` is two monotone roundings, evaluated at the ends.
//!   ReLU is exact. An action is excluded only when a logit difference proves it can never be
//!   the argmax under fmrl's tie rule (the lowest index wins), with a margin so the checker's
//!   differently rounded bounds agree.
//! * **Paddle.** The only feedback state is the paddle, a union of disjoint intervals
//!   ([`paddle`]), starting as the box's `p0` interval. Each tick, every interval moves by each
//!   action the policy may choose on it (against every ball piece), with the simulator's `f32`
//!   addition and clamp, again exact at the ends; results that overlap or touch merge. An
//!   interval on which several actions are possible is first halved, down to a resolution, so
//!   that the parts on either side of the policy's switching point move toward each other and
//!   the reachable set can contract. Ticks on which one evaluation of the box's single interval
//!   allowed one action are replayed, not bounded again, for the boxes cut from it.
//! * **Landing.** On tick `K`, every ball piece must meet every paddle interval by
//!   [`crate::pong::reaches`]: `fl(x - p)` is monotone in both, and the paddle's end positions
//!   are checked apart. The catch is the game's own, [`PongConfig::catch_half_width`] (the
//!   half width, unless the game has a catch margin), in the prover and the checker alike.
//!
//! * **Relational method** ([`relational`], the default). The same ball tube, but a paddle
//!   span may hold *offsets* `d = p - A(s)` from the real affine landing map `A(s) = sign (x0 +
//!   K vx) + shift` of one landing piece, for every serve `s` of the box, instead of positions.
//!   The network's inputs are affine forms over the serve's coordinates and the offset
//!   ([`symbolic`]): ball `x` after `k` ticks is its piece's reflection map of `x0 + k vx`
//!   within `k u (w + vmax)` (one rounding of at most `u |x + vx|` per tick, reflections exact),
//!   `y` is `h + k vy` within `k u h`, velocities exact. Each layer maps forms exactly in real
//!   arithmetic, adds the same `gamma(n + 1)` rounding bound to the remainder, and relaxes an
//!   unstable ReLU between `lambda z` and `lambda (z - l)`, `lambda = u / (u - l)`, which holds
//!   for every `z` in `[l, u]`. The first layer's bounds and the logit differences are taken
//!   only over the serve-offset pairs whose positions `A(s) + d` lie in the span's hull (a
//!   linear constraint, bounded by weak duality: [`symbolic::Constraint`]). The pieces of a
//!   tick that share a reflection map are bounded as one, over the hull of their velocities
//!   ([`relational::by_reflection`]): a piece enters the inputs only through its map and its
//!   velocity range, so the joined inputs hold those of every serve of each. An offset moves
//!   by the step with its addition's rounding; where the clamp may act the paddles it stops
//!   join at the end of the range, their offsets between the old and the moved ones. On
//!   landing, `x - p` is an affine form again, checked against the catch half width (an
//!   `f32`, and `fl` is monotone). The landing map may be any affine map: the representation
//!   is a change of variable, exact whatever `A` is; the map chosen only decides how tight the
//!   bounds are.
//!
//! Every step over-approximates the set of reachable states, so a box whose landing check holds
//! contains no serve that is missed. The bounds are inclusion-monotone (a smaller input box
//! never allows more actions), which is why the checker, bounding each box afresh from the
//! serve, reaches the prover's verdicts. A failing box is a concrete serve, replayed by the
//! simulator and the policy's own forward pass. The checker recomputes all of it without this
//! module's bound code: its interval arithmetic rounds every `f64` operation outward, and for
//! relational certificates its affine forms add one ulp per `f64` operation to the remainder.

pub mod ball;
pub mod bound;
pub mod cert;
pub mod check;
pub mod oracle;
pub mod paddle;
pub mod pool;
pub mod prove;
pub mod relational;
pub mod search;
pub mod symbolic;

use serde::{Deserialize, Serialize};

use crate::policy::{ForwardScratch, Policy};
use crate::pong::{Action, Outcome, PongConfig, PongState};
use crate::trajectory::{rollout, Trajectory};

/// Serve coordinates, in the order of every box's `lo` and `hi`.
pub const SERVE_DIMS: [&str; 4] = ["x0", "vx", "vy", "p0"];

/// A closed box of serves: `lo[d] <= v[d] <= hi[d]` for ball `x0`, `vx`, `vy` and paddle `p0`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ServeBox {
    /// Lowest value of each coordinate.
    pub lo: [f32; 4],
    /// Highest value of each coordinate.
    pub hi: [f32; 4],
}

impl ServeBox {
    /// The box's measure: it stands for the `f32` values `lo..=hi` of each coordinate, and so
    /// for the real interval from `lo` up to the `f32` after `hi`; disjoint boxes that hold
    /// every `f32` point of `S` add up to the volume of `S` exactly.
    pub fn volume(&self) -> f64 {
        (0..4).map(|d| f64::from(self.hi[d].next_up()) - f64::from(self.lo[d])).product()
    }

    /// Whether `serve` lies in the box.
    pub fn contains(&self, serve: &[f32; 4]) -> bool {
        (0..4).all(|d| self.lo[d] <= serve[d] && serve[d] <= self.hi[d])
    }

    /// Whether `inner` lies in this box.
    pub fn encloses(&self, inner: &ServeBox) -> bool {
        (0..4).all(|d| self.lo[d] <= inner.lo[d] && inner.hi[d] <= self.hi[d])
    }

    /// The centre, rounded to an `f32` inside the box.
    pub fn centre(&self) -> [f32; 4] {
        std::array::from_fn(|d| midpoint(self.lo[d], self.hi[d]))
    }

    /// The two halves along dimension `d`: `lo..=m` and the `f32` after `m` up to `hi`, so they
    /// share no serve; `None` when the dimension holds a single `f32` value.
    pub fn split(&self, d: usize) -> Option<(ServeBox, ServeBox)> {
        let m = midpoint(self.lo[d], self.hi[d]);
        if m < self.lo[d] || m >= self.hi[d] {
            return None;
        }
        let (mut a, mut b) = (*self, *self);
        a.hi[d] = m;
        b.lo[d] = from_ordered(ordered(m) + 1);
        Some((a, b))
    }
}

/// The serve space of a game: the box every serve drawn by [`crate::pong::serve`] lies in.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ServeSpace {
    /// The whole box.
    pub bounds: ServeBox,
}

impl ServeSpace {
    /// The serve space of `config`.
    pub fn of(config: &PongConfig) -> ServeSpace {
        let (lo, hi) = config.paddle_range();
        ServeSpace {
            bounds: ServeBox {
                lo: [lo, -config.ball_speed_x_max, -config.ball_speed_y_max, lo],
                hi: [hi, config.ball_speed_x_max, -config.ball_speed_y_min, hi],
            },
        }
    }

    /// Volume of `S`.
    pub fn volume(&self) -> f64 {
        self.bounds.volume()
    }

    /// The box of `S` given by eight numbers, the lowest then the highest `x0`, `vx`, `vy`,
    /// `p0`; an error says what is wrong with them.
    pub fn region(&self, values: &[f32]) -> Result<ServeBox, String> {
        let &[a, b, c, d, e, f, g, h] = values else {
            return Err(format!(
                "a region is 8 numbers (lo x0,vx,vy,p0 then hi x0,vx,vy,p0), not {}",
                values.len()
            ));
        };
        let region = ServeBox { lo: [a, b, c, d], hi: [e, f, g, h] };
        if !(0..4).all(|d| region.lo[d] <= region.hi[d]) || !self.bounds.encloses(&region) {
            return Err(format!(
                "{values:?} is not a box inside the serve space {:?}..{:?} (give lo x0,vx,vy,p0 then hi x0,vx,vy,p0)",
                self.bounds.lo, self.bounds.hi
            ));
        }
        Ok(region)
    }
}

/// The game state at the start of a serve with coordinates `serve` (as [`crate::pong::serve`]
/// builds it: the opponent serves from the ball's `x`).
pub fn serve_state(config: &PongConfig, serve: &[f32; 4]) -> PongState {
    PongState {
        ball_x: serve[0],
        ball_y: config.height,
        ball_vx: serve[1],
        ball_vy: serve[2],
        paddle_x: serve[3],
        opponent_x: serve[0],
        step: 0,
    }
}

/// The failure a failing box stands for: `policy` played from the box's missed `serve`, as a
/// trajectory that diagnosis (Algorithm 2) takes like a missed rollout (`id` names it). `None`
/// if the serve is returned after all.
pub fn serve_failure(
    config: &PongConfig,
    policy: &Policy,
    serve: &[f32; 4],
    id: u64,
    scratch: &mut ForwardScratch,
) -> Option<Trajectory> {
    let initial_state = serve_state(config, serve);
    let (actions, outcome) = rollout(config, policy, initial_state, scratch);
    (outcome == Outcome::Missed).then_some(Trajectory {
        id,
        serve_seed: None,
        policy_version: policy.version,
        initial_state,
        actions,
    })
}

/// A set of actions as a bit mask (bit `a.index()`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct ActionSet(pub u8);

impl ActionSet {
    /// No action.
    pub const EMPTY: ActionSet = ActionSet(0);
    /// Every action.
    pub const ALL: ActionSet = ActionSet(0b111);

    /// Whether `a` is in the set.
    pub fn contains(self, a: Action) -> bool {
        self.0 & (1 << a.index()) != 0
    }

    /// The set with `a` added.
    pub fn with(self, a: Action) -> ActionSet {
        ActionSet(self.0 | (1 << a.index()))
    }

    /// The union.
    pub fn union(self, other: ActionSet) -> ActionSet {
        ActionSet(self.0 | other.0)
    }

    /// Whether every action of `self` is in `other`.
    pub fn is_subset(self, other: ActionSet) -> bool {
        self.0 & !other.0 == 0
    }

    /// The actions, in index order.
    pub fn iter(self) -> impl Iterator<Item = Action> {
        Action::ALL.into_iter().filter(move |&a| self.contains(a))
    }

    /// Number of actions.
    pub fn len(self) -> usize {
        self.0.count_ones() as usize
    }

    /// Whether the set is empty.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// One hexadecimal digit (`1` Left, `2` Stay, `4` Right, sums for several).
    pub fn digit(self) -> char {
        char::from_digit(u32::from(self.0), 16).unwrap_or('?')
    }

    /// The set a hexadecimal digit stands for.
    pub fn from_digit(c: char) -> Option<ActionSet> {
        c.to_digit(16).filter(|&v| v <= 7).map(|v| ActionSet(v as u8))
    }
}

/// An `f32` mapped to a `u32` whose order is the numeric order (`-0.0` and `0.0` map apart,
/// `-0.0` just below).
pub fn ordered(x: f32) -> u32 {
    let bits = x.to_bits();
    if bits & 0x8000_0000 != 0 {
        !bits
    } else {
        bits | 0x8000_0000
    }
}

/// The inverse of [`ordered`].
pub fn from_ordered(key: u32) -> f32 {
    if key & 0x8000_0000 != 0 {
        f32::from_bits(key & 0x7fff_ffff)
    } else {
        f32::from_bits(!key)
    }
}

/// An `f32` in `[lo, hi)` near the middle (for `lo < hi`): the real midpoint rounded, or,
/// where it rounds to `hi`, the value halfway in the order of `f32` values.
fn midpoint(lo: f32, hi: f32) -> f32 {
    let m = lo + (hi - lo) * 0.5;
    if m.is_finite() && lo <= m && m < hi {
        m
    } else {
        from_ordered(((u64::from(ordered(lo)) + u64::from(ordered(hi))) / 2) as u32)
    }
}

/// The last `f32` `v` in `[lo, hi]` with `pred(v)` for a predicate that is true on a prefix of
/// `[lo, hi]` (monotone), or `None` if `pred(lo)` is false.
pub fn last_true(lo: f32, hi: f32, pred: impl Fn(f32) -> bool) -> Option<f32> {
    if !pred(lo) {
        return None;
    }
    let (mut a, mut b) = (ordered(lo), ordered(hi));
    if pred(hi) {
        return Some(hi);
    }
    // pred(a) holds, pred(b) fails.
    while b - a > 1 {
        let m = a + (b - a) / 2;
        if pred(from_ordered(m)) {
            a = m;
        } else {
            b = m;
        }
    }
    Some(from_ordered(a))
}

/// The first `f32` `v` in `[lo, hi]` with `pred(v)` for a predicate that is true on a suffix,
/// or `None` if `pred(hi)` is false.
pub fn first_true(lo: f32, hi: f32, pred: impl Fn(f32) -> bool) -> Option<f32> {
    if !pred(hi) {
        return None;
    }
    let (mut a, mut b) = (ordered(lo), ordered(hi));
    if pred(lo) {
        return Some(lo);
    }
    // pred(a) fails, pred(b) holds.
    while b - a > 1 {
        let m = a + (b - a) / 2;
        if pred(from_ordered(m)) {
            b = m;
        } else {
            a = m;
        }
    }
    Some(from_ordered(b))
}

#[cfg(test)]
mod tests;
