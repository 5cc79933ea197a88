//! The pipeline's work in one process, phase after phase, through the core functions the nodes
//! call: REINFORCE for the learner's tick budget, DAgger (Algorithm 1) with its parameters,
//! verification and repair (Algorithm 3) of its D, then certification of the result over the
//! learner's region with the same budget, and the independent checker. Set beside a launch with
//! the same parameters, it shows what running the pipeline as processes over DDS costs.
//!
//! A certification with failing boxes sends DAgger on as in the learner: their serves that
//! the policy misses (a DAgger iteration's worth at a time, spread over the boxes) are
//! diagnosed and fitted until a refit misses none of them or the refits run out, and the
//! refit is verified and certified again, up to the certification rounds. It is not the
//! learner's state machine: DAgger and repair run as `fmrl train dagger` and `fmrl repair` do,
//! so iteration counts may differ from a launch's; each phase reports what it did, so the two
//! can be compared item by item.

use std::time::Instant;

use serde::Serialize;

use super::certification::REFIT_PROBES;
use super::PipelineConfig;
use crate::certify::cert::{policy_id, Certificate, Counts, Fractions};
use crate::certify::check::{check, Checked};
use crate::certify::prove::Subject;
use crate::certify::search::{
    certify_region, failing_probes, missed_serves, sort_leaves, still_missed, SearchOptions,
};
use crate::certify::serve_failure;
use crate::dagger::{self, StopReason};
use crate::dataset::LabelSource;
use crate::diagnosis::Diagnoser;
use crate::policy::{ForwardScratch, Policy, DEFAULT_HIDDEN};
use crate::pong::PongConfig;
use crate::reinforce;
use crate::seeds::{Purpose, SeedStream};
use crate::verify::repair;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Why the sequential run stopped.
#[derive(Debug, thiserror::Error)]
pub enum SequentialError {
    /// The initial policy or REINFORCE could not start.
    #[error("REINFORCE: {0}")]
    Reinforce(#[from] reinforce::ReinforceError),
    /// DAgger failed.
    #[error("DAgger: {0}")]
    Dagger(#[from] dagger::DaggerError),
    /// Verification or repair failed.
    #[error("verification: {0}")]
    Repair(#[from] repair::RepairError),
    /// The initial policy could not be made.
    #[error("initial policy: {0}")]
    Policy(#[from] crate::policy::PolicyError),
    /// The training game is not a game (its catch margin).
    #[error("catch_margin: {0}")]
    Game(#[from] crate::pong::PongError),
}

/// One phase's wall time.
#[derive(Clone, Debug, Serialize)]
pub struct PhaseTime {
    /// `reinforce`, `dagger`, `verify`, `certify` or `check`; after a certification with
    /// failing boxes, `dagger`, `verify` and `certify` come again.
    pub phase: &'static str,
    /// Wall seconds.
    pub seconds: f64,
}

/// What the sequential run did and how long each phase took.
#[derive(Clone, Debug, Serialize)]
pub struct SequentialRun {
    /// The phases in order (a phase the configuration skips is absent).
    pub phases: Vec<PhaseTime>,
    /// Wall seconds of all phases.
    pub wall_seconds: f64,
    /// REINFORCE ticks.
    pub reinforce_steps: u64,
    /// DAgger iterations run (up to the certification's refits more after each certification
    /// that sent DAgger on).
    pub dagger_iterations: usize,
    /// Why DAgger's first run stopped.
    pub dagger_stop: StopReason,
    /// |D| after repair.
    pub labels: usize,
    /// Refits by Algorithm 3, over every verification.
    pub repairs: usize,
    /// Certifications made (each with failing boxes sends DAgger on, up to the rounds).
    pub certifications: usize,
    /// The certificate's boxes per status (absent without a certification budget).
    pub counts: Option<Counts>,
    /// Its fractions of the region.
    pub fractions: Option<Fractions>,
    /// The checker's verdict: `accepted`, or the flaw it found.
    pub checker: Option<String>,
}

/// Runs `config`'s work in this process, training in its game
/// ([`PipelineConfig::training_game`]) and certifying `pong` on `threads` threads.
pub fn run(
    pong: &PongConfig,
    config: &PipelineConfig,
    threads: usize,
) -> Result<SequentialRun, SequentialError> {
    let mut phases = Vec::new();
    let mut timed = |phase: &'static str, started: Instant| {
        phases.push(PhaseTime { phase, seconds: started.elapsed().as_secs_f64() });
    };
    let training = config.training_game(pong)?;
    // The learner's initial weights.
    let mut policy = Policy::new_random(pong, &DEFAULT_HIDDEN, config.reinforce.seed)?;
    let mut reinforce_steps = 0;
    if config.reinforce.env_steps > 0 {
        let started = Instant::now();
        let (trained, stats) =
            reinforce::train(&training, &config.reinforce, Some(policy), &mut |_, _| {})?;
        policy = trained;
        reinforce_steps = stats.env_steps;
        timed("reinforce", started);
    }
    let started = Instant::now();
    let dagger = dagger::train(&training, &config.dagger, policy, &mut |_, _| {})?;
    timed("dagger", started);
    let mut dagger_iterations = dagger.iterations.len();
    let mut dataset = dagger.dataset;
    let mut policy = dagger.policy;
    let mut repairs = 0;
    let mut certifications = 0;
    let mut diagnoser = Diagnoser::new(training.clone(), config.repair.diagnosis.clone())
        .map_err(repair::RepairError::from)?;
    let mut rng = ChaCha8Rng::seed_from_u64(
        SeedStream::new(config.dagger.seed, Purpose::Noise).serve_seed(1),
    );
    let mut scratch = ForwardScratch::default();
    let certify = &config.certification;
    let certificate = loop {
        let started = Instant::now();
        let repaired = repair::repair(&training, policy, dataset, &config.repair, &mut |_| {})?;
        timed("verify", started);
        repairs += repaired.rounds.len();
        (policy, dataset) = (repaired.policy, repaired.dataset);
        if certify.budget_seconds <= 0.0 {
            break None;
        }
        let started = Instant::now();
        let region = certify.region_in(pong);
        let options = SearchOptions {
            threads,
            time_limit_seconds: Some(certify.budget_seconds),
            ..SearchOptions::default()
        };
        let mut result =
            certify_region(pong, &Subject::policy(policy.clone()), &region, &options, &|_| {});
        sort_leaves(&mut result.leaves);
        let cert = Certificate::new(policy_id(&policy), pong, &region, &options, &result);
        timed("certify", started);
        certifications += 1;
        if missed_serves(&result.leaves).is_empty() || certifications >= certify.rounds {
            break Some(cert);
        }
        // As the learner does: the failing boxes' serves are diagnosed and fitted, a DAgger
        // iteration's worth at a time, while the refit still misses some of them and refits
        // remain; the refit is then verified and certified again.
        let started = Instant::now();
        let probes = failing_probes(&result.leaves, REFIT_PROBES);
        let limit = config.dagger.failures_per_iteration;
        for _ in 0..certify.refits {
            let missed = still_missed(pong, &policy, &probes, limit);
            if missed.is_empty() {
                break;
            }
            for (id, serve) in missed.iter().enumerate() {
                let Some(t) = serve_failure(pong, &policy, serve, id as u64, &mut scratch) else {
                    continue;
                };
                let d = diagnoser
                    .diagnose(&policy, &t, LabelSource::Rollout)
                    .map_err(repair::RepairError::from)?;
                dataset.aggregate(&d.labels, config.dagger.max_labels);
            }
            let version = policy.version;
            policy = dagger::fit(policy, &dataset, &config.dagger.fit, &mut rng);
            policy.version = version + 1;
            dagger::validate(&training, &config.dagger, &policy)
                .map_err(dagger::DaggerError::from)?;
            dagger_iterations += 1;
        }
        timed("dagger", started);
    };
    let (mut counts, mut fractions, mut checker) = (None, None, None);
    if let Some(cert) = certificate {
        let started = Instant::now();
        checker = Some(match check(&cert, &Checked::Policy(&policy)) {
            Ok(_) => "accepted".to_string(),
            Err(flaw) => flaw.to_string(),
        });
        timed("check", started);
        counts = Some(cert.header.counts);
        fractions = Some(cert.header.fractions);
    }
    Ok(SequentialRun {
        wall_seconds: phases.iter().map(|p| p.seconds).sum(),
        phases,
        reinforce_steps,
        dagger_iterations,
        dagger_stop: dagger.stop,
        labels: dataset.len(),
        repairs,
        certifications,
        counts,
        fractions,
        checker,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::certify::ball::band_boxes;
    use crate::certify::ServeSpace;
    use crate::pipeline::certification::CertificationConfig;
    use crate::verify::repair::RepairConfig;

    /// A short run of every phase, in order: a barely trained policy fails somewhere in the
    /// region, so its certification sends DAgger on once (for its refits), and the second
    /// certificate (the last of two rounds) is decided into boxes the checker accepts.
    #[test]
    fn every_phase_runs_in_order_and_a_failing_certificate_sends_dagger_on() {
        let pong = PongConfig::default();
        let space = ServeSpace::of(&pong);
        let band = band_boxes(&pong, &space.bounds)[0].1;
        let mut config = PipelineConfig {
            reinforce: reinforce::ReinforceConfig { env_steps: 20_000, ..Default::default() },
            dagger: dagger::DaggerConfig {
                max_iterations: 1,
                failures_per_iteration: 4,
                max_serves_per_iteration: 500,
                validation_serves: 200,
                ..Default::default()
            },
            repair: RepairConfig { rounds: 0, ..RepairConfig::default() },
            certification: CertificationConfig {
                budget_seconds: 1.0,
                region: Some(band),
                rounds: 2,
                refits: 2,
                ..Default::default()
            },
            certify_only: false,
            catch_margin: 0.0,
        };
        config.repair.verify.threads = 1;
        let run = run(&pong, &config, 1).unwrap();
        let names: Vec<&str> = run.phases.iter().map(|p| p.phase).collect();
        let once = ["reinforce", "dagger", "verify", "certify"];
        assert_eq!(names, [&once[..], &once[1..], &["check"]].concat(), "{run:?}");
        // DAgger's one iteration, then both refits: a barely trained policy refitted once still
        // misses serves of its failing boxes.
        assert_eq!((run.certifications, run.dagger_iterations), (2, 1 + 2));
        let sum: f64 = run.phases.iter().map(|p| p.seconds).sum();
        assert_eq!(run.wall_seconds, sum);
        assert!(run.reinforce_steps >= 20_000);
        assert_eq!(run.checker.as_deref(), Some("accepted"));
        let f = run.fractions.unwrap();
        assert!((f.certified + f.failing + f.open - 1.0).abs() < 1e-9, "{f:?}");
        assert!(run.counts.unwrap().total() > 0);
    }
}
