//! The relational proof attempt: the paddle is tracked *relative to the ball's landing point*.
//!
//! Over a box of serves the landing point moves with `x0` and `vx`; a policy that tracks it
//! ends near it for every serve, but an interval of absolute paddle positions cannot say so: it
//! must hold every landing point at once. Here a paddle span is either *absolute*, positions
//! `[lo, hi]`, or *relative*, positions `A(s) + [lo, hi]` for every serve `s` of the box, where
//! `A` is the real affine landing map `sign (x0 + K vx) + shift` of one landing piece of the
//! tube. The span's offset is exact: `d = p - A(s)` for the `f32` paddle `p`. Network inputs are
//! affine forms over the serve's coordinates and the span's offset ([`super::symbolic`]):
//! ball `x` after `k` ticks is `sign (x0 + k vx) + shift` within `k u (w + vmax)` (each `f32`
//! addition rounds by at most `u |x + vx|`; reflections `-x` and `2w - x` are exact), `y` is
//! `h + k vy` within `k u h`, and `vx`, `vy` are exact.
//!
//! A relative span also keeps the hull of its positions, moved exactly like an absolute span:
//! the clamp is judged on it, and offsets that no position of the hull allows are cut. It
//! moves by `+-paddle_speed` with the addition's rounding `u (w + speed)` widening it; where the
//! clamp may act, the clamped paddles join as a span at the end of the range whose offsets
//! `end - A(s)` lie between the old and the moved ones. In a box whose landing points spread
//! wider than the paddle resolution ([`uses_offsets`]), spans start relative and absolute
//! spans (the oracle's, standing still at an end) become relative after each tick, keeping
//! their positions as the hull; a narrower box keeps exact positions. On landing, a relative
//! span is returned when `x - p` lies within the catch half width for every serve of each
//! landing piece (an affine form again: `fl` is monotone and the catch is an `f32`);
//! otherwise, and for absolute spans, the check of [`super::paddle::lands_on`] applies to the
//! span's hull.
//!
//! A part of a span is cut, where several actions are possible, only within two steps of the
//! ends of the span it was cut from: a part further inside moves within the hull of the ends'
//! images, so cutting it cannot narrow the reachable set's hull (it is bounded whole, which
//! only costs precision inside the hull). Cutting stops at the paddle resolution, and after
//! [`STALLED_CUTS`] cuts in a row that narrowed neither half's actions: there the box of
//! serves, not the offsets, leaves several actions possible. Policy spans are halved; the
//! oracle's are cut where its choice switches ([`oracle_switches`]). How a span is cut only
//! decides precision, never soundness.

use crate::pong::{Action, PongConfig, OBS_DIM};

use super::ball::{Piece, Tube};
use super::paddle::{lands_on, moved};
use super::prove::{Failure, ProofLimits, Refusal, Subject};
use super::symbolic::{Constraint, Form, SymScratch, U32};
use super::{ActionSet, ServeBox};

/// A set of paddle positions over a box of serves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Position {
    /// Whether `lo`, `hi` are offsets from the landing map rather than positions.
    pub relative: bool,
    /// Lowest position or offset.
    pub lo: f64,
    /// Highest position or offset.
    pub hi: f64,
    /// Lowest and highest position, tracked for relative spans too (for absolute ones, `lo`
    /// and `hi`): offsets hold the correlation with the ball, positions the distance to the
    /// walls, and the paddle lies in both.
    pub p: [f32; 2],
}

impl Position {
    /// Positions `[lo, hi]`.
    fn absolute(lo: f32, hi: f32) -> Position {
        Position { relative: false, lo: f64::from(lo), hi: f64::from(hi), p: [lo, hi] }
    }
}

/// The real affine map `sign (x0 + k vx) + shift` over a box: `(centre, coefficient of the x0
/// variable, of the vx variable)` with the serve's `vx` in `vx`.
fn path(serves: &ServeBox, vx: [f64; 2], sign: f64, shift: f64, k: f64) -> Form {
    let (x_lo, x_hi) = (f64::from(serves.lo[0]), f64::from(serves.hi[0]));
    let (xc, xr) = (0.5 * (x_lo + x_hi), 0.5 * (x_hi - x_lo));
    let (vc, vr) = (0.5 * (vx[0] + vx[1]), 0.5 * (vx[1] - vx[0]));
    Form { c: sign * (xc + k * vc) + shift, g: [sign * xr, sign * k * vr, 0.0, 0.0], r: 0.0 }
}

