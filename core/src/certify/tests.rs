use super::*;
use crate::pong::serve;

#[test]
fn ordered_keys_follow_the_numbers_and_invert() {
    let values = [-1.0f32, -0.03, -1e-40, -0.0, 0.0, 1e-40, 0.02, 1.0];
    for pair in values.windows(2) {
        assert!(ordered(pair[0]) < ordered(pair[1]), "{pair:?}");
    }
    for v in values {
        assert_eq!(from_ordered(ordered(v)).to_bits(), v.to_bits());
    }
}

#[test]
fn every_drawn_serve_lies_in_the_serve_space() {
    let config = PongConfig::default();
    let space = ServeSpace::of(&config);
    for seed in 0..200_000u64 {
        let s = serve(&config, seed);
        let coords = [s.ball_x, s.ball_vx, s.ball_vy, s.paddle_x];
        assert!(space.bounds.contains(&coords), "seed {seed}: {coords:?}");
    }
}

#[test]
fn halves_share_no_serve_and_fill_the_box() {
    let b = ServeBox { lo: [0.1, -0.01, -0.02, 0.3], hi: [0.2, 0.01, -0.015, 0.4] };
    for d in 0..4 {
        let (x, y) = b.split(d).unwrap();
        assert_eq!(x.hi[d].next_up(), y.lo[d]);
        assert!(x.lo[d] < x.hi[d] && y.lo[d] < y.hi[d]);
        assert!((x.volume() + y.volume() - b.volume()).abs() <= 1e-12 * b.volume());
    }
    let two = ServeBox { lo: [0.5; 4], hi: [0.5f32.next_up(); 4] };
    let (x, y) = two.split(0).unwrap();
    assert_eq!((x.hi[0], y.lo[0]), (0.5, 0.5f32.next_up()));
    assert!(x.split(0).is_none());
}

#[test]
fn a_failed_box_is_searched_at_its_corners_and_inside_the_same_way_every_run() {
    use super::prove::{probes, RANDOM_PROBES};
    let b = ServeBox { lo: [0.1, -0.01, -0.02, 0.3], hi: [0.2, 0.01, -0.015, 0.4] };
    let serves = probes(&b);
    assert_eq!(serves.len(), 1 + 16 + RANDOM_PROBES);
    assert!(serves.iter().all(|s| b.contains(s)));
    assert_eq!(serves, probes(&b), "reproducible");
    // The random probes lie strictly inside (no coordinate at a face), so they reach serves
    // that the centre and corners do not, and another box gets other draws.
    let inside = &serves[17..];
    assert!(inside.iter().all(|s| (0..4).all(|d| b.lo[d] < s[d] && s[d] < b.hi[d])));
    let (half, _) = b.split(0).unwrap();
    assert_ne!(probes(&half)[17..], *inside);
    // A box of one serve is searched at that serve only.
    let point = ServeBox { lo: b.lo, hi: b.lo };
    assert!(probes(&point).iter().all(|s| *s == b.lo));
}

#[test]
fn bisection_finds_the_ends_of_monotone_predicates() {
    let cut = 0.0123f32;
    assert_eq!(last_true(-1.0, 1.0, |v| v <= cut), Some(cut));
    assert_eq!(first_true(-1.0, 1.0, |v| v > cut), Some(cut.next_up()));
    assert_eq!(last_true(0.5, 1.0, |v| v < 0.1), None);
    assert_eq!(first_true(-1.0, -0.5, |v| v > 0.0), None);
}

mod end_to_end {
    //! Certificates of hand-built networks over small regions, checked against replaying
    //! their serves: certified serves are returned under both forward kernels, failing serves
    //! are missed, and the independent checker accepts the prover's certificates and rejects
    //! tampered ones.

