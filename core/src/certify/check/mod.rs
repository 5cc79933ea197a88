//! The independent checker of a certificate. It shares no bound code with the prover: the
//! ball, the paddle and the network are bounded again here, deliberately plainly, with interval
//! arithmetic whose every `f64` operation is rounded outward (`next_down` / `next_up`).
//!
//! It checks that the subject is the one certified; that the boxes tile the serve space
//! (a guillotine partition, rebuilt cut by cut); that on every certified box, tick by tick,
//! every action the controller can take lies in the recorded evidence and every reachable
//! paddle position meets every ball position on landing; that every failing box's serve lies
//! in it and is missed when replayed; and that the header's counts and fractions are the boxes'.

use crate::controllers::move_toward;
use crate::policy::Policy;
use crate::pong::{Action, Outcome, PongConfig};

use super::cert::{narrow, policy_id, tally, Certificate, SubjectId};
use super::prove::Subject;
use super::search::Status;
use super::{ActionSet, ServeBox, ServeSpace};

/// Most paddle intervals the checker follows on one tick before it refuses the box.
const MAX_INTERVALS: usize = 4096;

mod relational;

/// What the checker found wrong (the first flaw).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum Flaw {
    /// The certificate is about another controller.
    #[error("the certificate is for {certified}, not for {given}")]
    WrongSubject {
        /// Certified.
        certified: String,
        /// Given to the checker.
        given: String,
    },
    /// The header's serve space is not the game's.
    #[error("the serve space in the header is not the serve space of its game, or its region lies outside it")]
    WrongSpace,
    /// The game configuration is not valid.
    #[error("the game in the header is invalid: {0}")]
    BadGame(String),
    /// The boxes do not tile the serve space.
    #[error("the boxes do not tile the serve space: {0}")]
    NotATiling(String),
    /// A certified box does not check.
    #[error("box {index} (line {line}) is labelled certified but {reason}")]
    NotCertified {
        /// 0-based box index.
        index: usize,
        /// Line in the file.
        line: usize,
        /// What fails.
        reason: String,
    },
    /// A failing box's serve is not in it or is returned.
    #[error("box {index} (line {line}) is labelled failing but {reason}")]
    NotFailing {
        /// 0-based box index.
        index: usize,
        /// Line in the file.
        line: usize,
        /// What fails.
        reason: String,
    },
    /// The header's totals are not the boxes'.
    #[error("the header says {claimed} but the boxes give {actual}")]
    WrongTotals {
        /// In the header.
        claimed: String,
        /// Recomputed.
        actual: String,
    },
}

/// What a successful check covered.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CheckReport {
    /// Boxes checked.
    pub boxes: u64,
    /// Certified boxes re-proved.
    pub certified: u64,
    /// Failing serves replayed as misses.
    pub failing: u64,
    /// Open boxes.
    pub open: u64,
    /// Certified fraction of the region's volume.
    pub certified_fraction: f64,
    /// Whether the region is the whole serve space.
    pub whole_serve_space: bool,
}

/// The controller the checker bounds.
pub enum Checked<'a> {
    /// A network policy.
    Policy(&'a Policy),
    /// The oracle.
    Oracle,
}

