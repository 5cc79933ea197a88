use super::*;
use crate::controllers::{Chase, Controller, Oracle, RandomController};
use crate::eval::evaluate;
use crate::seeds::{Purpose, SeedStream};

fn trajectory(seed: u64, actions: &mut dyn FnMut(usize) -> Action) -> Vec<PongState> {
    let mut pong = Pong::new(PongConfig::default()).unwrap();
    let mut states = vec![pong.reset(seed)];
    for t in 0.. {
        let result = pong.step(actions(t));
        states.push(*pong.state());
        if result.done() {
            break;
        }
    }
    states
}

#[test]
fn default_config_is_valid() {
    PongConfig::default().validate().unwrap();
}

#[test]
fn infeasible_or_degenerate_configs_are_refused() {
    let slow_paddle = PongConfig { paddle_speed: 0.01, ..PongConfig::default() };
    assert!(
        matches!(slow_paddle.validate(), Err(PongError::InvalidConfig(m)) if m.contains("infeasible"))
    );
    let nan = PongConfig { width: f32::NAN, ..PongConfig::default() };
    assert!(nan.validate().is_err());
    assert!(Pong::new(PongConfig { max_steps: 10, ..PongConfig::default() }).is_err());
}

#[test]
fn a_catch_margin_narrows_the_catch_but_not_the_wall_rule() {
    let nominal = PongConfig::default();
    let strict = PongConfig { catch_margin: 0.02, ..nominal.clone() };
    strict.validate().unwrap();
    assert!(reaches(&nominal, 0.54, 0.5) && !reaches(&strict, 0.54, 0.5));
    assert!(reaches(&strict, 0.52, 0.5) && reaches(&strict, 0.48, 0.5));
    // A paddle at an end of its range still covers the wall.
    let (lo, hi) = nominal.paddle_range();
    assert!(reaches(&strict, 1.0, hi) && reaches(&strict, 0.0, lo));
    assert!(!reaches(&strict, hi - 0.04, hi));
    for bad in [-0.01, f32::NAN, f32::INFINITY, 0.045] {
        let config = PongConfig { catch_margin: bad, ..nominal.clone() };
        assert!(
            matches!(config.validate(), Err(PongError::InvalidConfig(m)) if m.contains("catch_margin")),
            "{bad}"
        );
    }
}

#[test]
fn same_seed_gives_identical_trajectories() {
    let pattern = |t: usize| Action::ALL[(t * 7 + t / 3) % 3];
    for seed in [0, 1, 99, u64::MAX] {
        let a = trajectory(seed, &mut |t| pattern(t));
        let b = trajectory(seed, &mut |t| pattern(t));
        assert_eq!(a, b);
        let bits = |s: &[PongState]| {
            s.iter().map(|x| (x.ball_x.to_bits(), x.paddle_x.to_bits())).collect::<Vec<_>>()
        };
        assert_eq!(bits(&a), bits(&b));
    }
    assert_ne!(trajectory(1, &mut |_| Action::Stay), trajectory(2, &mut |_| Action::Stay));
}

#[test]
fn reset_to_continues_exactly() {
    let full = trajectory(5, &mut |t| Action::ALL[t % 3]);
    let mut pong = Pong::new(PongConfig::default()).unwrap();
    pong.reset_to(full[10]).unwrap();
    for (t, expected) in full.iter().enumerate().skip(11) {
        pong.step(Action::ALL[(t - 1) % 3]);
        assert_eq!(pong.state(), expected);
    }
}

#[test]
fn reset_to_refuses_impossible_states() {
    let mut pong = Pong::new(PongConfig::default()).unwrap();
    let good = serve(pong.config(), 3);
    let cases = [
        PongState { ball_x: f32::NAN, ..good },
        PongState { ball_x: 1.5, ..good },
        PongState { ball_y: 0.0, ..good },
        PongState { ball_vy: 0.01, ..good },
        PongState { ball_vx: 0.5, ..good },
        PongState { paddle_x: 0.0, ..good },
        PongState { step: 400, ..good },
    ];
    for bad in cases {
        assert!(matches!(pong.reset_to(bad), Err(PongError::InvalidState(_))), "{bad:?} accepted");
    }
    assert_eq!(pong.state(), &serve(pong.config(), 0), "a refused state must not change the game");
}

#[test]
fn ball_stays_in_field_and_serve_ends() {
    let config = PongConfig::default();
    for seed in 0..500 {
        let states = trajectory(seed, &mut |t| Action::ALL[t % 3]);
        let (lo, hi) = config.paddle_range();
        for s in &states {
            assert!((0.0..=config.width).contains(&s.ball_x), "seed {seed}: {s:?}");
            assert!((lo..=hi).contains(&s.paddle_x));
        }
        let steps = states.len() - 1;
        assert!((50..=80).contains(&steps), "seed {seed}: serve took {steps} ticks");
    }
}

#[test]
fn stepping_a_finished_serve_changes_nothing() {
    let mut pong = Pong::new(PongConfig::default()).unwrap();
    pong.reset(11);
    let last = loop {
        let r = pong.step(Action::Stay);
        if r.done() {
            break r;
        }
    };
    let frozen = *pong.state();
    let again = pong.step(Action::Right);
    assert_eq!(*pong.state(), frozen);
    assert_eq!(again.outcome, last.outcome);
    assert_eq!(again.reward, 0.0);
}