    use ndarray::{Array1, Array2};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::super::ball::landing_bands;
    use super::super::cert::{policy_id, Certificate};
    use super::super::check::{check, Checked, Flaw};
    use super::super::prove::{probes, Subject};
    use super::super::search::{
        certify_region, failing_probes, still_missed, Leaf, SearchOptions, SearchResult, Status,
    };
    use super::super::{serve_failure, ServeBox, ServeSpace};
    use crate::dataset::LabelSource;
    use crate::diagnosis::{Diagnoser, DiagnosisConfig};
    use crate::policy::{BatchScratch, Dense, ForwardScratch, Mlp, Policy};
    use crate::pong::{advance, Action, Outcome, PongConfig, PongState, NUM_ACTIONS};

    /// Follows the ball's current x (left and right by the sign of ball x - paddle x, a small
    /// preference for Stay); with `stay_from`, a planted unit makes it stay whenever the ball's
    /// x is at or beyond that value.
    fn chaser(config: &PongConfig, stay_from: Option<f32>) -> Policy {
        let (offset, scale) = config.observation_normalizer();
        let n = |x: f32, d: usize| (x - offset[d]) * scale[d];
        let mut w1 = Array2::zeros((3, 5));
        w1[[0, 0]] = scale[4] / scale[0];
        w1[[0, 4]] = -1.0;
        w1[[1, 0]] = -scale[4] / scale[0];
        w1[[1, 4]] = 1.0;
        let mut b1 = Array1::zeros(3);
        if let Some(x) = stay_from {
            // Zero exactly at ball x = `x`: the planted decision boundary.
            w1[[2, 0]] = 1.0;
            b1[2] = -n(x, 0);
        }
        let mut w2 = Array2::zeros((NUM_ACTIONS, 3));
        w2[[Action::Right.index(), 0]] = 40.0;
        w2[[Action::Left.index(), 1]] = 40.0;
        w2[[Action::Stay.index(), 2]] = 1e4;
        let mut b2 = Array1::zeros(NUM_ACTIONS);
        b2[Action::Stay.index()] = 0.4;
        let layers = vec![Dense { weights: w1, bias: b1 }, Dense { weights: w2, bias: b2 }];
        Policy::from_net(Mlp::from_parts(layers, offset.to_vec(), scale.to_vec()).unwrap()).unwrap()
    }

    /// A network that always stays.
    fn stayer(config: &PongConfig) -> Policy {
        let (offset, scale) = config.observation_normalizer();
        let w1 = Array2::zeros((2, 5));
        let mut w2 = Array2::zeros((NUM_ACTIONS, 2));
        w2[[0, 0]] = 1.0;
        let mut b2 = Array1::zeros(NUM_ACTIONS);
        b2[Action::Stay.index()] = 1.0;
        let layers =
            vec![Dense { weights: w1, bias: Array1::zeros(2) }, Dense { weights: w2, bias: b2 }];
        Policy::from_net(Mlp::from_parts(layers, offset.to_vec(), scale.to_vec()).unwrap()).unwrap()
    }

    fn options() -> SearchOptions {
        SearchOptions { threads: 2, ..SearchOptions::default() }
    }

    /// Both proof methods: paddle spans as positions, and relative to the landing point.
    fn methods() -> [SearchOptions; 2] {
        [false, true].map(|relational| SearchOptions { relational, ..options() })
    }

    /// Plays serves to the end with the batched forward pass (games as vector lanes for every
    /// whole chunk of 64) and returns the outcomes.
    fn play_batched(config: &PongConfig, policy: &Policy, serves: &[[f32; 4]]) -> Vec<Outcome> {
        let mut states: Vec<PongState> =
            serves.iter().map(|s| super::super::serve_state(config, s)).collect();
        let mut outcome = vec![None; serves.len()];
        let (mut scratch, mut logits, mut actions) =
            (BatchScratch::default(), Vec::new(), Vec::new());
        while outcome.iter().any(Option::is_none) {
            let observations: Vec<_> = states.iter().map(PongState::observation).collect();
            policy.act_rows(&observations, &mut scratch, &mut logits, &mut actions);
            for (i, state) in states.iter_mut().enumerate() {
                if outcome[i].is_none() {
                    outcome[i] = advance(config, state, actions[i]).outcome;
                }
            }
        }
        outcome.into_iter().map(|o| o.unwrap_or(Outcome::Truncated)).collect()
    }