/// Checks `cert` for `subject`.
pub fn check(cert: &Certificate, subject: &Checked<'_>) -> Result<CheckReport, Flaw> {
    let config = &cert.header.game;
    config.validate().map_err(|e| Flaw::BadGame(e.to_string()))?;
    let resolution = cert.header.method.options.paddle_resolution;
    if !(resolution.is_finite() && resolution >= config.paddle_speed / 1024.0) {
        return Err(Flaw::BadGame(format!(
            "the method's paddle resolution {resolution} is not a width of at least paddle_speed / 1024"
        )));
    }
    let given = match subject {
        Checked::Policy(p) => policy_id(p),
        Checked::Oracle => SubjectId::Oracle,
    };
    if given != cert.header.subject {
        return Err(Flaw::WrongSubject {
            certified: describe(&cert.header.subject),
            given: describe(&given),
        });
    }
    let space = ServeSpace::of(config);
    let exact =
        |w: &super::cert::WireBox| w.lo.iter().chain(&w.hi).all(|&v| super::cert::is_f32(v));
    let (wire, region) = (&cert.header.serve_space, &cert.header.region);
    if !exact(wire) || !exact(region) || narrow(&wire.lo, &wire.hi) != space.bounds {
        return Err(Flaw::WrongSpace);
    }
    let region = narrow(&region.lo, &region.hi);
    if !space.bounds.encloses(&region) {
        return Err(Flaw::WrongSpace);
    }
    let boxes: Vec<ServeBox> = cert.boxes.iter().map(|b| narrow(&b.lo, &b.hi)).collect();
    tiling(&region, &boxes)?;
    let net = match subject {
        Checked::Policy(p) => Some(IntervalNet::new(p)),
        Checked::Oracle => None,
    };
    let replayer = match subject {
        Checked::Policy(p) => Subject::policy((*p).clone()),
        Checked::Oracle => Subject::Oracle,
    };
    let one = |index: usize| -> Result<(), Flaw> {
        let (line, serves) = (&cert.boxes[index], &boxes[index]);
        let at = index + 2;
        match line.status {
            Status::Certified => {
                let evidence = evidence(line.ticks, line.actions.as_deref()).ok_or_else(|| {
                    Flaw::NotCertified {
                        index,
                        line: at,
                        reason: "it has no valid evidence".into(),
                    }
                })?;
                let resolution = cert.header.method.options.paddle_resolution;
                if cert.header.method.options.relational {
                    let anchor = line
                        .anchor
                        .filter(|a| a.iter().all(|&v| super::cert::is_f32(v)))
                        .ok_or_else(|| Flaw::NotCertified {
                            index,
                            line: at,
                            reason: "it records no landing map for its relative spans".into(),
                        })?;
                    relational::reprove(
                        config,
                        resolution,
                        serves,
                        net.as_ref(),
                        &evidence,
                        anchor.map(|v| v as f32),
                    )
                } else {
                    reprove(config, resolution, serves, net.as_ref(), &evidence)
                }
                .map_err(|reason| Flaw::NotCertified {
                    index,
                    line: at,
                    reason,
                })?;
            }
            Status::Failing => {
                let serve = line.serve.map(|s| s.map(|v| v as f32)).ok_or_else(|| {
                    Flaw::NotFailing { index, line: at, reason: "it records no serve".into() }
                })?;
                if !serves.contains(&serve) {
                    return Err(Flaw::NotFailing {
                        index,
                        line: at,
                        reason: format!("its serve {serve:?} lies outside it"),
                    });
                }
                let outcome = replayer.replay(config, &serve);
                if outcome != Outcome::Missed {
                    return Err(Flaw::NotFailing {
                        index,
                        line: at,
                        reason: format!("its serve {serve:?} is {outcome:?} when replayed"),
                    });
                }
            }
            Status::Open => {}
        }
        Ok(())
    };
    // Boxes are independent: every core checks a share; the first flaw by box order is reported.
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let next = std::sync::atomic::AtomicUsize::new(0);
    let flaws = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| loop {
                let index = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if index >= boxes.len() {
                    return;
                }
                if let Err(flaw) = one(index) {
                    flaws.lock().unwrap_or_else(|e| e.into_inner()).push((index, flaw));
                    next.store(boxes.len(), std::sync::atomic::Ordering::Relaxed);
                }
            });
        }
    });
    let mut flaws = flaws.into_inner().unwrap_or_else(|e| e.into_inner());
    flaws.sort_by_key(|(index, _)| *index);
    if let Some((_, flaw)) = flaws.into_iter().next() {
        return Err(flaw);
    }
    let (counts, fractions) = tally(&region, boxes.iter().zip(cert.boxes.iter().map(|b| b.status)));
    if counts != cert.header.counts {
        return Err(Flaw::WrongTotals {
            claimed: format!("{:?}", cert.header.counts),
            actual: format!("{counts:?}"),
        });
    }
    let h = &cert.header.fractions;
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9;
    if !(close(h.certified, fractions.certified)
        && close(h.failing, fractions.failing)
        && close(h.open, fractions.open))
    {
        return Err(Flaw::WrongTotals {
            claimed: format!("{h:?}"),
            actual: format!("{fractions:?}"),
        });
    }
    Ok(CheckReport {
        boxes: counts.total(),
        certified: counts.certified,
        failing: counts.failing,
        open: counts.open,
        certified_fraction: fractions.certified,
        whole_serve_space: region == space.bounds,
    })
}

