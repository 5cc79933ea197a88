//! The paper's pipeline on fmrl's Pong, as a test: a poor REINFORCE policy (at least 10% of
//! held-out serves missed) is repaired by DAgger with the diagnosis expert until it misses none
//! of the 10,000 held-out serves, with at most 5,000 expert labels. The run stops on a rollout
//! that found no failure, and its totals are the sum of its iterations' and that rollout's.
//! Then every pair of its D gets a verdict at the default eta (none unknown), verification finds
//! genuine counterexamples that the held-out serves did not show. Algorithm 3 as the paper
//! writes it reduces their number on the D it leaves; fmrl's fix keeps every label of D, labels
//! the counterexample states themselves, and takes no refit that misses more validation serves.
//! Default settings throughout; the held-out serves are never seen by training or validation.

use fmrl_core::controllers::PolicyController;
use fmrl_core::dagger::{self, DaggerConfig};
use fmrl_core::dataset::LabelSource;
use fmrl_core::eval::evaluate;
use fmrl_core::pong::PongConfig;
use fmrl_core::reinforce::{self, ReinforceConfig};
use fmrl_core::seeds::{Purpose, SeedStream, HELD_OUT_SEED};
use fmrl_core::verify::repair::{repair, RepairConfig, RepairRule};
use fmrl_core::verify::{verify_dataset, VerifyConfig, VerifySummary};

#[test]
fn dagger_repairs_reinforce_and_verification_guides_a_further_repair() {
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
    let mut iterations = Vec::new();
    let outcome =
        dagger::train(&pong, &config, poor, &mut |it, _| iterations.push(it.clone())).unwrap();
    // The run ends on a rollout that found no failure, and its totals are the sum of the
    // iterations' figures and that rollout's.
    assert_eq!(outcome.stop, dagger::StopReason::NoFailuresFound, "{:?}", outcome.iterations);
    let clean = outcome.clean_rollout.expect("the rollout that ended the run");
    assert_eq!(clean.serves, config.max_serves_per_iteration);
    let t = &outcome.totals;
    let sum = |f: fn(&dagger::IterationReport) -> u64| iterations.iter().map(f).sum::<u64>();
    assert_eq!(t.serves, sum(|i| i.serves) + clean.serves);
    assert_eq!(t.rollout_steps, sum(|i| i.rollout_steps) + clean.rollout_steps);
    assert_eq!(t.diagnosis_steps, sum(|i| i.diagnosis.sim_steps));
    assert_eq!(t.failures, sum(|i| i.failures as u64));
    let last = iterations.last().unwrap();
    assert_eq!(t.all_steps(), last.simulator_steps_so_far + clean.rollout_steps);
    assert!(outcome.returned_iteration <= iterations.len());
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

    // Verification of every pair of D, then Algorithm 3.
    let config = VerifyConfig::default();
    let results =
        verify_dataset(&pong, &outcome.policy, &outcome.dataset, &config, &|_| {}).unwrap();
    let before = VerifySummary::of(&results);
    println!("verification: {before:?}");
    assert_eq!(before.queries, outcome.dataset.len());
    assert_eq!(before.unknown, 0, "every query gets a verdict");
    assert!(before.genuine > 0, "verification finds failures the held-out serves did not show");
    let paper = RepairConfig { rule: RepairRule::Paper, ..RepairConfig::default() };
    let repaired =
        repair(&pong, outcome.policy.clone(), outcome.dataset.clone(), &paper, &mut |_| {})
            .unwrap();
    let after = VerifySummary::of(&repaired.after);
    println!("after the paper's repair: {after:?}");
    assert!(after.genuine < before.genuine, "{} -> {}", before.genuine, after.genuine);

    let fixed = RepairConfig::default();
    assert_eq!(fixed.rule, RepairRule::Anchored);
    let anchored =
        repair(&pong, outcome.policy.clone(), outcome.dataset.clone(), &fixed, &mut |_| {})
            .unwrap();
    println!("after the fixed repair: {:?}", VerifySummary::of(&anchored.after));
    assert!(!anchored.rounds.is_empty());
    let kept = |l: &fmrl_core::dataset::ExpertLabel| {
        anchored.dataset.labels().iter().any(|m| m.state == l.state && m.action == l.action)
    };
    assert!(outcome.dataset.labels().iter().all(kept), "every label of D is kept");
    for r in &anchored.rounds {
        let (old, new) = r.validation_misses.expect("the fixed rule validates every refit");
        assert_eq!(r.rejected, new > old, "{r:?}");
        assert_eq!(r.labels_removed, 0);
    }
    // A genuine counterexample that diagnosis corrected labels its own state.
    let first = &anchored.rounds[0];
    if first.summary.genuine > first.unavoidable {
        let cx_states = anchored.dataset.labels().iter().filter(|l| {
            l.provenance.source == LabelSource::Counterexample && l.provenance.step == 0
        });
        assert!(cx_states.count() > 0);
    }
    let verdicts = |r: &[fmrl_core::verify::QueryResult]| {
        r.iter().map(|q| q.verdict.clone()).collect::<Vec<_>>()
    };
    assert_eq!(
        verdicts(&repaired.before),
        verdicts(&results),
        "repair starts from the same verification"
    );
    assert_eq!(verdicts(&anchored.before), verdicts(&results));
}