    fn sample(rng: &mut ChaCha8Rng, b: &ServeBox) -> [f32; 4] {
        std::array::from_fn(|d| {
            let v = b.lo[d] + (b.hi[d] - b.lo[d]) * rng.random::<f32>();
            v.clamp(b.lo[d], b.hi[d])
        })
    }

    fn band(config: &PongConfig, i: usize) -> [f32; 2] {
        landing_bands(config, -config.ball_speed_y_max, -config.ball_speed_y_min)[i].1
    }

    /// The miss distance says what the replay says (positive exactly on a miss), alone or
    /// played in lockstep with other serves; and the search for a miss, following it from the
    /// probe nearest a miss, finds misses in boxes whose probes see none: boxes of a ball
    /// chaser (it lags fast balls) where dense sampling finds a miss. Every serve it returns
    /// lies in its box and is missed.
    #[test]
    fn the_search_for_a_miss_finds_misses_the_probes_do_not() {
        use super::super::prove::{find_miss, probes, SEARCH_REPLAYS};
        let config = PongConfig::default();
        let subject = Subject::policy(chaser(&config, None));
        let space = super::super::ServeSpace::of(&config).bounds;
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let (mut boxes, mut by_search) = (0, 0);
        for _ in 0..4_000 {
            if boxes == 12 {
                break;
            }
            let centre = sample(&mut rng, &space);
            let size = [0.02f32, 0.0015, 0.0004, 0.05];
            let lo: [f32; 4] =
                std::array::from_fn(|d| (centre[d] - size[d] / 2.0).max(space.lo[d]));
            let hi: [f32; 4] = std::array::from_fn(|d| (lo[d] + size[d]).min(space.hi[d]));
            let b = ServeBox { lo, hi };
            let missed = |s: &[f32; 4]| subject.replay(&config, s) == Outcome::Missed;
            if probes(&b).iter().any(missed) || !(0..300).any(|_| missed(&sample(&mut rng, &b))) {
                continue;
            }
            boxes += 1;
            let mut replays = 0;
            if let Some(serve) = find_miss(&config, &subject, &b, &mut replays) {
                assert!(b.contains(&serve) && missed(&serve), "{serve:?} in {b:?}");
                by_search += 1;
            }
            assert!(replays <= probes(&b).len() as u64 + SEARCH_REPLAYS);
        }
        // Played in lockstep, each serve's distance is the one it has played alone.
        let serves: Vec<[f32; 4]> = (0..2_000).map(|_| sample(&mut rng, &space)).collect();
        let mut together = Vec::new();
        let mut scratch = super::super::prove::ReplayScratch::default();
        subject.miss_distances(&config, &serves, &mut scratch, &mut together);
        for (s, together) in serves.iter().zip(together) {
            let distance = subject.miss_distance(&config, s);
            assert_eq!(distance.to_bits(), together.to_bits(), "{s:?}");
            assert_eq!(distance > 0.0, subject.replay(&config, s) == Outcome::Missed, "{s:?}");
        }
        println!("{boxes} boxes with misses the probes do not see: the search found {by_search}");
        assert!(boxes >= 6, "only {boxes} boxes with hidden misses");
        assert!(by_search > 0, "the search found none of {boxes}");
    }