fn describe(id: &SubjectId) -> String {
    match id {
        SubjectId::Policy { sha256, .. } => format!("the policy with SHA-256 {sha256}"),
        SubjectId::Oracle => "the oracle".into(),
    }
}

/// The recorded landing tick and action sets, if well formed.
fn evidence(ticks: Option<usize>, actions: Option<&str>) -> Option<Vec<ActionSet>> {
    let sets: Option<Vec<ActionSet>> = actions?.chars().map(ActionSet::from_digit).collect();
    sets.filter(|s| Some(s.len()) == ticks)
}

/// Checks that `boxes` hold every `f32` point of `region` once, by finding, recursively, a cut
/// that no box crosses.
pub(crate) fn tiling(region: &ServeBox, boxes: &[ServeBox]) -> Result<(), Flaw> {
    for b in boxes {
        if !(0..4).all(|d| b.lo[d] <= b.hi[d]) || !region.encloses(b) {
            return Err(Flaw::NotATiling(format!("box {b:?} is empty or outside the serve space")));
        }
    }
    let mut indices: Vec<usize> = (0..boxes.len()).collect();
    let mut pending = vec![(*region, 0usize, indices.len())];
    // Each pending region owns indices[start..end].
    while let Some((region, start, end)) = pending.pop() {
        let ids = &mut indices[start..end];
        if ids.is_empty() {
            return Err(Flaw::NotATiling(format!("nothing covers {region:?}")));
        }
        if ids.len() == 1 {
            if boxes[ids[0]] != region {
                return Err(Flaw::NotATiling(format!(
                    "box {:?} does not fill its part {region:?}",
                    boxes[ids[0]]
                )));
            }
            continue;
        }
        // A cut along d: sorted by lower end, the boxes so far all end at or before the next
        // one starts.
        let cut = (0..4).find_map(|d| {
            let mut order: Vec<usize> = ids.to_vec();
            order.sort_by(|&i, &j| boxes[i].lo[d].total_cmp(&boxes[j].lo[d]));
            let mut reach = f32::NEG_INFINITY;
            for pair in order.windows(2) {
                reach = reach.max(boxes[pair[0]].hi[d]);
                let next = boxes[pair[1]].lo[d];
                if reach < next && region.lo[d] <= reach && reach < region.hi[d] {
                    return Some((d, reach));
                }
            }
            None
        });
        let Some((d, c)) = cut else {
            return Err(Flaw::NotATiling(format!(
                "the boxes in {region:?} overlap or leave a gap"
            )));
        };
        ids.sort_by_key(|&i| boxes[i].hi[d] > c);
        let left = ids.iter().filter(|&&i| boxes[i].hi[d] <= c).count();
        let (mut a, mut b) = (region, region);
        a.hi[d] = c;
        b.lo[d] = c.next_up();
        pending.push((a, start, start + left));
        pending.push((b, start + left, end));
    }
    Ok(())
}

/// `[lo, hi]` in `f64`.
type Iv = [f64; 2];

fn down(x: f64) -> f64 {
    x.next_down()
}
fn up(x: f64) -> f64 {
    x.next_up()
}

/// The network, bounded with outward-rounded intervals.
struct IntervalNet {
    offset: Vec<f32>,
    scale: Vec<f32>,
    /// (weights row-major (outputs, inputs), biases) per layer.
    layers: Vec<(Vec<f64>, Vec<f64>, usize)>,
    /// For each pair of outputs `a < b`: `(a, b, w_a - w_b, b_a - b_b)`, each difference exact
    /// to negate (`f64` subtraction is), so one pair's bound gives both orders.
    differences: Vec<(usize, usize, Vec<f64>, f64)>,
    /// The layers, and the differences as one, transposed for the relational pass.
    columns: Vec<relational::Columns>,
    difference_columns: relational::Columns,
}