/// The serve `vx` range that leads into `piece` (its `vx` is `sign` times the serve's).
fn serve_vx(piece: &Piece) -> [f64; 2] {
    let [a, b] = piece.vx.map(f64::from);
    if piece.sign > 0.0 {
        [a, b]
    } else {
        [-b, -a]
    }
}

/// Everything about one box the attempt needs besides the spans.
struct Frame<'a> {
    config: &'a PongConfig,
    serves: &'a ServeBox,
    tube: &'a Tube,
    /// The landing map's sign and shift.
    anchor: (f64, f64),
    /// Range of the landing map over the whole box.
    anchor_range: [f64; 2],
    /// Per tick, the ball pieces joined by reflection map ([`by_reflection`]): the network is
    /// bounded once per map.
    maps: Vec<Vec<Piece>>,
}

impl Frame<'_> {
    /// The landing map over serves with `vx` in `vx`.
    fn anchor(&self, vx: [f64; 2]) -> Form {
        path(self.serves, vx, self.anchor.0, self.anchor.1, self.tube.landing_tick as f64)
    }

    /// The network's five inputs on `tick` for ball `piece` and paddle `span`.
    fn inputs(&self, tick: usize, piece: &Piece, span: &Position) -> [Form; OBS_DIM] {
        let c = self.config;
        let k = tick as f64;
        let vx = serve_vx(piece);
        let sign = f64::from(piece.sign);
        let mut x = path(self.serves, vx, sign, f64::from(piece.shift), k);
        x.r = self.ball_error(tick);
        let [vy_lo, vy_hi] = self.tube.vy.map(f64::from);
        let (vyc, vyr) = (0.5 * (vy_lo + vy_hi), 0.5 * (vy_hi - vy_lo));
        let h = f64::from(c.height);
        let y = Form { c: h + k * vyc, g: [0.0, 0.0, k * vyr, 0.0], r: k * U32 * h * 1.000_001 };
        let (vc, vr) = (0.5 * (vx[0] + vx[1]), 0.5 * (vx[1] - vx[0]));
        let ball_vx = Form { c: sign * vc, g: [0.0, sign * vr, 0.0, 0.0], r: 0.0 };
        let ball_vy = Form { c: vyc, g: [0.0, 0.0, vyr, 0.0], r: 0.0 };
        let (dc, dr) = (0.5 * (span.lo + span.hi), 0.5 * (span.hi - span.lo));
        let paddle = if span.relative {
            let mut a = self.anchor(vx);
            a.c += dc;
            a.g[3] = dr;
            a
        } else {
            Form { c: dc, g: [0.0, 0.0, 0.0, dr], r: 0.0 }
        };
        [x, y, ball_vx, ball_vy, paddle]
    }

    /// For a relative span, the constraint that its positions `A(s) + d` (the `paddle` input)
    /// lie in their hull, where that cuts the box of serves and offsets: it holds pairs that
    /// no state has.
    fn within(&self, paddle: &Form, span: &Position) -> Option<Constraint> {
        if !span.relative {
            return None;
        }
        let [lo, hi] = self.hull(span).map(f64::from);
        let [a, b] = paddle.range();
        if lo <= a && b <= hi {
            return None;
        }
        let slack = 1e-12 * (paddle.c.abs() + paddle.spread() + 1.0);
        Some(Constraint { a: paddle.g, lo: lo - paddle.c - slack, hi: hi - paddle.c + slack })
    }

    /// The hull of the positions of `span`, as `f32` values, within the paddle range.
    fn hull(&self, span: &Position) -> [f32; 2] {
        if !span.relative {
            return span.p;
        }
        let a = down32(self.anchor_range[0] + span.lo).max(span.p[0]);
        let b = up32(self.anchor_range[1] + span.hi).min(span.p[1]);
        if a <= b {
            [a, b]
        } else {
            span.p
        }
    }

    /// The spans after `action` from `span`, appended to `out`.
    fn moved(&self, span: &Position, action: Action, out: &mut Vec<Position>) {
        let c = self.config;
        let (lo, hi) = c.paddle_range();
        if !span.relative {
            let [a, b] = moved(c, span.p, action);
            out.push(Position::absolute(a, b));
            return;
        }
        let step32 = action.direction() * c.paddle_speed;
        let step = f64::from(step32);
        if step == 0.0 {
            out.push(*span);
            return;
        }
        // fl(p + step) = p + step + e, |e| <= u |p + step| <= u (w + speed).
        let e = U32 * (f64::from(c.width) + f64::from(c.paddle_speed)) * 1.000_001;
        let p = self.hull(span);
        // The simulator clamps where fl(p + step) leaves the range: exact at the hull's ends.
        let (first, last) = (p[0] + step32, p[1] + step32);
        let q = moved(c, p, action);
        // Offsets no position of the hull can have are empty: d = p - A(s) with p in q.
        let next = Position {
            relative: true,
            lo: (span.lo + step - e).max(f64::from(q[0]) - self.anchor_range[1] - 1e-12),
            hi: (span.hi + step + e).min(f64::from(q[1]) - self.anchor_range[0] + 1e-12),
            p: q,
        };
        // Which serves clamp is not tracked: the unclamped offsets stay (a superset of the
        // serves that do not clamp) and the clamped ones join at the end of the range. Their
        // offsets `end - A(s)` lie between the old ones and the moved ones (the clamp stops the
        // paddle between `p` and `fl(p + step)`), and within the end less the landing map's
        // range. A paddle already at that end stays there, offsets and all.
        let (end, held, some_clamp, all_clamp) = if step > 0.0 {
            (hi, p[0] >= hi, last > hi, first >= hi)
        } else {
            (lo, p[1] <= lo, first < lo, last <= lo)
        };
        if held {
            out.push(*span);
            return;
        }
        if some_clamp {
            let (nearer, further) = if step > 0.0 {
                (span.lo, span.hi + step + e)
            } else {
                (span.hi, span.lo + step - e)
            };
            let (lowest, highest) = (nearer.min(further), nearer.max(further));
            let at = f64::from(end);
            let clamped = Position {
                relative: true,
                lo: lowest.max(at - self.anchor_range[1] - 1e-12),
                hi: highest.min(at - self.anchor_range[0] + 1e-12),
                p: [end, end],
            };
            if clamped.lo <= clamped.hi {
                out.push(clamped);
            }
            if all_clamp {
                return;
            }
        }
        if next.lo <= next.hi {
            out.push(next);
        }
    }

    /// `span` made relative if it is absolute: it keeps its positions as its hull, which the
    /// clamp and the wall rule of the landing check are judged on.
    fn relative(&self, span: Position) -> Position {
        if span.relative {
            return span;
        }
        let slack = 1e-12;
        Position {
            relative: true,
            lo: span.lo - self.anchor_range[1] - slack,
            hi: span.hi - self.anchor_range[0] + slack,
            p: span.p,
        }
    }

    /// How far the `f32` ball `x` after `k` ticks may lie from its piece's real reflection map:
    /// one rounding of at most `u |x + vx| <= u (w + vmax)` per tick.
    fn ball_error(&self, k: usize) -> f64 {
        let c = self.config;
        k as f64 * U32 * (f64::from(c.width) + f64::from(c.ball_speed_x_max)) * 1.000_001
    }

    /// The range of `x - p` on landing over the serves of landing `piece`, for a relative span.
    fn piece_gap(&self, piece: &Piece, span: &Position) -> [f64; 2] {
        let k = self.tube.landing_tick;
        let vx = serve_vx(piece);
        let x = path(self.serves, vx, f64::from(piece.sign), f64::from(piece.shift), k as f64);
        let [g_lo, g_hi] = x.combine(1.0, &self.anchor(vx), -1.0).range();
        let e = self.ball_error(k) + 1e-12;
        [g_lo - span.hi - e, g_hi - span.lo + e]
    }

    /// The range of `x - p` on landing over every landing piece, for a relative span.
    fn landing_gap(&self, span: &Position) -> [f64; 2] {
        self.tube.pieces[self.tube.landing_tick].iter().fold(
            [f64::INFINITY, f64::NEG_INFINITY],
            |[lo, hi], piece| {
                let [a, b] = self.piece_gap(piece, span);
                [lo.min(a), hi.max(b)]
            },
        )
    }

    /// The oracle's actions, and the end of the range where it stands still though Stay is
    /// not among them ([`super::oracle::relative_actions`]): it moves toward the serve's own
    /// landing point, so its choice depends on `p - x`, bounded by the positions less the
    /// landing hull and, for a relative span, by the offsets.
    fn oracle_actions(&self, span: &Position) -> Bounded {
        let (hull, target) = (self.hull(span), self.tube.landing_x());
        let mut offset =
            [f64::from(hull[0]) - f64::from(target[1]), f64::from(hull[1]) - f64::from(target[0])];
        if span.relative {
            let [g_lo, g_hi] = self.landing_gap(span);
            offset = [offset[0].max(-g_hi), offset[1].min(-g_lo)];
        }
        super::oracle::relative_actions(self.config, offset, hull, target)
    }

    /// The actions the subject may choose on `tick` with the paddle in `part`, and the end of
    /// the range where the oracle stands still apart from them.
    fn bound(
        &self,
        subject: &Subject,
        tick: usize,
        part: &Position,
        scratch: &mut SymScratch,
    ) -> Bounded {
        match subject {
            Subject::Policy { symbolic, .. } => {
                let mut possible = ActionSet::EMPTY;
                for piece in &self.maps[tick] {
                    let inputs = self.inputs(tick, piece, part);
                    let within = self.within(&inputs[4], part);
                    possible =
                        possible.union(symbolic.actions_within(&inputs, within.as_ref(), scratch));
                    if possible == ActionSet::ALL {
                        break;
                    }
                }
                (possible, [None, None])
            }
            Subject::Oracle => self.oracle_actions(part),
        }
    }

    /// Whether every serve of the box whose paddle lies in `span` is returned.
    fn lands(&self, span: &Position) -> bool {
        let half = f64::from(self.config.catch_half_width());
        self.tube.pieces[self.tube.landing_tick].iter().all(|piece| {
            if span.relative {
                let [g_lo, g_hi] = self.piece_gap(piece, span);
                if g_lo >= -half && g_hi <= half {
                    return true;
                }
            }
            lands_on(self.config, piece.x, self.hull(span))
        })
    }
}

