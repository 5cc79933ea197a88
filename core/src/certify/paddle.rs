//! The paddle over a box of serves: a union of disjoint closed intervals of `f32` positions.
//!
//! The paddle moves on a lattice of `paddle_speed` steps from its start and is clamped; its
//! position after an action is `clamp(p + d * paddle_speed)` in `f32`, monotone in `p`, so an
//! interval's image is exactly the interval of its ends' images. Intervals that overlap after a
//! tick merge into their hull.

use crate::pong::{reaches, Action, PongConfig};

/// A closed interval `[lo, hi]` of paddle positions.
pub type Span = [f32; 2];

/// The positions of the paddle after `action` from anywhere in `span`, as the simulator
/// computes them.
pub fn moved(config: &PongConfig, span: Span, action: Action) -> Span {
    let (lo, hi) = config.paddle_range();
    let step = action.direction() * config.paddle_speed;
    [(span[0] + step).clamp(lo, hi), (span[1] + step).clamp(lo, hi)]
}

/// Sorts `spans` and merges every two that overlap or touch (no `f32` between them), in place.
/// Then any run of consecutive `f32` positions inside the union lies inside one span, which
/// makes the reachable set monotone in the box: a sub-box's spans each lie in one of its box's.
pub fn normalise(spans: &mut Vec<Span>) {
    spans.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let mut merged: Vec<Span> = Vec::with_capacity(spans.len());
    for &s in spans.iter() {
        match merged.last_mut() {
            Some(last) if s[0] <= last[1].next_up() => last[1] = last[1].max(s[1]),
            _ => merged.push(s),
        }
    }
    *spans = merged;
}

/// Whether every ball position in `ball` (an interval) and every paddle position in `span`
/// meet by [`reaches`]. `fl(x - p)` is monotone in both; a paddle at the end of its range is
/// checked apart because it also reaches the wall beyond.
pub fn lands_on(config: &PongConfig, ball: [f32; 2], span: Span) -> bool {
    let (lo, hi) = config.paddle_range();
    let half = config.catch_half_width();
    let within = |p: Span| ball[1] - p[0] <= half && ball[0] - p[1] >= -half;
    let mut inner = span;
    if span[1] >= hi {
        if !(reaches(config, ball[0], hi) && reaches(config, ball[1], hi)) {
            return false;
        }
        if span[0] >= hi {
            return true;
        }
        inner[1] = below(hi);
    }
    if span[0] <= lo {
        if !(reaches(config, ball[0], lo) && reaches(config, ball[1], lo)) {
            return false;
        }
        if inner[1] <= lo {
            return true;
        }
        inner[0] = above(lo);
    }
    within(inner)
}

/// The next `f32` toward negative infinity (for finite positive `x`).
fn below(x: f32) -> f32 {
    super::from_ordered(super::ordered(x) - 1)
}

/// The next `f32` toward positive infinity (for finite `x`).
fn above(x: f32) -> f32 {
    super::from_ordered(super::ordered(x) + 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn landing_check_agrees_with_the_rule_on_every_pair_of_a_grid() {
        let config = PongConfig::default();
        let (lo, hi) = config.paddle_range();
        let near = |x: f32, k: i32| {
            super::super::from_ordered((super::super::ordered(x) as i64 + k as i64) as u32)
        };
        let balls: Vec<f32> = [0.0, 0.049, 0.1, 0.5, 0.9, 0.95, 1.0]
            .iter()
            .flat_map(|&x: &f32| (-3..=3).map(move |k| near(x, k)))
            .filter(|x| (0.0..=1.0).contains(x))
            .collect();
        let paddles: Vec<f32> = [lo, 0.1, 0.5, 0.9, hi]
            .iter()
            .flat_map(|&p: &f32| (-3..=3).map(move |k| near(p, k)))
            .filter(|p| (lo..=hi).contains(p))
            .collect();
        for (i, &b0) in balls.iter().enumerate() {
            for &b1 in &balls[i..] {
                for (j, &p0) in paddles.iter().enumerate() {
                    for &p1 in &paddles[j..] {
                        let all = balls.iter().filter(|b| (b0..=b1).contains(b)).all(|&b| {
                            paddles
                                .iter()
                                .filter(|p| (p0..=p1).contains(p))
                                .all(|&p| reaches(&config, b, p))
                        });
                        if lands_on(&config, [b0, b1], [p0, p1]) {
                            assert!(all, "ball {b0}..{b1}, paddle {p0}..{p1}");
                        }
                        if b0 == b1 && p0 == p1 {
                            assert_eq!(lands_on(&config, [b0, b1], [p0, p1]), all);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn merging_keeps_every_position_and_disjoint_spans_apart() {
        let mut spans = vec![[0.3, 0.4], [0.1, 0.2], [0.35, 0.5], [0.2, 0.25], [0.7, 0.7]];
        normalise(&mut spans);
        assert_eq!(spans, vec![[0.1, 0.25], [0.3, 0.5], [0.7, 0.7]]);
    }
}
