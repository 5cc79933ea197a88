use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::policy::{argmax, Mlp};
use crate::pong::serve;

/// A small random Pong-shaped network (5-6-6-3, 12 ReLUs): plain Z3 can decide it.
fn small_policy(seed: u64) -> Policy {
    let config = PongConfig::default();
    let (offset, scale) = config.observation_normalizer();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut net = Mlp::new_random(&[5, 6, 6, 3], &offset, &scale, &mut rng).unwrap();
    net.update_layers(|layers| {
        for layer in layers {
            layer.bias.mapv_inplace(|_| rng.random_range(-0.5..0.5));
        }
    });
    Policy::from_net(net).unwrap()
}

/// A state in flight: a serve advanced by a few ticks of Stay.
fn state(seed: u64) -> PongState {
    let config = PongConfig::default();
    let mut s = serve(&config, seed);
    for _ in 0..(seed % 40) {
        crate::pong::advance(&config, &mut s, Action::Stay);
    }
    s
}

fn config(use_bounds: bool, use_attack: bool, eta: f32) -> VerifyConfig {
    VerifyConfig {
        eta,
        use_bounds,
        use_attack,
        timeout_ms: 60_000,
        threads: 1,
        ..VerifyConfig::default()
    }
}

fn robust(v: &Verdict) -> Option<bool> {
    match v {
        Verdict::Robust { .. } => Some(true),
        Verdict::Counterexample { .. } => Some(false),
        Verdict::Unknown { .. } => None,
    }
}

/// The counterexample condition at `x` in exact-real arithmetic (evaluated in f64, with a
/// tolerance far below any margin that matters).
fn violates(policy: &Policy, x: &[f32], a_star: usize) -> bool {
    let logits =
        BoundNet::new(&policy.net).logits(&x.iter().map(|&v| f64::from(v)).collect::<Vec<_>>());
    (0..3).filter(|&a| a != a_star).any(|a| {
        if a < a_star {
            logits[a] >= logits[a_star] - 1e-9
        } else {
            logits[a] > logits[a_star] - 1e-9
        }
    })
}

#[test]
fn tightened_encoding_agrees_with_the_plain_one_and_every_verdict_checks_out() {
    let pong = PongConfig::default();
    let (mut queries, mut robust_count, mut cex_count) = (0, 0, 0);
    for net_seed in 0..10 {
        let policy = small_policy(net_seed);
        let mut plain = Verifier::new(pong.clone(), &policy, config(false, false, 0.05)).unwrap();
        let mut tight = Verifier::new(pong.clone(), &policy, config(true, false, 0.05)).unwrap();
        let mut full = Verifier::new(pong.clone(), &policy, config(true, true, 0.05)).unwrap();
        for q in 0..21 {
            let s = state(net_seed * 100 + q);
            // Half the queries ask about the policy's own action, half about another one.
            let own = policy.act(&s.observation(), &mut ForwardScratch::default());
            let a =
                if q % 2 == 0 { own } else { Action::ALL[(own.index() + 1 + q as usize % 2) % 3] };
            let results =
                [&mut plain, &mut tight, &mut full].map(|v| v.verify(q as usize, &s, a).unwrap());
            let answers = results.clone().map(|r| robust(&r.verdict));
            assert!(answers.iter().all(|a| a.is_some()), "unknown on a small net: {results:?}");
            assert_eq!(
                answers[0], answers[1],
                "plain vs tightened on net {net_seed} query {q}: {results:?}"
            );
            assert_eq!(
                answers[1], answers[2],
                "tightened vs full on net {net_seed} query {q}: {results:?}"
            );
            assert!(results[1].unstable_relus <= results[0].unstable_relus);
            let (lo, hi) = query_box(&pong, &s, 0.05, &[0, 1]);
            for r in &results {
                match &r.verdict {
                    Verdict::Counterexample { state: w, found_by, class, .. } => {
                        let x = w.observation();
                        assert!(
                            (0..OBS_DIM).all(|d| lo[d] <= x[d] && x[d] <= hi[d]),
                            "witness outside the box"
                        );
                        assert!(
                            violates(&policy, &x, a.index())
                                || argmax(&policy.net.forward(&x)) != a.index(),
                            "witness does not change the action: {r:?}"
                        );
                        if *found_by == Finder::Attack {
                            assert_ne!(*class, CounterexampleClass::FloatArtifact);
                        }
                        cex_count += 1;
                    }
                    Verdict::Robust { .. } => robust_count += 1,
                    Verdict::Unknown { .. } => unreachable!(),
                }
            }
            if answers[0] == Some(true) {
                assert_no_counterexample_by_search(&policy, &lo, &hi, a.index());
            }
            queries += 1;
        }
    }
    println!("{queries} queries: {robust_count} robust verdicts, {cex_count} counterexamples");
    assert!(queries >= 200);
    assert!(robust_count > 30 && cex_count > 30, "the sample must exercise both answers");
}