/// The pieces of one tick joined by reflection map, each with the hull of its positions and
/// velocities. A piece's network inputs depend on it only through its map and its velocity
/// range, so the joined piece's inputs hold those of every serve of each piece it joins.
pub fn by_reflection(pieces: &[Piece]) -> Vec<Piece> {
    let mut out: Vec<Piece> = Vec::with_capacity(pieces.len());
    for p in pieces {
        match out.iter_mut().find(|q| q.sign == p.sign && q.shift == p.shift) {
            Some(q) => {
                q.x = [q.x[0].min(p.x[0]), q.x[1].max(p.x[1])];
                q.vx = [q.vx[0].min(p.vx[0]), q.vx[1].max(p.vx[1])];
            }
            None => out.push(*p),
        }
    }
    out
}

fn down32(x: f64) -> f32 {
    let v = x as f32;
    if f64::from(v) > x {
        v.next_down()
    } else {
        v
    }
}

fn up32(x: f64) -> f32 {
    let v = x as f32;
    if f64::from(v) < x {
        v.next_up()
    } else {
        v
    }
}

/// Merges relative spans that overlap and absolute ones by [`super::paddle::normalise`]'s rule.
fn normalise(spans: &mut Vec<Position>) {
    spans.sort_by(|a, b| {
        a.relative.cmp(&b.relative).then(a.lo.total_cmp(&b.lo)).then(a.hi.total_cmp(&b.hi))
    });
    let mut merged: Vec<Position> = Vec::with_capacity(spans.len());
    for &s in spans.iter() {
        match merged.last_mut() {
            Some(last)
                if last.relative == s.relative
                    && s.lo
                        <= if s.relative {
                            last.hi
                        } else {
                            f64::from((last.hi as f32).next_up())
                        } =>
            {
                last.hi = last.hi.max(s.hi);
                last.p = [last.p[0].min(s.p[0]), last.p[1].max(s.p[1])];
            }
            _ => merged.push(s),
        }
    }
    *spans = merged;
}