impl IntervalNet {
    fn new(policy: &Policy) -> IntervalNet {
        let net = &policy.net;
        let layers: Vec<(Vec<f64>, Vec<f64>, usize)> = net
            .layers()
            .iter()
            .map(|l| {
                (
                    l.weights.iter().map(|&w| f64::from(w)).collect(),
                    l.bias.iter().map(|&b| f64::from(b)).collect(),
                    l.weights.ncols(),
                )
            })
            .collect();
        let mut differences = Vec::new();
        if let Some((w, b, n)) = layers.last() {
            let row = |j: usize| &w[j * n..(j + 1) * n];
            for a in 0..b.len() {
                for other in a + 1..b.len() {
                    let diff: Vec<f64> =
                        row(a).iter().zip(row(other)).map(|(x, y)| x - y).collect();
                    differences.push((a, other, diff, b[a] - b[other]));
                }
            }
        }
        let columns = layers.iter().map(|(w, b, n)| relational::Columns::of(w, b, *n)).collect();
        let (rows, biases): (Vec<f64>, Vec<f64>) = (
            differences.iter().flat_map(|d| d.2.iter().copied()).collect(),
            differences.iter().map(|d| d.3).collect(),
        );
        let inputs = layers.last().map_or(0, |l| l.2);
        IntervalNet {
            columns,
            difference_columns: relational::Columns::of(&rows, &biases, inputs),
            offset: net.input_offset().to_vec(),
            scale: net.input_scale().to_vec(),
            layers,
            differences,
        }
    }

    /// Enclosure of `b + w . h` over boxes `h`, and a bound of the computed `f32` value's
    /// rounding error `gamma(n + 1) (|b| + sum |w| |h|) + (n + 1) 2^-149`.
    fn neuron(w: &[f64], b: f64, h: &[Iv]) -> (Iv, f64) {
        let (mut lo, mut hi, mut mag) = (b, b, b.abs());
        for (&wk, hk) in w.iter().zip(h) {
            let (p, q) = (wk * hk[0], wk * hk[1]);
            lo = down(lo + down(p.min(q)));
            hi = up(hi + up(p.max(q)));
            mag = up(mag + up(wk.abs() * hk[0].abs().max(hk[1].abs())));
        }
        let n = w.len() + 1;
        let u = 1.0 / 16_777_216.0;
        let gamma = up(up(n as f64 * u) / down(1.0 - up(n as f64 * u)));
        let error = up(up(gamma * mag) + n as f64 * 1.401_298_464_324_817e-45);
        ([lo, hi], error)
    }

    fn actions(&self, lo: &[f32; 5], hi: &[f32; 5]) -> ActionSet {
        let mut h: Vec<Iv> = (0..5)
            .map(|d| {
                let a = (lo[d] - self.offset[d]) * self.scale[d];
                let b = (hi[d] - self.offset[d]) * self.scale[d];
                [f64::from(a.min(b)), f64::from(a.max(b))]
            })
            .collect();
        let last = self.layers.len() - 1;
        for (w, b, n) in &self.layers[..last] {
            if h.iter().any(|v| !(v[1].abs() < 1e37 && v[0].abs() < 1e37)) {
                // Beyond here the f32 pass may overflow: nothing can be excluded.
                return ActionSet::ALL;
            }
            h = b
                .iter()
                .enumerate()
                .map(|(j, &bj)| {
                    let ([l, u], e) = Self::neuron(&w[j * n..(j + 1) * n], bj, &h);
                    // Kept as is when huge: the check below then gives up on the box.
                    let size = l.abs().max(u.abs()) + e;
                    if size.is_nan() || size >= 1e37 {
                        return [f64::INFINITY, f64::INFINITY];
                    }
                    [down(l - e).max(0.0), up(u + e).max(0.0)]
                })
                .collect();
        }
        if h.iter().any(|v| !(v[1].abs() < 1e37 && v[0].abs() < 1e37)) {
            return ActionSet::ALL;
        }
        let (w, b, n) = &self.layers[last];
        let row = |j: usize| &w[j * n..(j + 1) * n];
        let errors: Vec<f64> = (0..b.len()).map(|j| Self::neuron(row(j), b[j], &h).1).collect();
        let mut possible = ActionSet::ALL;
        for (a, other, diff, bias) in &self.differences {
            let (a, other) = (*a, *other);
            // Outward rounding is sign-symmetric: `other - a` encloses as this one negated.
            let ([l, u], _) = Self::neuron(diff, *bias, &h);
            // `a` below `other` loses ties to it only where it is strictly smaller.
            if up(up(u + errors[a]) + errors[other]) < 0.0 {
                possible.0 &= !(1 << a);
            }
            if up(up(-l + errors[other]) + errors[a]) <= 0.0 {
                possible.0 &= !(1 << other);
            }
        }
        possible
    }
}