#[test]
fn batch_equals_independent_games() {
    let config = PongConfig::default();
    let seeds: Vec<u64> = (0..37).map(|i| i * 1000 + 3).collect();
    let mut batch = PongBatch::new(config.clone(), &seeds).unwrap();
    let mut singles: Vec<Pong> = seeds
        .iter()
        .map(|&s| {
            let mut p = Pong::new(config.clone()).unwrap();
            p.reset(s);
            p
        })
        .collect();
    let mut oracle = Oracle::new(config.clone());
    let mut actions = vec![Action::Stay; seeds.len()];
    for tick in 0..120 {
        // Mix the oracle with a fixed pattern so games differ in length and outcome.
        oracle.act_batch(batch.states(), &mut actions);
        for (i, a) in actions.iter_mut().enumerate() {
            if (i + tick) % 4 == 0 {
                *a = Action::ALL[(i * tick) % 3];
            }
        }
        let results = batch.step(&actions).to_vec();
        for (i, game) in singles.iter_mut().enumerate() {
            let was_done = game.step(actions[i]);
            if !batch.is_done(i) || results[i].done() {
                assert_eq!(results[i], was_done, "tick {tick} game {i}");
            }
            assert_eq!(batch.states()[i], *game.state(), "tick {tick} game {i}");
        }
        if tick == 90 {
            batch.reset_env(5, 777);
            singles[5].reset(777);
        }
    }
}

#[test]
fn oracle_never_misses() {
    let config = PongConfig::default();
    let stream = SeedStream::new(2024, Purpose::Evaluation);
    let report = evaluate(&config, &mut Oracle::new(config.clone()), stream, 10_000).unwrap();
    assert_eq!(report.misses, 0, "{report:?}");
    assert_eq!(report.returned, 10_000);
}

#[test]
fn chase_misses_often_and_random_far_more() {
    let config = PongConfig::default();
    let stream = SeedStream::new(77, Purpose::Evaluation);
    let chase = evaluate(&config, &mut Chase::new(config.clone()), stream, 10_000).unwrap();
    let random = evaluate(&config, &mut RandomController::new(77), stream, 10_000).unwrap();
    println!("chase miss rate {:.3}, random miss rate {:.3}", chase.miss_rate, random.miss_rate);
    assert!(chase.miss_rate >= 0.20, "chase misses only {:.3}", chase.miss_rate);
    assert!(
        random.miss_rate >= chase.miss_rate + 0.2,
        "random {:.3} vs chase {:.3}",
        random.miss_rate,
        chase.miss_rate
    );
}

#[test]
fn prediction_matches_the_simulation() {
    let config = PongConfig::default();
    for seed in 0..200 {
        let start = serve(&config, seed);
        let (x, ticks) = predict_crossing(&config, &start).unwrap();
        let states = trajectory(seed, &mut |_| Action::Stay);
        let last = states.last().unwrap();
        assert_eq!(last.ball_x, x);
        assert_eq!(last.step, ticks);
    }
}

#[test]
fn a_batch_steps_only_the_selected_games() {
    let config = PongConfig::default();
    let mut batch = PongBatch::new(config.clone(), &[1, 2, 3]).unwrap();
    let before = batch.states().to_vec();
    let mut single = crate::pong::Pong::new(config).unwrap();
    single.reset(2);
    for _ in 0..200 {
        let r = batch.step_selected(&[1], &[Action::Left; 3]).to_vec();
        single.step(Action::Left);
        assert!(r[0].outcome.is_none() && r[2].outcome.is_none());
    }
    assert_eq!(batch.states()[0], before[0], "unselected games keep their state");
    assert_eq!(batch.states()[2], before[2]);
    assert_eq!(batch.states()[1], *single.state(), "the selected game plays as on its own");
}

#[test]
fn a_paddle_at_the_end_of_its_range_returns_a_ball_on_the_wall() {
    let config = PongConfig::default();
    let (lo, hi) = config.paddle_range();
    // The f32 edge: in real numbers both walls are exactly half a paddle from the range's end.
    assert!(config.width - hi > config.paddle_half_width, "the edge this rule exists for");
    assert!(reaches(&config, config.width, hi) && reaches(&config, 0.0, lo));
    // Only the paddle standing at the end reaches past half its width, and only toward the wall.
    let below = f32::from_bits(hi.to_bits() - 1);
    assert!(!reaches(&config, config.width, below));
    assert!(!reaches(&config, hi - 0.06, hi) && !reaches(&config, lo + 0.06, lo));
    // A ball landing on the right wall with the paddle there is returned by the simulator.
    let mut pong = Pong::new(config.clone()).unwrap();
    let state = PongState {
        ball_x: config.width - 0.01,
        ball_y: 0.01,
        ball_vx: 0.01,
        ball_vy: -0.0125,
        paddle_x: hi,
        opponent_x: hi,
        step: 0,
    };
    pong.reset_to(state).unwrap();
    let result = pong.step(Action::Right);
    assert_eq!(pong.state().ball_x, config.width);
    assert_eq!(result.outcome, Some(Outcome::Returned));
}
