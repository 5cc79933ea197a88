//! The prover's bound on the `oracle` controller's action over a box: it moves toward the
//! ball's landing point, which from any state of a serve is that serve's own landing `x`
//! (prediction replays the simulator's arithmetic), so over a box the target is the tube's
//! landing hull.

use crate::pong::{Action, PongConfig};

use super::paddle::{moved, Span};
use super::ActionSet;

/// The order in which [`crate::controllers::move_toward`] prefers actions on ties.
const PREFERENCE: [Action; 3] = [Action::Stay, Action::Left, Action::Right];

/// The actions `move_toward(p, t)` may return for `p` in `paddle` and `t` in `target`.
pub fn actions(config: &PongConfig, paddle: Span, target: [f32; 2]) -> ActionSet {
    let target = clamped(config, target);
    // Range of |clamp(p + step) - t| per action: fl(q - t) is monotone in both.
    let distance = |a: Action| {
        let q = moved(config, paddle, a);
        magnitude(f64::from(q[0] - target[1]), f64::from(q[1] - target[0]))
    };
    nearest(PREFERENCE.map(distance))
}

/// The targets `move_toward` aims at for landing points in `target`: clamped into the paddle
/// range (monotone, so exact at the ends).
fn clamped(config: &PongConfig, target: [f32; 2]) -> [f32; 2] {
    let (lo, hi) = config.paddle_range();
    target.map(|t| t.clamp(lo, hi))
}

/// `{|v| : v in [a, b]}`.
fn magnitude(a: f64, b: f64) -> [f64; 2] {
    if a >= 0.0 {
        [a, b]
    } else if b <= 0.0 {
        [-b, -a]
    } else {
        [0.0, b.max(-a)]
    }
}

/// The actions that may be strictly nearest (earlier in the preference order on ties), given
/// each one's range of distances in the order Stay, Left, Right.
pub fn nearest(d: [[f64; 2]; 3]) -> ActionSet {
    let mut possible = ActionSet::EMPTY;
    for (i, &a) in PREFERENCE.iter().enumerate() {
        // The first strictly nearest wins: an earlier action beats a at equal distance.
        let beaten =
            (0..3).any(|j| j != i && if j < i { d[j][1] <= d[i][0] } else { d[j][1] < d[i][0] });
        if !beaten {
            possible = possible.with(a);
        }
    }
    possible
}

/// The actions `move_toward(p, t)` may return when `p - x` lies in `offset`, `p` in `paddle`
/// and the landing point `x` in `target`. The oracle aims at `t = clamp(x)`, within the paddle
/// range, and its three distances move together with `g = p - t`, so they are judged jointly
/// rather than apart (bounded apart and compared by [`nearest`], Stay would stay possible on
/// any span wider than a step):
/// * `g = median(p - hi, p - x, p - lo)`, monotone in all three, so bounded at their ends.
/// * Left moves the paddle to `q <= p` (`fl` is monotone and the clamp only raises it to the
///   end of the range, `<= p`), so where `p <= t` its distance `|fl(q - t)|` is at least
///   Stay's, and Stay wins the tie: Left needs some `g > 0`; unclamped, `|g - s|` beats `|g|`
///   (each off by at most the `f32` rounding `e` of the two operations) only for `g > s/2 - e`.
/// * Right likewise needs some `g < 0`, and unclamped `g < -(s/2 - e)`.
/// * Stay is surely beaten where `|g| > s/2 + e` by the move toward `t`: unclamped by the
///   argument above; clamped, the move stops at the end of the range, on the same side of `t`
///   as the unclamped one would be and no further from it (`t` lies in the range).
/// * Where every landing point lies at or beyond an end, `t` is that end for every serve:
///   every position short of it moves toward it (the move gets strictly nearer, and distance
///   `0` ties only with `0`, since `fl(a - b) = 0` only for `a = b`), and the paddle stands
///   still only at the end itself.
///
/// The second value holds, apart from the actions, the positions where the paddle stands still
/// though Stay is not in the set: the end of the range in that last case.
pub fn relative_actions(
    config: &PongConfig,
    offset: [f64; 2],
    paddle: [f32; 2],
    target: [f32; 2],
) -> (ActionSet, [Option<[f32; 2]>; 2]) {
    let (lo, hi) = config.paddle_range();
    let mut possible = ActionSet::EMPTY;
    let mut ends = [None, None];
    if target[0] >= hi {
        if paddle[0] < hi {
            possible = possible.with(Action::Right);
        }
        ends[1] = (paddle[1] >= hi).then_some([hi, hi]);
        return (possible, ends);
    }
    if target[1] <= lo {
        if paddle[1] > lo {
            possible = possible.with(Action::Left);
        }
        ends[0] = (paddle[0] <= lo).then_some([lo, lo]);
        return (possible, ends);
    }
    let speed = config.paddle_speed;
    let (left_clamps, right_clamps) = (paddle[0] - speed < lo, paddle[1] + speed > hi);
    let half = f64::from(speed) / 2.0;
    let e = rounding(config);
    let [p_lo, p_hi] = paddle.map(f64::from);
    let (lo, hi) = (f64::from(lo), f64::from(hi));
    let g_lo = (p_lo - hi).max(offset[0].min(p_lo - lo));
    let g_hi = (p_hi - hi).max(offset[1].min(p_hi - lo));
    if g_lo <= half + e && g_hi >= -(half + e) {
        possible = possible.with(Action::Stay);
    }
    if g_hi > 0.0 && (g_hi > half - e || left_clamps) {
        possible = possible.with(Action::Left);
    }
    if g_lo < 0.0 && (g_lo < -(half - e) || right_clamps) {
        possible = possible.with(Action::Right);
    }
    (possible, ends)
}