/// 100,000 uniform samples and a strong gradient attack inside the box.
fn assert_no_counterexample_by_search(
    policy: &Policy,
    lo: &[f32; OBS_DIM],
    hi: &[f32; OBS_DIM],
    a: usize,
) {
    let mut rng = ChaCha8Rng::seed_from_u64(u64::from(lo[0].to_bits()));
    let mut scratch = ForwardScratch::default();
    let mut logits = [0.0; 3];
    for _ in 0..100_000 {
        let x: Vec<f32> = (0..OBS_DIM)
            .map(|d| if lo[d] < hi[d] { rng.random_range(lo[d]..=hi[d]) } else { lo[d] })
            .collect();
        policy.net.forward_into(&x, &mut scratch, &mut logits);
        assert_eq!(argmax(&logits), a, "a sample at {x:?} contradicts a robust verdict");
    }
    let strong = AttackConfig { random_samples: 1000, pgd_starts: 50, pgd_steps: 100 };
    assert_eq!(
        attack(&policy.net, lo, hi, a, &strong, 7),
        None,
        "the attack contradicts a robust verdict"
    );
}

#[test]
fn bounds_are_sound_on_random_points() {
    let pong = PongConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for net_seed in 0..20 {
        let policy = Policy::new_random(&pong, &[16, 16], net_seed).unwrap();
        let net = BoundNet::new(&policy.net);
        let s = state(net_seed);
        let (lo, hi) = query_box(&pong, &s, 0.1, &[0, 1, 4]);
        let (l64, h64) = (lo.map(f64::from), hi.map(f64::from));
        let layer_bounds = net.layer_bounds(&l64, &h64);
        let (il, iu) = net.interval_logits(&l64, &h64);
        for _ in 0..2000 {
            let x: Vec<f64> = (0..OBS_DIM)
                .map(|d| {
                    if lo[d] < hi[d] {
                        f64::from(rng.random_range(lo[d]..=hi[d]))
                    } else {
                        l64[d]
                    }
                })
                .collect();
            let z = net.logits(&x);
            for a in 0..3 {
                assert!(il[a] <= z[a] + 1e-9 && z[a] <= iu[a] + 1e-9);
                for b in 0..3 {
                    if a != b {
                        let gap = net.logit_gap_upper(a, b, &layer_bounds, &l64, &h64);
                        assert!(
                            z[a] - z[b] <= gap + 1e-9,
                            "CROWN bound {gap} below {}",
                            z[a] - z[b]
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn bad_settings_are_refused() {
    let policy = small_policy(1);
    for eta in [0.0, -0.1, f32::NAN, f32::INFINITY] {
        let c = VerifyConfig { eta, ..VerifyConfig::default() };
        assert!(Verifier::new(PongConfig::default(), &policy, c).is_err(), "eta {eta} accepted");
    }
    let c = VerifyConfig { dims: vec![7], ..VerifyConfig::default() };
    assert!(Verifier::new(PongConfig::default(), &policy, c).is_err());
}
