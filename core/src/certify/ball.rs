//! The ball over a box of serves, tick by tick, in the simulator's own `f32` arithmetic.
//!
//! The ball never depends on the paddle, so one *tube* per box serves every paddle branch.
//! `y` depends on `vy` alone; [`landing_bands`] cuts the `vy` range where the landing tick
//! changes, so every box of a band lands on one tick. `(x, vx)` is a list of [`Piece`]s: a
//! box of the pair whose corners bound it exactly, by the monotonicity of rounding; a piece
//! that may reach a wall on this tick is cut into the parts that reflect and the part that
//! does not, each keeping only the velocities that can lead there.

use crate::pong::PongConfig;

use super::{first_true, last_true, ServeBox};

/// A closed box of ball `x` and `vx` values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Piece {
    /// `[lowest, highest]` ball `x`.
    pub x: [f32; 2],
    /// `[lowest, highest]` ball `vx`.
    pub vx: [f32; 2],
    /// The reflections so far as an affine map of the unreflected real path `u = x0 + k vx`:
    /// `x = sign u + shift` up to rounding, and `vx = sign * serve vx` exactly.
    pub sign: f32,
    /// See `sign`.
    pub shift: f32,
}

/// The ball over a box of serves, from the serve (tick 0) to the landing tick.
#[derive(Clone, Debug, PartialEq)]
pub struct Tube {
    /// The tick on which every serve of the box reaches `y <= 0`.
    pub landing_tick: usize,
    /// `pieces[k]`: where the ball may be after `k` ticks, `0..=landing_tick`.
    pub pieces: Vec<Vec<Piece>>,
    /// `y[k]`: `[lowest, highest]` ball `y` after `k` ticks.
    pub y: Vec<[f32; 2]>,
    /// The serve's `vy` range.
    pub vy: [f32; 2],
}

/// `y` after each tick of a serve with vertical speed `vy`, up to and including the first tick
/// at or below the bottom line (the simulator's `y += vy`), or `None` past `max_steps`.
pub fn heights(config: &PongConfig, vy: f32) -> Option<Vec<f32>> {
    let mut y = config.height;
    let mut out = vec![y];
    for _ in 0..config.max_steps {
        y += vy;
        out.push(y);
        if y <= 0.0 {
            return Some(out);
        }
    }
    None
}

/// The landing tick of a serve with vertical speed `vy`.
pub fn landing_tick(config: &PongConfig, vy: f32) -> Option<usize> {
    heights(config, vy).map(|h| h.len() - 1)
}

/// The `vy` range `[lo, hi]` cut into bands `(tick, [vy_lo, vy_hi])` of one landing tick each
/// (faster serves first), adjacent bands one `f32` apart. The landing tick falls as `vy`
/// falls (monotone rounding), so each band is found by bisection.
pub fn landing_bands(config: &PongConfig, lo: f32, hi: f32) -> Vec<(usize, [f32; 2])> {
    let mut bands = Vec::new();
    let mut start = lo;
    while let Some(tick) = landing_tick(config, start) {
        let same = |v: f32| landing_tick(config, v).is_some_and(|t| t <= tick);
        let end = last_true(start, hi, same).unwrap_or(start);
        bands.push((tick, [start, end]));
        if end >= hi {
            break;
        }
        start = super::from_ordered(super::ordered(end) + 1);
    }
    bands
}

/// `region` cut along `vy` into its landing bands: `(tick, box)`, faster serves first.
pub fn band_boxes(config: &PongConfig, region: &ServeBox) -> Vec<(usize, ServeBox)> {
    landing_bands(config, region.lo[2], region.hi[2])
        .into_iter()
        .map(|(tick, [lo, hi])| {
            let mut b = *region;
            (b.lo[2], b.hi[2]) = (lo, hi);
            (tick, b)
        })
        .collect()
}

impl Tube {
    /// The ball over `serves`, whose `vy` range must lie in one landing band; `None` if it does
    /// not or a serve would be truncated.
    pub fn new(config: &PongConfig, serves: &ServeBox) -> Option<Tube> {
        let vy = [serves.lo[2], serves.hi[2]];
        let low = heights(config, vy[0])?;
        let high = heights(config, vy[1])?;
        if low.len() != high.len() {
            return None;
        }
        let landing_tick = low.len() - 1;
        let y = low.iter().zip(&high).map(|(&a, &b)| [a, b]).collect();
        let mut pieces = Vec::with_capacity(landing_tick + 1);
        let mut current = vec![Piece {
            x: [serves.lo[0], serves.hi[0]],
            vx: [serves.lo[1], serves.hi[1]],
            sign: 1.0,
            shift: 0.0,
        }];
        pieces.push(current.clone());
        for _ in 0..landing_tick {
            let mut next = Vec::with_capacity(current.len() + 1);
            for piece in &current {
                step_piece(config, piece, &mut next);
            }
            current = next;
            pieces.push(current.clone());
        }
        Some(Tube { landing_tick, pieces, y, vy })
    }

    /// Hull of the ball's `x` on the landing tick.
    pub fn landing_x(&self) -> [f32; 2] {
        hull_x(&self.pieces[self.landing_tick])
    }
}

/// The smallest interval holding every piece's `x`.
pub fn hull_x(pieces: &[Piece]) -> [f32; 2] {
    pieces
        .iter()
        .fold([f32::INFINITY, f32::NEG_INFINITY], |[lo, hi], p| [lo.min(p.x[0]), hi.max(p.x[1])])
}