/// One `(x, vx)` box of the ball.
#[derive(Clone, Copy, Debug)]
struct Ball {
    x: [f32; 2],
    v: [f32; 2],
    /// `x = sign (x0 + k vx) + shift` up to rounding, `v = sign * serve vx`.
    sign: f32,
    shift: f32,
}

/// Last `v` of `[a, b]` with `p(v)` (p true on a prefix), by bisection over `f32` order.
fn prefix_end(a: f32, b: f32, p: &dyn Fn(f32) -> bool) -> Option<f32> {
    let key = |x: f32| -> i64 {
        let bits = x.to_bits() as i32;
        if bits < 0 {
            -(i64::from(bits & 0x7fff_ffff)) - 1
        } else {
            i64::from(bits)
        }
    };
    let value = |k: i64| -> f32 {
        if k < 0 {
            f32::from_bits(((-(k + 1)) as u32) | 0x8000_0000)
        } else {
            f32::from_bits(k as u32)
        }
    };
    if !p(a) {
        return None;
    }
    let (mut yes, mut no) = (key(a), key(b) + 1);
    while no - yes > 1 {
        let mid = yes + (no - yes) / 2;
        if p(value(mid)) {
            yes = mid;
        } else {
            no = mid;
        }
    }
    Some(value(yes))
}

/// The balls after one tick of `ball` (the simulator's rule: mirror below 0, above width).
fn tick(config: &PongConfig, ball: Ball, out: &mut Vec<Ball>) {
    let w = config.width;
    let [x0, x1] = ball.x;
    let [v0, v1] = ball.v;
    // Velocities v for which some x reflects off the left wall: fl(x0 + v) < 0, a prefix.
    if let Some(top) = prefix_end(v0, v1, &|v| x0 + v < 0.0) {
        out.push(Ball {
            x: [-(x1 + top).min(0.0), -(x0 + v0)],
            v: [-top, -v0],
            sign: -ball.sign,
            shift: -ball.shift,
        });
    }
    // Off the right wall: fl(x1 + v) > w, a suffix: the complement of a prefix.
    let stays_left = prefix_end(v0, v1, &|v| x1 + v <= w);
    let right_from = match stays_left {
        None => Some(v0),
        Some(end) if end < v1 => Some(end.next_up()),
        Some(_) => None,
    };
    if let Some(bottom) = right_from {
        let two_w = 2.0 * w;
        out.push(Ball {
            x: [two_w - (x1 + v1), two_w - (x0 + bottom).max(w)],
            v: [-v1, -bottom],
            sign: -ball.sign,
            shift: two_w - ball.shift,
        });
    }
    // Neither: fl(x1 + v) >= 0 (a suffix) and fl(x0 + v) <= w (a prefix).
    let left_end = prefix_end(v0, v1, &|v| x1 + v < 0.0);
    let first = match left_end {
        None => Some(v0),
        Some(end) if end < v1 => Some(end.next_up()),
        Some(_) => None,
    };
    let last = prefix_end(v0, v1, &|v| x0 + v <= w);
    if let (Some(a), Some(b)) = (first, last) {
        if a <= b {
            let x = [(x0 + a).max(0.0), (x1 + b).min(w)];
            if x[0] <= x[1] {
                out.push(Ball { x, v: [a, b], ..ball });
            }
        }
    }
}