    /// A game with a catch margin is certified against its own, narrower catch, by the prover
    /// and the checker alike: a paddle that stands still 0.025 to 0.03 beside a ball falling
    /// straight down returns every serve of the game itself and none of a game whose catch
    /// is 0.02.
    #[test]
    fn a_stricter_game_is_certified_against_its_own_catch() {
        let nominal = PongConfig::default();
        let strict = PongConfig { catch_margin: 0.03, ..nominal.clone() };
        strict.validate().unwrap();
        let [vl, vh] = band(&nominal, 12);
        let region = ServeBox { lo: [0.5, 0.0, vl, 0.47], hi: [0.5, 0.0, vh, 0.475] };
        let policy = stayer(&nominal);
        let subject = Subject::policy(policy.clone());
        // Every box there fails in the stricter game: labelled at once, not narrowed down.
        let methods = methods().map(|o| SearchOptions { failing_depth: 0, max_depth: 8, ..o });
        for (config, returned) in [(&nominal, true), (&strict, false)] {
            for options in methods.clone() {
                let result = certify_region(config, &subject, &region, &options, &|_| {});
                let status = if returned { Status::Certified } else { Status::Failing };
                assert!(result.leaves.iter().all(|l| l.status == status), "{:?}", result.stats);
                for leaf in &result.leaves {
                    if let Some(serve) = leaf.missed {
                        assert_eq!(subject.replay(config, &serve), Outcome::Missed);
                        assert_eq!(subject.replay(&nominal, &serve), Outcome::Returned);
                    }
                }
                let cert = Certificate::new(policy_id(&policy), config, &region, &options, &result);
                let report = check(&cert, &Checked::Policy(&policy)).unwrap();
                assert_eq!(report.certified > 0, returned);
            }
        }
    }

    /// The serves replayed after a refit: the failing boxes' missed serves, the largest box's
    /// first, then one probe of each failing box in turn, at most the limit, none of an open
    /// box; of any serves, exactly those the replay misses are still missed, in their order.
    #[test]
    fn a_refit_replays_the_failing_boxes_serves_spread_over_the_boxes() {
        let config = PongConfig::default();
        let (large, rest) = ServeSpace::of(&config).bounds.split(0).unwrap();
        let (small, open) = rest.split(0).unwrap();
        let leaf = |serves: ServeBox, status| Leaf {
            serves,
            status,
            missed: (status == Status::Failing).then(|| serves.centre()),
            proof: None,
            depth: 1,
        };
        let leaves =
            [leaf(small, Status::Failing), leaf(open, Status::Open), leaf(large, Status::Failing)];
        let all = failing_probes(&leaves, usize::MAX);
        let (in_large, in_small) = (probes(&large), probes(&small));
        assert_eq!(all.len(), 2 + in_large.len() + in_small.len());
        assert_eq!(all[..4], [large.centre(), small.centre(), in_large[0], in_small[0]]);
        assert!(all.iter().all(|s| (large.contains(s) || small.contains(s)) && !open.contains(s)));
        assert_eq!(failing_probes(&leaves, 3), all[..3]);
        assert!(failing_probes(&leaves[1..2], 10).is_empty());

        let policy = stayer(&config);
        let subject = Subject::policy(policy.clone());
        // Enough serves for several of the replay's chunks.
        let serves: Vec<[f32; 4]> = all.iter().cycle().take(all.len() * 20).copied().collect();
        let missed: Vec<[f32; 4]> = serves
            .iter()
            .filter(|s| subject.replay(&config, s) == Outcome::Missed)
            .copied()
            .collect();
        assert!(missed.len() > 5 && missed.len() < serves.len(), "{}", missed.len());
        assert_eq!(still_missed(&config, &policy, &serves, usize::MAX), missed);
        assert_eq!(still_missed(&config, &policy, &serves, 5), missed[..5]);
    }