/// One tick of the ball over `piece`, appending the resulting pieces (one to three).
fn step_piece(config: &PongConfig, piece: &Piece, out: &mut Vec<Piece>) {
    let w = config.width;
    let [xl, xh] = piece.x;
    let [vl, vh] = piece.vx;
    let moved = |x: f32, v: f32| x + v;
    // Left wall: x + v < 0 for some x of the piece iff fl(xl + v) < 0 (monotone in x), which
    // holds on a prefix of the velocities.
    if let Some(v_top) = last_true(vl, vh, |v| moved(xl, v) < 0.0) {
        let lowest = moved(xl, vl);
        let highest = moved(xh, v_top).min(0.0);
        // Mirrored: x = -x', vx = -vx.
        out.push(Piece {
            x: [-highest, -lowest],
            vx: [-v_top, -vl],
            sign: -piece.sign,
            shift: -piece.shift,
        });
    }
    // Right wall: x + v > w for some x iff fl(xh + v) > w, a suffix of the velocities.
    if let Some(v_bottom) = first_true(vl, vh, |v| moved(xh, v) > w) {
        let highest = moved(xh, vh);
        let lowest = moved(xl, v_bottom).max(w);
        // x = 2w - x' (exact here: Sterbenz), decreasing in x'.
        let double = 2.0 * w;
        out.push(Piece {
            x: [double - highest, double - lowest],
            vx: [-vh, -v_bottom],
            sign: -piece.sign,
            shift: double - piece.shift,
        });
    }
    // No reflection: 0 <= fl(x + v) <= w for some x, velocities between the two cuts.
    let from = first_true(vl, vh, |v| moved(xh, v) >= 0.0);
    let to = last_true(vl, vh, |v| moved(xl, v) <= w);
    if let (Some(a), Some(b)) = (from, to) {
        if a <= b {
            let lowest = moved(xl, a).max(0.0);
            let highest = moved(xh, b).min(w);
            if lowest <= highest {
                out.push(Piece { x: [lowest, highest], vx: [a, b], ..*piece });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pong::{advance, Action};

    #[test]
    fn bands_tile_the_vy_range_and_each_lands_on_one_tick() {
        let config = PongConfig::default();
        let (lo, hi) = (-config.ball_speed_y_max, -config.ball_speed_y_min);
        let bands = landing_bands(&config, lo, hi);
        assert_eq!(bands.first().map(|b| b.1[0]), Some(lo));
        assert_eq!(bands.last().map(|b| b.1[1]), Some(hi));
        for pair in bands.windows(2) {
            assert_eq!(
                super::super::ordered(pair[0].1[1]) + 1,
                super::super::ordered(pair[1].1[0])
            );
            assert!(pair[0].0 < pair[1].0, "faster serves land sooner");
        }
        for (tick, [a, b]) in &bands {
            assert_eq!(landing_tick(&config, *a), Some(*tick));
            assert_eq!(landing_tick(&config, *b), Some(*tick));
        }
    }

    #[test]
    fn every_serve_of_a_box_stays_inside_its_tube() {
        let config = PongConfig::default();
        let bands = landing_bands(&config, -0.02, -0.0125);
        let (tick, [vl, vh]) = bands[bands.len() / 2];
        // Near the walls, so pieces are cut.
        for (x0, vx) in [(0.9, 0.025), (0.06, -0.029), (0.5, 0.0), (0.93, 0.011)] {
            let serves = ServeBox { lo: [x0, vx, vl, 0.5], hi: [x0 + 0.01, vx + 0.001, vh, 0.5] };
            let tube = Tube::new(&config, &serves).unwrap();
            assert_eq!(tube.landing_tick, tick);
            for i in 0..=20 {
                for j in 0..=20 {
                    let serve = [
                        x0 + 0.01 * i as f32 / 20.0,
                        vx + 0.001 * j as f32 / 20.0,
                        if (i + j) % 2 == 0 { vl } else { vh },
                        0.5,
                    ];
                    if !serves.contains(&serve) {
                        continue;
                    }
                    let mut state = super::super::serve_state(&config, &serve);
                    for k in 0..=tick {
                        // Inside a piece whose reflection map it follows, within the rounding
                        // the relational method allows.
                        let inside = tube.pieces[k].iter().any(|p| {
                            let path = f64::from(p.sign)
                                * (f64::from(serve[0]) + k as f64 * f64::from(serve[1]))
                                + f64::from(p.shift);
                            let error = k as f64 * (1.0 + 0.03) / 16_777_216.0;
                            (p.x[0]..=p.x[1]).contains(&state.ball_x)
                                && (p.vx[0]..=p.vx[1]).contains(&state.ball_vx)
                                && state.ball_vx == p.sign * serve[1]
                                && (f64::from(state.ball_x) - path).abs() <= error
                        });
                        assert!(inside, "serve {serve:?} tick {k}: {state:?} outside the tube");
                        assert!((tube.y[k][0]..=tube.y[k][1]).contains(&state.ball_y));
                        if k < tick {
                            assert!(state.ball_y > 0.0);
                            advance(&config, &mut state, Action::Stay);
                        }
                    }
                    assert!(state.ball_y <= 0.0);
                }
            }
        }
    }
}