/// The ball over a box, tick by tick: the landing tick, `y` of the slowest and fastest serve
/// on each tick, and the ball boxes of each tick up to landing.
struct Track {
    landing_tick: usize,
    y_lo: Vec<f32>,
    y_hi: Vec<f32>,
    balls: Vec<Vec<Ball>>,
}

/// Follows the ball of every serve of `serves`, or says why it cannot.
fn track(config: &PongConfig, serves: &ServeBox, evidence: &[ActionSet]) -> Result<Track, String> {
    // The landing tick: both ends of the vy range must land on the same tick.
    let land = |vy: f32| -> Option<(usize, Vec<f32>)> {
        let mut ys = vec![config.height];
        let mut y = config.height;
        while ys.len() <= config.max_steps as usize {
            y += vy;
            ys.push(y);
            if y <= 0.0 {
                return Some((ys.len() - 1, ys));
            }
        }
        None
    };
    let (Some((k_lo, y_lo)), Some((k_hi, y_hi))) = (land(serves.lo[2]), land(serves.hi[2])) else {
        return Err("some of its serves never land".into());
    };
    if k_lo != k_hi {
        return Err(format!("its serves land on different ticks ({k_lo} and {k_hi})"));
    }
    if evidence.len() != k_lo {
        return Err(format!(
            "its evidence covers {} ticks, its serves land on tick {k_lo}",
            evidence.len()
        ));
    }
    let mut balls = vec![Ball {
        x: [serves.lo[0], serves.hi[0]],
        v: [serves.lo[1], serves.hi[1]],
        sign: 1.0,
        shift: 0.0,
    }];
    let mut all_balls = vec![balls.clone()];
    for _ in 0..k_lo {
        let mut next = Vec::new();
        for &b in &balls {
            tick(config, b, &mut next);
        }
        balls = next;
        all_balls.push(balls.clone());
    }
    Ok(Track { landing_tick: k_lo, y_lo, y_hi, balls: all_balls })
}

/// Re-proves one certified box, or says why it cannot.
fn reprove(
    config: &PongConfig,
    resolution: f32,
    serves: &ServeBox,
    net: Option<&IntervalNet>,
    evidence: &[ActionSet],
) -> Result<(), String> {
    let Track { landing_tick: _, y_lo, y_hi, balls: all_balls } = track(config, serves, evidence)?;
    let balls = all_balls.last().cloned().unwrap_or_default();
    let landing: Vec<f32> = balls.iter().flat_map(|b| b.x).collect();
    let target = [
        landing.iter().copied().fold(f32::INFINITY, f32::min),
        landing.iter().copied().fold(f32::NEG_INFINITY, f32::max),
    ];
    let (lo, hi) = config.paddle_range();
    let shift = |p: [f32; 2], a: Action| {
        let s = a.direction() * config.paddle_speed;
        [(p[0] + s).clamp(lo, hi), (p[1] + s).clamp(lo, hi)]
    };
    let mut paddles = vec![[serves.lo[3], serves.hi[3]]];
    for (k, recorded) in evidence.iter().enumerate() {
        let mut next: Vec<[f32; 2]> = Vec::new();
        for &whole in &paddles {
            // Halved where several actions are possible, down to the recorded resolution.
            let mut parts = vec![whole];
            while let Some(p) = parts.pop() {
                let possible = match net {
                    Some(net) => all_balls[k].iter().fold(ActionSet::EMPTY, |acc, b| {
                        let l = [b.x[0], y_lo[k], b.v[0], serves.lo[2], p[0]];
                        let h = [b.x[1], y_hi[k], b.v[1], serves.hi[2], p[1]];
                        acc.union(net.actions(&l, &h))
                    }),
                    None => oracle_actions(config, p, target),
                };
                let mid = p[0] + (p[1] - p[0]) * 0.5;
                if possible.len() > 1 && p[1] - p[0] > resolution && p[0] < mid && mid < p[1] {
                    parts.push([p[0], mid]);
                    parts.push([mid, p[1]]);
                    continue;
                }
                if !possible.is_subset(*recorded) {
                    return Err(format!(
                        "on tick {k} the controller may choose {:?}, the evidence allows only {:?}",
                        possible.iter().collect::<Vec<_>>(),
                        recorded.iter().collect::<Vec<_>>()
                    ));
                }
                next.extend(possible.iter().map(|a| shift(p, a)));
            }
        }
        next.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        paddles.clear();
        for p in next {
            match paddles.last_mut() {
                Some(q) if p[0] <= q[1].next_up() => q[1] = q[1].max(p[1]),
                _ => paddles.push(p),
            }
        }
        if paddles.len() > MAX_INTERVALS {
            return Err(format!(
                "on tick {k} the paddle may be in more than {MAX_INTERVALS} places"
            ));
        }
    }
    for b in &balls {
        for &p in &paddles {
            if !meets(config, b.x, p) {
                return Err(format!(
                    "on landing the ball may be in {:?} and the paddle in {p:?}",
                    b.x
                ));
            }
        }
    }
    Ok(())
}