    #[test]
    fn a_planted_stay_region_is_never_certified_and_its_failing_serves_miss() {
        let config = PongConfig::default();
        let [vl, vh] = band(&config, 12);
        let region = ServeBox { lo: [0.685, -0.0002, vl, 0.66], hi: [0.705, 0.0002, vh, 0.74] };
        // The second case sits exactly on its decision boundary. Failing regions are narrowed
        // down 16 cuts deep rather than the default's 24: the claims checked are the same.
        let methods = methods().map(|o| SearchOptions { failing_depth: 16, max_depth: 32, ..o });
        for (stay_from, options) in
            [0.7f32, 0.695].into_iter().flat_map(|s| methods.clone().map(|o| (s, o)))
        {
            let policy = chaser(&config, Some(stay_from));
            let subject = Subject::policy(policy.clone());
            let result = certify_region(&config, &subject, &region, &options, &|_| {});
            let failing: Vec<_> =
                result.leaves.iter().filter(|l| l.status == Status::Failing).collect();
            let certified: Vec<_> =
                result.leaves.iter().filter(|l| l.status == Status::Certified).collect();
            assert!(!failing.is_empty() && !certified.is_empty(), "{:?}", result.stats);
            for leaf in &failing {
                let serve = leaf.missed.unwrap();
                assert!(leaf.serves.contains(&serve));
                assert_eq!(subject.replay(&config, &serve), Outcome::Missed);
            }
            // A failing box's serve is a failure diagnosis repairs like a missed rollout.
            let mut diagnoser = Diagnoser::new(config.clone(), DiagnosisConfig::default()).unwrap();
            let mut scratch = ForwardScratch::default();
            for (i, leaf) in failing.iter().take(2).enumerate() {
                let serve = leaf.missed.unwrap();
                let failure = serve_failure(&config, &policy, &serve, i as u64, &mut scratch)
                    .expect("a failing box's serve is missed");
                assert_eq!(failure.initial_state, super::super::serve_state(&config, &serve));
                let d = diagnoser.diagnose(&policy, &failure, LabelSource::Rollout).unwrap();
                assert!(
                    !d.unavoidable() && !d.labels.is_empty(),
                    "the plant's misses are avoidable"
                );
            }
            // Serves the plant makes miss: the ball lands beyond `stay_from` out of reach of a
            // paddle that stands still; none may lie in a certified box.
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let mut planted_misses = 0;
            for _ in 0..20_000 {
                let s = sample(&mut rng, &region);
                if s[0] >= stay_from && subject.replay(&config, &s) == Outcome::Missed {
                    planted_misses += 1;
                    assert!(!certified.iter().any(|l| l.serves.contains(&s)), "{s:?} certified");
                }
            }
            assert!(planted_misses > 10, "the plant bites: {planted_misses}");
            // Uniform serves inside certified boxes are all returned, by both kernels.
            let cumulative: Vec<f64> = certified
                .iter()
                .scan(0.0, |sum, l| {
                    *sum += l.serves.volume();
                    Some(*sum)
                })
                .collect();
            let total = cumulative.last().copied().unwrap_or(0.0);
            let serves: Vec<[f32; 4]> = (0..50_000)
                .map(|_| {
                    let pick = rng.random::<f64>() * total;
                    let i = cumulative.partition_point(|&c| c < pick).min(certified.len() - 1);
                    sample(&mut rng, &certified[i].serves)
                })
                .collect();
            assert!(play_batched(&config, &policy, &serves)
                .iter()
                .all(|o| *o == Outcome::Returned));
            let mut single = ForwardScratch::default();
            for s in serves.iter().take(5_000) {
                let mut state = super::super::serve_state(&config, s);
                let outcome = loop {
                    let a = policy.act(&state.observation(), &mut single);
                    if let Some(o) = advance(&config, &mut state, a).outcome {
                        break o;
                    }
                };
                assert_eq!(outcome, Outcome::Returned, "{s:?}");
            }
            // And the checker agrees.
            let cert = Certificate::new(policy_id(&policy), &config, &region, &options, &result);
            let report = check(&cert, &Checked::Policy(&policy)).unwrap();
            assert_eq!(report.failing, failing.len() as u64);
        }
    }