/// The offsets where the oracle's choice may switch on a relative span: its thresholds
/// `+-s/2` on `p - t` ([`super::oracle::relative_actions`]), each widened both ways by twice
/// the rounding of its distances and of the ball's path to landing on `landing_tick`. The
/// oracle's spans are cut there rather than halved, so that every part but the narrow ones
/// around them has one action. Prover and checker cut alike.
pub fn oracle_switches(config: &PongConfig, landing_tick: usize) -> [f64; 4] {
    let (w, s) = (f64::from(config.width), f64::from(config.paddle_speed));
    let path = landing_tick as f64 * (w + f64::from(config.ball_speed_x_max));
    let slack = 2.0 * U32 * (path + 2.0 * w + s);
    let half = s / 2.0;
    [-(half + slack), -(half - slack), half - slack, half + slack]
}

/// The parts of a span that holds more than one position: cut at the switching offset nearest
/// its middle if one lies inside (relative spans), else halved; they share the cut.
fn halve(span: &Position, switches: &[f64]) -> Option<(Position, Position)> {
    if span.relative {
        let mid = 0.5 * (span.lo + span.hi);
        let m = switches
            .iter()
            .copied()
            .filter(|&v| span.lo < v && v < span.hi)
            .min_by(|a, b| (a - mid).abs().total_cmp(&(b - mid).abs()))
            .unwrap_or(mid);
        (span.lo < m && m < span.hi)
            .then_some((Position { hi: m, ..*span }, Position { lo: m, ..*span }))
    } else {
        super::prove::halve(span.p)
            .map(|(a, b)| (Position::absolute(a[0], a[1]), Position::absolute(b[0], b[1])))
    }
}