/// How far the oracle's computed distance `|fl(fl(p + step) - t)|` may lie from the real
/// `|p + step - t|`: `fl(p + step)` rounds by at most `u (w + speed)`, `fl(q - t)` by `u w`.
fn rounding(config: &PongConfig) -> f64 {
    (2.0 * f64::from(config.width) + f64::from(config.paddle_speed)) / 16_777_216.0 * 1.000_001
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controllers::move_toward;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The reference the joint bound is checked against: the distances `|clamp(p + a speed) -
    /// t|` per action (Stay, Left, Right) bounded apart, when `p - t` lies in `gap` and `p` in
    /// `paddle`. Without the clamp, `p + step - t` is the gap moved by the step (widened by the
    /// two `f32` roundings the oracle adds); where the clamp may act, the clamped position lies
    /// between `p` and `p + step`, so its distance lies between theirs.
    fn relative_distances(config: &PongConfig, gap: [f64; 2], paddle: [f32; 2]) -> [[f64; 2]; 3] {
        let (lo, hi) = config.paddle_range();
        let e = rounding(config);
        PREFERENCE.map(|a| {
            let step32 = a.direction() * config.paddle_speed;
            let step = f64::from(step32);
            let clamps = paddle[0] + step32 < lo || paddle[1] + step32 > hi;
            let (mut low, mut high) = (gap[0] + step, gap[1] + step);
            if clamps {
                (low, high) = (low.min(gap[0]), high.max(gap[1]));
            }
            magnitude(low - e, high + e)
        })
    }

    #[test]
    fn every_action_move_toward_takes_over_a_box_is_allowed() {
        let config = PongConfig::default();
        let (lo, hi) = config.paddle_range();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..2_000 {
            let width = 10f32.powi(-rng.random_range(1..4));
            let p0 = lo + (hi - lo) * rng.random::<f32>();
            let t0 = config.width * rng.random::<f32>();
            let paddle = [p0, (p0 + width * rng.random::<f32>()).min(hi)];
            let target = [t0, (t0 + width * rng.random::<f32>()).min(config.width)];
            let allowed = actions(&config, paddle, target);
            for _ in 0..50 {
                let p = (paddle[0] + (paddle[1] - paddle[0]) * rng.random::<f32>())
                    .clamp(paddle[0], paddle[1]);
                let t = (target[0] + (target[1] - target[0]) * rng.random::<f32>())
                    .clamp(target[0], target[1]);
                let a = move_toward(&config, p, t);
                assert!(allowed.contains(a), "{a:?} at p {p} t {t} not in {allowed:?}");
            }
            // A single point allows exactly the action taken.
            let a = move_toward(&config, p0, t0);
            assert_eq!(actions(&config, [p0, p0], [t0, t0]), ActionSet::EMPTY.with(a));
            // By the gap alone (the relational method): the set holds the action taken, clamp
            // or no clamp, and is that action alone where no tie is near.
            let p = paddle[1];
            let gap = f64::from(p) - f64::from(t0);
            let d = relative_distances(&config, [gap, gap], [p, p]);
            let by_gap = nearest(d);
            let a = move_toward(&config, p, t0);
            assert!(by_gap.contains(a), "{a:?} at p {p} t {t0} not in {by_gap:?}");
            let ties = [0.0, 1.0, -1.0].map(|k| (gap + k * f64::from(config.paddle_speed)).abs());
            let near_tie = (0..3).any(|i| (0..i).any(|j| (ties[i] - ties[j]).abs() < 1e-5));
            let clamps = p - config.paddle_speed < lo || p + config.paddle_speed > hi;
            if !near_tie && !clamps {
                assert_eq!(by_gap, ActionSet::EMPTY.with(a), "p {p} t {t0}");
            }
        }
    }

    /// Over a span of offsets, the joint bound allows every action taken at its points, never
    /// more than the distances bounded apart, and a single action on spans away from the
    /// switching points.
    #[test]
    fn the_joint_bound_over_offsets_allows_every_action_taken_and_no_more() {
        let config = PongConfig::default();
        let (lo, hi) = config.paddle_range();
        let s = config.paddle_speed;
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let mut single = 0;
        for _ in 0..3_000 {
            // The landing point, and the oracle's target within the range.
            let x = config.width * rng.random::<f32>();
            let t = x.clamp(lo, hi);
            let width = 10f32.powi(-rng.random_range(1..4));
            let p0 = lo + (hi - lo) * rng.random::<f32>();
            let paddle = [p0, (p0 + width * rng.random::<f32>()).min(hi)];
            // Half the cases at an end of the range, where the clamp acts.
            let paddle = match rng.random_range(0..4) {
                0 => [lo, paddle[1]],
                1 => [paddle[0], hi],
                _ => paddle,
            };
            let by =
                |v: f32| [f64::from(paddle[0]) - f64::from(v), f64::from(paddle[1]) - f64::from(v)];
            let (joint, ends) = relative_actions(&config, by(x), paddle, [x, x]);
            let apart = nearest(relative_distances(&config, by(t), paddle));
            assert!(joint.is_subset(apart), "{joint:?} beyond {apart:?} at x {x} on {paddle:?}");
            let at_end = |p: f32| ends.iter().flatten().any(|w| w[0] <= p && p <= w[1]);
            for k in 0..50 {
                let p = (paddle[0] + (paddle[1] - paddle[0]) * rng.random::<f32>())
                    .clamp(paddle[0], paddle[1]);
                // The ends of the span too, where the walls are.
                let p = [paddle[0], paddle[1]].get(k).copied().unwrap_or(p);
                let a = move_toward(&config, p, x);
                let allowed = joint.contains(a) || (a == Action::Stay && at_end(p));
                assert!(allowed, "{a:?} at p {p} x {x} not in {joint:?} or {ends:?}");
            }
            let clamps = paddle[0] - s < lo || paddle[1] + s > hi;
            let h = f64::from(s) / 2.0;
            let g = by(t);
            let switch = |v: f64| (g[0]..=g[1]).contains(&v);
            if !clamps && !switch(h) && !switch(-h) {
                assert_eq!(joint.len(), 1, "{joint:?} on {g:?}");
                single += 1;
            }
        }
        assert!(single > 100, "{single} spans away from the switching points");
    }

    /// A ball landing beyond an end of the range: every position short of that end moves
    /// toward it and only the end itself stands still, in the bound and in the controller,
    /// however close to the end the paddle is.
    #[test]
    fn beyond_an_end_the_paddle_goes_all_the_way_to_it() {
        let config = PongConfig::default();
        let (lo, hi) = config.paddle_range();
        for (end, toward, x) in [(hi, Action::Right, config.width), (lo, Action::Left, 0.0)] {
            let mut near = end;
            for _ in 0..64 {
                near = if end == hi { near.next_down() } else { near.next_up() };
                assert_eq!(move_toward(&config, near, x), toward, "at {near}");
            }
            assert_eq!(move_toward(&config, end, x), Action::Stay);
            let paddle = if end == hi { [near, end] } else { [end, near] };
            let offset = paddle.map(|p| f64::from(p) - f64::from(x));
            let (joint, ends) = relative_actions(&config, offset, paddle, [x, x]);
            assert_eq!(joint, ActionSet::EMPTY.with(toward));
            let still = if end == hi { ends[1] } else { ends[0] };
            assert_eq!(still, Some([end, end]));
            assert_eq!(ends.iter().flatten().count(), 1);
        }
    }
}
