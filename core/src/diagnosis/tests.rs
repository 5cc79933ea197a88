use super::*;
use crate::policy::DEFAULT_HIDDEN;
use crate::pong::{serve, PongState};
use crate::trajectory::record_serve;

fn poor_policy() -> Policy {
    Policy::new_random(&PongConfig::default(), &DEFAULT_HIDDEN, 5).unwrap()
}

/// Failed serves of `policy`, recorded from its own play.
fn failures(policy: &Policy, count: usize) -> Vec<Trajectory> {
    failures_in(&PongConfig::default(), policy, count)
}

/// Failed serves of `policy` in the game `config`.
fn failures_in(config: &PongConfig, policy: &Policy, count: usize) -> Vec<Trajectory> {
    (0..)
        .map(|seed| record_serve(config, policy, seed, seed))
        .filter(|(_, outcome)| *outcome == Outcome::Missed)
        .map(|(t, _)| t)
        .take(count)
        .collect()
}

/// Plays the original actions before the correction, the forced action over it and the policy
/// after it, independently of the search.
fn follow(policy: &Policy, failure: &Trajectory, c: &Correction) -> (Vec<PongState>, Outcome) {
    follow_in(&PongConfig::default(), policy, failure, c)
}

/// [`follow`] in the game `config`.
fn follow_in(
    config: &PongConfig,
    policy: &Policy,
    failure: &Trajectory,
    c: &Correction,
) -> (Vec<PongState>, Outcome) {
    let mut state = failure.initial_state;
    let mut visited = Vec::new();
    for t in 0..failure.actions.len() {
        let action = if (c.start_step as usize..=c.end_step as usize).contains(&t) {
            visited.push(state);
            c.action
        } else if t < c.start_step as usize {
            failure.actions[t]
        } else {
            policy.act(&state.observation(), &mut ForwardScratch::default())
        };
        if let Some(outcome) = advance(config, &mut state, action).outcome {
            return (visited, outcome);
        }
    }
    unreachable!("every serve ends");
}

/// In a game with a catch margin, a correction returns the ball within the narrower catch.
#[test]
fn in_a_stricter_game_corrections_return_within_its_catch() {
    let policy = poor_policy();
    let strict = PongConfig { catch_margin: 0.03, ..PongConfig::default() };
    let mut diagnoser = Diagnoser::new(strict.clone(), DiagnosisConfig::default()).unwrap();
    let mut corrected = 0;
    for failure in failures_in(&strict, &policy, 20) {
        let d = diagnoser.diagnose(&policy, &failure, LabelSource::Rollout).unwrap();
        let Some(c) = d.correction else { continue };
        corrected += 1;
        assert_eq!(follow_in(&strict, &policy, &failure, &c).1, Outcome::Returned);
    }
    assert!(corrected >= 10, "only {corrected} of 20 corrected");
}

#[test]
fn labels_of_a_correction_avoid_the_miss_when_followed() {
    let policy = poor_policy();
    let mut diagnoser = Diagnoser::new(PongConfig::default(), DiagnosisConfig::default()).unwrap();
    let mut corrected = 0;
    for failure in failures(&policy, 40) {
        let d = diagnoser.diagnose(&policy, &failure, LabelSource::Rollout).unwrap();
        let Some(c) = d.correction else { continue };
        corrected += 1;
        let (visited, outcome) = follow(&policy, &failure, &c);
        assert_eq!(outcome, Outcome::Returned, "failure {}: {c:?}", failure.id);
        let labelled: Vec<PongState> = d.labels.iter().map(|l| l.state).collect();
        assert_eq!(labelled, visited, "labels are the states of the corrected segment");
        assert!(d
            .labels
            .iter()
            .all(|l| l.action == c.action && l.provenance.failure_id == failure.id));
        assert_eq!(c.depth, d.failure_length - 1 - c.start_step);
        assert!(d.cost.smt_checks >= d.labels.len() as u64);
        if c.end_step + 1 < d.failure_length {
            assert!(d.cost.rollouts > 0, "a segment that ends early is followed by a rollout");
        }
        assert!(d.cost.sim_steps > u64::from(d.failure_length));
    }
    assert!(corrected >= 30, "only {corrected} of 40 failures of a random policy were corrected");
}