/// Whether the box's spans become offsets (from the start, and after every tick): when its
/// landing points spread wider than the paddle resolution. A narrower box keeps exact
/// positions throughout. The checker applies the same rule, computed from the box's `f32`
/// corners by the same `f64` operations.
pub fn uses_offsets(serves: &ServeBox, landing_tick: usize, resolution: f32) -> bool {
    let spread = (f64::from(serves.hi[0]) - f64::from(serves.lo[0]))
        + landing_tick as f64 * (f64::from(serves.hi[1]) - f64::from(serves.lo[1]));
    spread > f64::from(resolution)
}

/// Cuts of a part in a row that narrow no half's actions after which it is no longer halved.
pub const STALLED_CUTS: u32 = 2;

/// A part's possible actions, and the end of the range where the oracle stands still apart
/// from them.
type Bounded = (ActionSet, [Option<[f32; 2]>; 2]);

/// Reusable buffers of [`attempt`].
#[derive(Clone, Debug, Default)]
pub struct RelWorkspace {
    scratch: SymScratch,
    spans: Vec<Position>,
    next: Vec<Position>,
    /// Parts bounded but not yet moved, with how many cuts since one last narrowed the actions.
    pending: Vec<(Position, Bounded, u32)>,
}

/// Tries to prove that every serve of `serves` is returned, tracking the paddle relative to the
/// landing point. Counts the bound passes.
pub fn attempt(
    config: &PongConfig,
    subject: &Subject,
    serves: &ServeBox,
    limits: ProofLimits,
    work: &mut RelWorkspace,
    bound_passes: &mut u64,
) -> Result<super::prove::Proof, Failure> {
    let fail = |refusal, badness| Failure { refusal, badness, prefix: Vec::new() };
    let tube = Tube::new(config, serves).ok_or_else(|| fail(Refusal::NoBand, f64::INFINITY))?;
    let landing = &tube.pieces[tube.landing_tick];
    // The landing piece with the widest velocity range anchors the relative spans.
    let anchor_piece = landing
        .iter()
        .max_by(|a, b| (a.vx[1] - a.vx[0]).total_cmp(&(b.vx[1] - b.vx[0])))
        .copied()
        .ok_or_else(|| fail(Refusal::NoBand, f64::INFINITY))?;
    let anchor = (f64::from(anchor_piece.sign), f64::from(anchor_piece.shift));
    let whole_vx = [f64::from(serves.lo[1]), f64::from(serves.hi[1])];
    let range = path(serves, whole_vx, anchor.0, anchor.1, tube.landing_tick as f64).range();
    let maps = tube.pieces.iter().map(|pieces| by_reflection(pieces)).collect();
    let frame = Frame { config, serves, tube: &tube, anchor, anchor_range: range, maps };
    let RelWorkspace { scratch, spans, next, pending } = work;
    spans.clear();
    let start = Position::absolute(serves.lo[3], serves.hi[3]);
    let offsets = uses_offsets(serves, tube.landing_tick, limits.paddle_resolution);
    spans.push(if offsets { frame.relative(start) } else { start });
    let resolution = f64::from(limits.paddle_resolution);
    let oracle_cuts = oracle_switches(config, tube.landing_tick);
    let switches: &[f64] = match subject {
        Subject::Oracle => &oracle_cuts,
        Subject::Policy { .. } => &[],
    };
    let half = f64::from(config.catch_half_width());
    let reach = 2.0 * f64::from(config.paddle_speed);
    let mut actions = Vec::with_capacity(tube.landing_tick);
    let mut widest = 1;
    let mut total = 0;
    for tick in 0..tube.landing_tick {
        let mut union = ActionSet::EMPTY;
        let mut evaluations = 0;
        next.clear();
        for &span in spans.iter() {
            pending.clear();
            let mut bound = |part: &Position| {
                *bound_passes += frame.maps[tick].len() as u64;
                evaluations += 1;
                total += 1;
                if evaluations > limits.max_spans * 16 || total > limits.max_spans * 256 {
                    let late = tick as f64 / tube.landing_tick as f64;
                    return Err(fail(Refusal::TooManySpans(tick), 2.0 - late));
                }
                Ok(frame.bound(subject, tick, part, scratch))
            };
            pending.push((span, bound(&span)?, 0));
            while let Some((part, (possible, walls), stalls)) = pending.pop() {
                // Cut only near the ends, down to the resolution, while cuts narrow actions
                // (see the module docs).
                let inner = part.lo >= span.lo + reach && part.hi <= span.hi - reach;
                if possible.len() > 1
                    && part.hi - part.lo > resolution
                    && !inner
                    && stalls < STALLED_CUTS
                {
                    if let Some((a, b)) = halve(&part, switches) {
                        let (in_a, in_b) = (bound(&a)?, bound(&b)?);
                        let narrowed = in_a.0 != possible || in_b.0 != possible;
                        let stalls = if narrowed { 0 } else { stalls + 1 };
                        pending.push((b, in_b, stalls));
                        pending.push((a, in_a, stalls));
                        continue;
                    }
                }
                union = union.union(possible);
                for a in possible.iter() {
                    frame.moved(&part, a, next);
                }
                for [a, b] in walls.into_iter().flatten() {
                    union = union.with(Action::Stay);
                    next.push(Position::absolute(a, b));
                }
            }
        }
        if offsets {
            for s in next.iter_mut() {
                *s = frame.relative(*s);
            }
        }
        normalise(next);
        if next.len() > limits.max_spans {
            let late = tick as f64 / tube.landing_tick as f64;
            return Err(fail(Refusal::TooManySpans(tick), 2.0 - late));
        }
        // Each end of a span moves by at most one step a tick: a set of offsets wider than the
        // paddle plus what the remaining ticks can take off will not land.
        let left = (tube.landing_tick - tick - 1) as f64;
        let (d_lo, d_hi) = next
            .iter()
            .filter(|s| s.relative)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| (a.min(s.lo), b.max(s.hi)));
        let spare = d_hi - d_lo - 2.0 * left * f64::from(config.paddle_speed) - 2.0 * half;
        if spare > 0.0 {
            return Err(fail(Refusal::Landing, (spare / 2.0).clamp(0.0, 1.0)));
        }
        widest = widest.max(next.len());

        std::mem::swap(spans, next);
        actions.push(union);
    }
    let mut excess: f64 = 0.0;
    let mut missed = false;
    for span in spans.iter() {
        if !frame.lands(span) {
            missed = true;
            let [p_lo, p_hi] = frame.hull(span);
            let x = tube.landing_x();
            let far = f64::from(x[1] - p_lo).max(f64::from(p_hi - x[0]));
            excess = excess.max(far - f64::from(config.catch_half_width()));
        }
    }
    if missed {
        return Err(fail(Refusal::Landing, excess.clamp(0.0, 1.0)));
    }
    Ok(super::prove::Proof {
        landing_tick: tube.landing_tick,
        actions,
        widest,
        anchor: Some([anchor_piece.sign, anchor_piece.shift]),
    })
}
