//! The paper's central claim on fmrl's Pong, as a test: a poor REINFORCE policy (at least 10%
//! of held-out serves missed) is repaired by DAgger with the diagnosis expert until it misses
//! none of the 10,000 held-out serves, with at most 5,000 expert labels. Default settings
//! throughout; the held-out serves are never seen by training or validation.

use fmrl_core::controllers::PolicyController;
use fmrl_core::dagger::{self, DaggerConfig};
use fmrl_core::eval::evaluate;
use fmrl_core::pong::PongConfig;
use fmrl_core::reinforce::{self, ReinforceConfig};
use fmrl_core::seeds::{Purpose, SeedStream, HELD_OUT_SEED};

#[test]
fn dagger_reaches_zero_held_out_misses_from_a_poor_reinforce_policy() {
    let pong = PongConfig::default();
    let held_out = SeedStream::new(HELD_OUT_SEED, Purpose::Evaluation);
    let warm_up = ReinforceConfig { env_steps: 3_000_000, ..ReinforceConfig::default() };
    let (poor, _) = reinforce::train(&pong, &warm_up, None, &mut |_, _| {}).unwrap();
    let before = evaluate(&pong, &mut PolicyController::new(&poor), held_out, 10_000).unwrap();
    assert!(
        before.miss_rate >= 0.10,
        "the starting policy must be poor, misses {:.3}",
        before.miss_rate
    );

    let config = DaggerConfig::default();
    let outcome = dagger::train(&pong, &config, poor, &mut |_, _| {}).unwrap();
    let after =
        evaluate(&pong, &mut PolicyController::new(&outcome.policy), held_out, 10_000).unwrap();
    println!(
        "held-out misses {} -> {} with {} labels, {} diagnosis ticks, {} iterations",
        before.misses,
        after.misses,
        outcome.dataset.len(),
        outcome.totals.diagnosis_steps,
        outcome.iterations.len()
    );
    assert_eq!(after.misses, 0, "stop {:?}, iterations {:?}", outcome.stop, outcome.iterations);
    assert!(outcome.dataset.len() <= 5_000);
    assert_eq!(outcome.totals.labels, outcome.dataset.len());
    // Provenance: every label names a diagnosed failure and an earlier policy version.
    assert!(outcome
        .dataset
        .labels()
        .iter()
        .all(|l| l.provenance.policy_version < outcome.policy.version));
}