#[test]
fn unavoidable_failure_is_recognised() {
    let config = PongConfig::default();
    // The ball is two ticks from the line, far from the paddle: nothing can reach it.
    let initial = PongState {
        ball_x: 0.9,
        ball_y: 0.025,
        ball_vx: 0.0,
        ball_vy: -0.015,
        paddle_x: 0.2,
        opponent_x: 0.9,
        step: 60,
    };
    let failure = Trajectory {
        id: 1,
        serve_seed: None,
        policy_version: 0,
        initial_state: initial,
        actions: vec![Action::Stay; 2],
    };
    let mut diagnoser = Diagnoser::new(config, DiagnosisConfig::default()).unwrap();
    let d = diagnoser.diagnose(&poor_policy(), &failure, LabelSource::Rollout).unwrap();
    assert!(d.unavoidable());
    assert!(d.labels.is_empty());
    assert!(d.cost.smt_checks > 0);
}

#[test]
fn the_z3_check_keeps_forbidden_actions_out_of_the_labels() {
    let config = PongConfig::default();
    let (lo, hi) = config.paddle_range();
    // A policy that always pushes left pins the paddle to the left wall.
    let mut policy = poor_policy();
    policy.net.update_layers(|layers| {
        let last = layers.len() - 1;
        layers[last].weights.fill(0.0);
        layers[last].bias.assign(&ndarray::arr1(&[1.0, 0.0, 0.0]));
    });
    let mut diagnoser = Diagnoser::new(config.clone(), DiagnosisConfig::default()).unwrap();
    let mut refusals = 0;
    for failure in failures(&policy, 20) {
        let d = diagnoser.diagnose(&policy, &failure, LabelSource::Rollout).unwrap();
        refusals += d.cost.smt_refusals;
        for label in &d.labels {
            match label.action {
                Action::Left => assert!(label.state.paddle_x > lo, "{label:?}"),
                Action::Right => assert!(label.state.paddle_x < hi, "{label:?}"),
                Action::Stay => {}
            }
        }
    }
    assert!(refusals > 0, "pinned to the wall, Left must be refused somewhere");
}

#[test]
fn same_input_same_labels() {
    let policy = poor_policy();
    let failure = &failures(&policy, 3)[2];
    let run = || {
        let mut diagnoser =
            Diagnoser::new(PongConfig::default(), DiagnosisConfig::default()).unwrap();
        let mut d = diagnoser.diagnose(&policy, failure, LabelSource::Rollout).unwrap();
        d.cost.wall_seconds = 0.0;
        d
    };
    assert_eq!(run(), run());
}

#[test]
fn trajectories_that_are_not_failures_of_this_game_are_refused() {
    let config = PongConfig::default();
    let policy = poor_policy();
    let mut diagnoser = Diagnoser::new(config.clone(), DiagnosisConfig::default()).unwrap();
    let oracle = crate::controllers::Oracle::new(config.clone());
    let initial = serve(&config, 3);
    let mut state = initial;
    let mut actions = Vec::new();
    loop {
        let a = oracle.act(&state);
        actions.push(a);
        if advance(&config, &mut state, a).done() {
            break;
        }
    }
    let returned = Trajectory {
        id: 0,
        serve_seed: Some(3),
        policy_version: 0,
        initial_state: initial,
        actions,
    };
    let mut err = |t: &Trajectory| {
        diagnoser.diagnose(&policy, t, LabelSource::Rollout).unwrap_err().to_string()
    };
    let e = err(&returned);
    assert!(e.contains("does not end in a failure"), "{e}");
    let mut too_long = returned.clone();
    too_long.actions.push(Action::Stay);
    assert!(err(&too_long).contains("does not match the simulator"));
    let mut too_short = returned.clone();
    too_short.actions.pop();
    assert!(err(&too_short).contains("still in play"));
    let mut invalid = returned;
    invalid.initial_state.ball_y = -1.0;
    assert!(err(&invalid).contains("invalid"));
}