    /// A region of a few thousand f32 serves around the edge of a still paddle's reach.
    fn tiny_region(config: &PongConfig) -> ServeBox {
        let [vy, _] = band(config, 20);
        let (x0, vx) = (0.3f32, 0.001f32);
        let mut state = super::super::serve_state(config, &[x0, vx, vy, 0.5]);
        while advance(config, &mut state, Action::Stay).outcome.is_none() {}
        let edge = state.ball_x + config.paddle_half_width;
        let up = |v: f32, k: u32| super::super::from_ordered(super::super::ordered(v) + k);
        let down = |v: f32, k: u32| super::super::from_ordered(super::super::ordered(v) - k);
        ServeBox {
            lo: [x0, vx, vy, down(edge, 32)],
            hi: [up(x0, 15), up(vx, 15), vy, up(edge, 31)],
        }
    }

    /// The still paddle over the tiny region, cut as deep as single serves, with its
    /// certificate.
    fn tiny_certificate(
        config: &PongConfig,
        method: &SearchOptions,
    ) -> (Policy, ServeBox, SearchResult, Certificate) {
        let policy = stayer(config);
        let subject = Subject::policy(policy.clone());
        let region = tiny_region(config);
        let options = SearchOptions { max_depth: 64, failing_depth: 64, ..method.clone() };
        let result = certify_region(config, &subject, &region, &options, &|_| {});
        let cert = Certificate::new(policy_id(&policy), config, &region, &options, &result);
        (policy, region, result, cert)
    }

    #[test]
    fn on_a_tiny_region_the_certificate_agrees_with_every_serve() {
        let config = PongConfig::default();
        for method in methods() {
            every_serve_agrees(&config, &method);
        }
    }

    fn every_serve_agrees(config: &PongConfig, method: &SearchOptions) {
        let config = config.clone();
        let (policy, region, result, _) = tiny_certificate(&config, method);
        let subject = Subject::policy(policy);
        assert!(result.leaves.iter().all(|l| l.status != Status::Open));
        let step = |v: f32| super::super::from_ordered(super::super::ordered(v) + 1);
        let (mut returned, mut missed) = (0, 0);
        let mut x0 = region.lo[0];
        while x0 <= region.hi[0] {
            let mut vx = region.lo[1];
            while vx <= region.hi[1] {
                let mut p0 = region.lo[3];
                while p0 <= region.hi[3] {
                    let s = [x0, vx, region.lo[2], p0];
                    let holder: Vec<_> =
                        result.leaves.iter().filter(|l| l.serves.contains(&s)).collect();
                    assert_eq!(holder.len(), 1, "{s:?} lies in one box");
                    match subject.replay(&config, &s) {
                        Outcome::Returned => {
                            returned += 1;
                            assert_eq!(holder[0].status, Status::Certified, "{s:?}");
                        }
                        _ => {
                            missed += 1;
                            assert_eq!(holder[0].status, Status::Failing, "{s:?}");
                        }
                    }
                    p0 = step(p0);
                }
                vx = step(vx);
            }
            x0 = step(x0);
        }
        assert!(returned > 0 && missed > 0, "{returned} returned, {missed} missed");
    }

    #[test]
    fn the_checker_accepts_the_prover_and_rejects_tampering() {
        for method in methods() {
            checker_rejects_tampering(&method);
        }
    }