/// Whether every ball `x` in `ball` meets every paddle in `paddle` (the simulator's rule).
fn meets(config: &PongConfig, ball: [f32; 2], paddle: [f32; 2]) -> bool {
    let (lo, hi) = config.paddle_range();
    let half = config.catch_half_width();
    let mut ok = true;
    let mut p = paddle;
    // At the right end the paddle also covers the wall: fl(x - hi) >= -half suffices.
    if p[1] >= hi {
        ok &= ball[0] - hi >= -half;
        p[1] = p[1].next_down();
    }
    if p[0] <= lo {
        ok &= ball[1] - lo <= half;
        p[0] = p[0].next_up();
    }
    if p[0] <= p[1] {
        ok &= ball[1] - p[0] <= half && ball[0] - p[1] >= -half;
    }
    ok
}

/// The actions of `move_toward` for paddles in `p` and landing points in `t`, by interval
/// distances.
fn oracle_actions(config: &PongConfig, p: [f32; 2], t: [f32; 2]) -> ActionSet {
    let (lo, hi) = config.paddle_range();
    // It aims at the landing point clamped into the range.
    let t = [t[0].clamp(lo, hi), t[1].clamp(lo, hi)];
    nearest(|a| {
        let s = a.direction() * config.paddle_speed;
        let q = [(p[0] + s).clamp(lo, hi), (p[1] + s).clamp(lo, hi)];
        magnitude(f64::from(q[0] - t[1]), f64::from(q[1] - t[0]))
    })
}

/// `[min |v|, max |v|]` over `v` in `[a, b]`.
fn magnitude(a: f64, b: f64) -> [f64; 2] {
    if a >= 0.0 {
        [a, b]
    } else if b <= 0.0 {
        [-b, -a]
    } else {
        [0.0, b.max(-a)]
    }
}

/// The actions of `move_toward` given each action's range of distances: the first strictly
/// nearest in the order Stay, Left, Right wins.
fn nearest(dist: impl Fn(Action) -> [f64; 2]) -> ActionSet {
    // The preference order of move_toward on ties, checked against the controller itself.
    let order = [Action::Stay, Action::Left, Action::Right];
    debug_assert_eq!(move_toward(&PongConfig::default(), 0.5, 0.5), Action::Stay);
    let mut out = ActionSet::EMPTY;
    for (i, &a) in order.iter().enumerate() {
        let da = dist(a);
        let lost = order.iter().enumerate().any(|(j, &b)| {
            let db = dist(b);
            (j < i && db[1] <= da[0]) || (j > i && db[1] < da[0])
        });
        if !lost {
            out = out.with(a);
        }
    }
    out
}