    fn checker_rejects_tampering(method: &SearchOptions) {
        let config = PongConfig::default();
        let (policy, region, _, cert) = tiny_certificate(&config, method);
        let mut text = Vec::new();
        cert.write(&mut text).unwrap();
        let cert = Certificate::read(&text[..]).unwrap();
        check(&cert, &Checked::Policy(&policy)).unwrap();
        let rejected = |c: &Certificate| check(c, &Checked::Policy(&policy)).unwrap_err();
        // Another policy.
        let other = chaser(&config, None);
        assert!(matches!(check(&cert, &Checked::Policy(&other)), Err(Flaw::WrongSubject { .. })));
        assert!(matches!(check(&cert, &Checked::Oracle), Err(Flaw::WrongSubject { .. })));
        // A failing box relabelled certified, with evidence of the right length.
        let failing = cert.boxes.iter().position(|b| b.status == Status::Failing).unwrap();
        let certified = cert.boxes.iter().position(|b| b.status == Status::Certified).unwrap();
        let mut flipped = cert.clone();
        flipped.boxes[failing].status = Status::Certified;
        flipped.boxes[failing].ticks = cert.boxes[certified].ticks;
        flipped.boxes[failing].actions = cert.boxes[certified].actions.clone();
        flipped.boxes[failing].anchor = cert.boxes[certified].anchor;
        flipped.boxes[failing].serve = None;
        flipped.header.counts.certified += 1;
        flipped.header.counts.failing -= 1;
        assert!(
            matches!(rejected(&flipped), Flaw::NotCertified { .. }),
            "{:?}",
            rejected(&flipped)
        );
        // A certified box relabelled failing: its serve is returned.
        let mut flipped = cert.clone();
        flipped.boxes[certified].status = Status::Failing;
        flipped.boxes[certified].serve = Some(cert.boxes[certified].lo);
        assert!(matches!(rejected(&flipped), Flaw::NotFailing { .. }));
        // Evidence that leaves out the one action the policy takes.
        let mut thin = cert.clone();
        thin.boxes[certified].actions =
            cert.boxes[certified].actions.as_ref().map(|a| a.replace('2', "1"));
        assert!(matches!(rejected(&thin), Flaw::NotCertified { .. }));
        if method.relational {
            // Relative spans without their landing map, or with one that is no reflection.
            let mut unanchored = cert.clone();
            unanchored.boxes[certified].anchor = None;
            assert!(matches!(rejected(&unanchored), Flaw::NotCertified { .. }));
            let mut bent = cert.clone();
            bent.boxes[certified].anchor = Some([2.0, 0.0]);
            assert!(matches!(rejected(&bent), Flaw::NotCertified { .. }));
        }
        // A certified box widened over its neighbour.
        let mut wide = cert.clone();
        wide.boxes[certified].hi[3] = region.hi[3] as f64;
        wide.boxes[certified].lo[3] = region.lo[3] as f64;
        assert!(matches!(rejected(&wide), Flaw::NotATiling(_)));
        // Totals that are not the boxes'.
        let mut totals = cert.clone();
        totals.header.counts.certified += 1;
        assert!(matches!(rejected(&totals), Flaw::WrongTotals { .. }));
        // Numbers that are not f32 values are refused when read.
        let bad = String::from_utf8(text).unwrap().replacen(
            "\"lo\":[0.30000001192092896",
            "\"lo\":[0.3",
            2,
        );
        assert!(Certificate::read(bad.as_bytes()).is_err());
    }

    /// A perfect controller exists in `f32` and fmrl proves it: the oracle is certified on every
    /// serve of the serve space, with no box open or failing, and the independent checker
    /// re-proves every box of that certificate.
    #[test]
    fn the_oracle_is_certified_on_all_of_the_serve_space_and_the_checker_agrees() {
        let config = PongConfig::default();
        let options = SearchOptions::default();
        let result = super::super::search::certify(&config, &Subject::Oracle, &options, &|_| {});
        let open = result.leaves.iter().filter(|l| l.status != Status::Certified).count();
        assert_eq!(open, 0, "boxes not certified, of {}", result.leaves.len());
        let space = super::super::ServeSpace::of(&config).bounds;
        let cert = Certificate::new(
            super::super::cert::SubjectId::Oracle,
            &config,
            &space,
            &options,
            &result,
        );
        let report = check(&cert, &Checked::Oracle).unwrap();
        assert!(report.whole_serve_space);
        assert_eq!(report.certified, result.leaves.len() as u64);
        assert!((report.certified_fraction - 1.0).abs() < 1e-9, "{}", report.certified_fraction);
    }
}
