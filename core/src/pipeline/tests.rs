//! The learner's state machine driven by in-process stand-ins for the other nodes (the same
//! core code the nodes run): a simulator that honours the quotas, two diagnosers and two
//! verifiers, with every fifth message delivered twice.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::delivery::owner;
use crate::diagnosis::{Diagnoser, DiagnosisConfig};
use crate::policy::ForwardScratch;
use crate::pong::{advance, serve, Action};
use crate::reinforce::sample_action;
use crate::trajectory::record_serve;
use crate::verify::repair::counterexample_failure;
use crate::verify::{verify_share, CounterexampleClass, Share, Verdict, VerifyConfig};

fn small_config() -> PipelineConfig {
    PipelineConfig {
        reinforce: ReinforceConfig { env_steps: 300_000, ..ReinforceConfig::default() },
        dagger: DaggerConfig {
            max_iterations: 6,
            failures_per_iteration: 15,
            max_serves_per_iteration: 3_000,
            validation_serves: 1_000,
            max_labels: 3_000,
            ..DaggerConfig::default()
        },
        repair: RepairConfig {
            rounds: 2,
            verify: VerifyConfig { threads: 1, ..VerifyConfig::default() },
            ..RepairConfig::default()
        },
        certification: CertificationConfig { budget_seconds: 0.0, ..Default::default() },
        certify_only: false,
        catch_margin: 0.0,
    }
}

/// The network around the learner.
struct World {
    pong: PongConfig,
    rng: ChaCha8Rng,
    scratch: ForwardScratch,
    next_serve: u64,
    sequences: BTreeMap<&'static str, u64>,
    sent: u64,
    duplicates_sent: u64,
    diagnosed_by: BTreeMap<MessageKey, u32>,
    verified_queries: Vec<u32>,
}

impl World {
    fn key(&mut self, producer: &'static str) -> MessageKey {
        let s = self.sequences.entry(producer).or_default();
        *s += 1;
        MessageKey::new(producer, *s - 1)
    }

    /// Delivers through `f`, every fifth message twice.
    fn deliver(
        &mut self,
        learner: &mut Learner,
        f: impl Fn(&mut Learner) -> Result<Vec<Command>, PipelineError>,
    ) -> Vec<Command> {
        self.sent += 1;
        let mut commands = f(learner).unwrap();
        if self.sent.is_multiple_of(5) {
            self.duplicates_sent += 1;
            assert!(f(learner).unwrap().is_empty(), "a duplicate must change nothing");
        }
        commands.dedup();
        commands
    }

    fn play(&mut self, policy: &Policy, sample: bool) -> (Trajectory, Outcome) {
        let seed = SeedStream::new(7, Purpose::Training).serve_seed(self.next_serve);
        self.next_serve += 1;
        if !sample {
            return record_serve(&self.pong, policy, seed, self.next_serve);
        }
        let mut state = serve(&self.pong, seed);
        let initial_state = state;
        let mut actions: Vec<Action> = Vec::new();
        loop {
            let a = sample_action(policy, &state.observation(), &mut self.scratch, &mut self.rng);
            actions.push(a);
            if let Some(outcome) = advance(&self.pong, &mut state, a).outcome {
                let t = Trajectory {
                    id: self.next_serve,
                    serve_seed: Some(seed),
                    policy_version: policy.version,
                    initial_state,
                    actions,
                };
                return (t, outcome);
            }
        }
    }
}

#[test]
fn the_learner_runs_every_phase_to_a_verified_policy() {
    run_pipeline(false);
}

/// A learner replaced by its restored checkpoint before every publication (as a learner killed
/// and restarted there would be) ends in exactly the state of one that never stopped: the
/// checkpoint holds everything that matters.
#[test]
fn a_learner_restored_at_every_publication_ends_as_one_that_never_stopped() {
    let never_stopped = run_pipeline(false).checkpoint();
    let restored = run_pipeline(true).checkpoint();
    assert!(never_stopped.len() > 10_000);
    // Everything but the verifiers' measured times, which no two runs share.
    fn untimed(bytes: &[u8]) -> serde_json::Value {
        fn strip(v: &mut serde_json::Value) {
            match v {
                serde_json::Value::Object(m) => {
                    m.retain(|k, _| !k.ends_with("_seconds"));
                    m.values_mut().for_each(strip);
                }
                serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
                _ => {}
            }
        }
        let mut v = serde_json::from_slice(bytes).unwrap();
        strip(&mut v);
        v
    }
    assert!(untimed(&never_stopped) == untimed(&restored), "the restored learner's state differs");
    let bad = Learner::restore(b"{}", &PongConfig::default(), &small_config());
    assert!(matches!(bad, Err(CheckpointError::Format(_))));
    let other = PipelineConfig {
        dagger: DaggerConfig { max_iterations: 1, ..small_config().dagger },
        ..small_config()
    };
    let mismatch = Learner::restore(&never_stopped, &PongConfig::default(), &other);
    assert!(matches!(mismatch, Err(CheckpointError::Mismatch(_))));
}

/// The whole pipeline against the world; with `resume`, the learner is replaced by its restored
/// checkpoint whenever it has something to publish.
fn run_pipeline(resume: bool) -> Learner {
    let pong = PongConfig::default();
    let init = Policy::new_random(&pong, &crate::policy::DEFAULT_HIDDEN, 3).unwrap();
    let mut learner = Learner::new(pong.clone(), small_config(), init).unwrap();
    let mut world = World {
        pong: pong.clone(),
        rng: ChaCha8Rng::seed_from_u64(5),
        scratch: ForwardScratch::default(),
        next_serve: 0,
        sequences: BTreeMap::new(),
        sent: 0,
        duplicates_sent: 0,
        diagnosed_by: BTreeMap::new(),
        verified_queries: Vec::new(),
    };
    let mut diagnosers: Vec<Diagnoser> =
        (0..2).map(|_| Diagnoser::new(pong.clone(), DiagnosisConfig::default()).unwrap()).collect();
    let mut published: Vec<u64> = Vec::new();
    let mut pending = learner.start().unwrap();
    let mut played_at_version = (learner.policy().version, 0u64, 0u32);
    for _ in 0..2_000_000 {
        if pending.contains(&Command::Finished) {
            break;
        }
        if resume && !pending.is_empty() {
            learner = Learner::restore(&learner.checkpoint(), &pong, &small_config()).unwrap();
        }
        if pending.contains(&Command::PublishPolicy) {
            let last = published.last().copied();
            assert!(last.is_none_or(|v| learner.policy().version > v), "versions only grow");
            published.push(learner.policy().version);
        }
        if pending.contains(&Command::PublishDataset) {
            pending = run_round(&mut learner, &mut world, &mut diagnosers);
            continue;
        }
        pending = Vec::new();
        let phase = learner.phase();
        let policy = learner.policy().clone();
        if played_at_version.0 != policy.version {
            played_at_version = (policy.version, 0, 0);
        }
        let (serves, failures) = learner.quotas();
        let over = |n: u64, quota: u64| quota > 0 && n >= quota;
        if over(played_at_version.1, serves)
            || over(u64::from(played_at_version.2), u64::from(failures))
        {
            panic!(
                "the learner waits in {:?} at {:?} although everything was answered: {}",
                learner.phase(),
                played_at_version,
                learner.waiting_for()
            );
        }
        let (trajectory, outcome) = world.play(&policy, phase == Phase::Reinforce);
        played_at_version.1 += 1;
        let key = world.key("/sim");
        pending
            .extend(world.deliver(&mut learner, |l| l.on_trajectory(&key, &trajectory, outcome)));
        if phase == Phase::Dagger && outcome == Outcome::Missed {
            played_at_version.2 += 1;
            let event = world.key("/sim-failures");
            pending.extend(
                world.deliver(&mut learner, |l| l.on_failure(&event, &key, policy.version)),
            );
            let worker = owner(&key, 2);
            assert!(world.diagnosed_by.insert(key.clone(), worker).is_none());
            let d = diagnosers[worker as usize]
                .diagnose(&policy, &trajectory, LabelSource::Rollout)
                .unwrap();
            let answer = DiagnosisAnswer {
                failure: key,
                policy_version: policy.version,
                source: LabelSource::Rollout,
                labels: d.labels,
                sim_steps: d.cost.sim_steps,
                smt_checks: d.cost.smt_checks,
            };
            let answer_key = world.key(if worker == 0 { "/diag0" } else { "/diag1" });
            pending.extend(
                world.deliver(&mut learner, |l| l.on_diagnosis(&answer_key, answer.clone())),
            );
        }
    }
    assert_eq!(learner.phase(), Phase::Done, "{}", learner.waiting_for());
    let report = learner.report();
    assert_eq!(report.duplicates, world.duplicates_sent);
    assert_eq!(report.answered_twice, 0);
    assert!(report.missing_sequences.values().all(|&m| m == 0), "{:?}", report.missing_sequences);
    assert_eq!(report.failures_seen, report.dagger_totals.failures);
    assert!(report.answers_by_producer.contains_key("/diag1"));
    assert!(report.reinforce.env_steps >= 300_000);
    assert!(!report.iterations.is_empty() && !report.rounds.is_empty());
    let initial = report.initial_validation.as_ref().unwrap().misses;
    let after_dagger = report.dagger_validation.as_ref().unwrap().misses;
    assert!(after_dagger < initial / 2, "DAgger: {initial} -> {after_dagger} validation misses");
    // Every query of every round was answered by exactly one verifier.
    let total_queries: usize = report.rounds.iter().map(|r| r.queries).sum();
    assert_eq!(world.verified_queries.len(), total_queries);
    for r in &report.rounds {
        assert_eq!(r.summary.queries, r.queries);
        assert_eq!(r.unanswered, 0);
    }
    for r in report.rounds.iter().filter(|r| r.repaired_validation_misses.is_some()) {
        let excluded = r.queries_excluded > 0;
        assert_eq!(excluded, r.summary.benign > 0, "benign pairs leave the queries: {r:?}");
    }
    // Benign pairs stay in D: D only grows.
    assert!(report.rounds.windows(2).all(|w| w[1].queries <= w[0].queries + w[0].labels_added));
    // A refused repair ends verification; an accepted one misses no more validation serves
    // than the policy of its round.
    let mut baseline = report.dagger_validation.as_ref().unwrap().misses;
    for (i, r) in report.rounds.iter().enumerate() {
        if r.repair_rejected {
            assert_eq!(i, report.rounds.len() - 1);
            assert!(r.repaired_validation_misses.unwrap() > baseline);
        } else if let Some(m) = r.repaired_validation_misses {
            assert!(m <= baseline);
            baseline = m;
        }
    }
    assert!(learner.dagger_policy().is_some());
    learner
}

/// One verification round by two verifiers; their counterexamples answered by the diagnoser
/// that owns each, every answer before the reports.
fn run_round(
    learner: &mut Learner,
    world: &mut World,
    diagnosers: &mut [Diagnoser],
) -> Vec<Command> {
    let policy = learner.policy().clone();
    let labels = learner.queries();
    let config = VerifyConfig { threads: 1, ..VerifyConfig::default() };
    let mut commands = Vec::new();
    let mut reports = Vec::new();
    for worker in 0..2usize {
        let share = Share { worker, workers: 2 };
        let results = verify_share(&world.pong, &policy, &labels, share, &config, &|_| {}).unwrap();
        for r in &results {
            world.verified_queries.push(r.index as u32);
            let Verdict::Counterexample { state, class, .. } = &r.verdict else { continue };
            let cx_key = world.key(if worker == 0 { "/ver0" } else { "/ver1" });
            let owner = owner(&cx_key, 2) as usize;
            match class {
                CounterexampleClass::Genuine => {
                    let failure = counterexample_failure(
                        &world.pong,
                        &policy,
                        state,
                        r.index as u64,
                        &mut world.scratch,
                    );
                    let d = diagnosers[owner]
                        .diagnose(&policy, &failure, LabelSource::Counterexample)
                        .unwrap();
                    let answer = DiagnosisAnswer {
                        failure: cx_key,
                        policy_version: policy.version,
                        source: LabelSource::Counterexample,
                        labels: d.labels,
                        sim_steps: d.cost.sim_steps,
                        smt_checks: d.cost.smt_checks,
                    };
                    let k = world.key("/diag0");
                    commands.extend(world.deliver(learner, |l| l.on_diagnosis(&k, answer.clone())));
                }
                CounterexampleClass::Benign => {
                    let removal = Removal {
                        counterexample: cx_key,
                        policy_version: policy.version,
                        state: r.state,
                    };
                    // The same producer as the labels above, with its own sequence on this topic.
                    let k = world.key("/diag0-edits");
                    let k = MessageKey::new("/diag0", k.sequence);
                    commands.extend(world.deliver(learner, |l| l.on_removal(&k, removal.clone())));
                }
                CounterexampleClass::FloatArtifact => {}
            }
        }
        reports.push(ShareReport {
            policy_version: policy.version,
            round: learner.round(),
            worker: worker as u32,
            workers: 2,
            query_indices: results.iter().map(|r| r.index as u32).collect(),
            summary: VerifySummary::of(&results),
        });
    }
    assert!(commands.is_empty(), "the round must wait for both shares");
    for report in reports {
        let k = world.key("/ver-reports");
        commands.extend(world.deliver(learner, |l| l.on_share_report(&k, report.clone())));
    }
    commands
}

fn dagger_only() -> PipelineConfig {
    let mut config = small_config();
    config.reinforce.env_steps = 0;
    config.dagger.failures_per_iteration = 2;
    config
}

#[test]
fn an_iteration_waits_for_its_diagnoses_unless_told_to_give_up() {
    let pong = PongConfig::default();
    let init = Policy::new_random(&pong, &crate::policy::DEFAULT_HIDDEN, 4).unwrap();
    let mut learner = Learner::new(pong.clone(), dagger_only(), init).unwrap();
    assert_eq!(learner.start().unwrap(), vec![Command::PublishPolicy]);
    assert_eq!(learner.phase(), Phase::Dagger);
    let version = learner.policy().version;
    let mut misses = 0;
    for seed in 0..10_000u64 {
        let (t, outcome) = record_serve(&pong, learner.policy(), seed, seed);
        let commands = learner.on_trajectory(&MessageKey::new("/sim", seed), &t, outcome).unwrap();
        assert!(commands.is_empty(), "no diagnosis has come yet");
        if outcome == Outcome::Missed {
            let event = MessageKey::new("/sim-failures", misses as u64);
            let key = MessageKey::new("/sim", seed);
            assert!(learner.on_failure(&event, &key, version).unwrap().is_empty());
            misses += 1;
        }
        if misses == 2 {
            break;
        }
    }
    assert_eq!(misses, 2, "a random policy misses");
    assert!(learner.waiting_for().contains("2 awaiting diagnosis"), "{}", learner.waiting_for());
    assert_eq!(learner.give_up_waiting().unwrap(), vec![Command::PublishPolicy]);
    assert_eq!(learner.policy().version, version + 1);
    assert_eq!(learner.report().iterations[0].undiagnosed, 2);
    // Failure event 1 of the simulator is skipped: it shows as missing.
    let stale = learner.policy().version - 1;
    learner
        .on_failure(&MessageKey::new("/sim-failures", 3), &MessageKey::new("/sim", 99), stale)
        .unwrap();
    assert_eq!(learner.report().missing_sequences["failures"], 1);
}

#[test]
fn bad_inputs_are_refused_and_change_nothing() {
    let pong = PongConfig::default();
    let init = Policy::new_random(&pong, &crate::policy::DEFAULT_HIDDEN, 4).unwrap();
    let mut learner = Learner::new(pong.clone(), dagger_only(), init).unwrap();
    learner.start().unwrap();
    let (t, outcome) = record_serve(&pong, learner.policy(), 11, 11);
    let wrong = if outcome == Outcome::Missed { Outcome::Returned } else { Outcome::Missed };
    let err = learner.on_trajectory(&MessageKey::new("/sim", 0), &t, wrong).unwrap_err();
    assert!(matches!(err, PipelineError::OutcomeMismatch { .. }), "{err}");
    // A report outside verification is a late answer, not a crash.
    let report = ShareReport {
        policy_version: learner.policy().version,
        round: 1,
        worker: 3,
        workers: 2,
        query_indices: vec![],
        summary: VerifySummary::default(),
    };
    assert!(learner.on_share_report(&MessageKey::new("/v", 0), report).unwrap().is_empty());
    assert_eq!(learner.report().late_answers, 1);
    let mut config = dagger_only();
    config.dagger.max_labels = 0;
    assert!(matches!(
        Learner::new(pong, config, learner.policy().clone()),
        Err(PipelineError::Config(_))
    ));
}

/// A learner with a random policy brought into verification: one serve per DAgger iteration,
/// played until a miss, whose diagnosis closes the single iteration with some labels in D.
fn into_verification(config: PipelineConfig) -> Learner {
    let pong = PongConfig::default();
    let init = Policy::new_random(&pong, &crate::policy::DEFAULT_HIDDEN, 4).unwrap();
    let mut learner = Learner::new(pong.clone(), one_serve_iteration(config), init).unwrap();
    learner.start().unwrap();
    // One serve per iteration: play until a miss, diagnose it, and DAgger's single
    // iteration closes into verification with some labels in D.
    let mut diagnoser = Diagnoser::new(pong.clone(), DiagnosisConfig::default()).unwrap();
    for seed in 0..1000u64 {
        let policy = learner.policy().clone();
        let (t, outcome) = record_serve(&pong, &policy, seed, seed);
        let key = MessageKey::new("/sim", seed);
        let mut commands = learner.on_trajectory(&key, &t, outcome).unwrap();
        if outcome == Outcome::Missed {
            let event = MessageKey::new("/sim-failures", seed);
            commands.extend(learner.on_failure(&event, &key, policy.version).unwrap());
            let d = diagnoser.diagnose(&policy, &t, LabelSource::Rollout).unwrap();
            let answer = DiagnosisAnswer {
                failure: key,
                policy_version: policy.version,
                source: LabelSource::Rollout,
                labels: d.labels,
                sim_steps: 0,
                smt_checks: 0,
            };
            commands = learner.on_diagnosis(&MessageKey::new("/d", seed), answer).unwrap();
        }
        if commands.contains(&Command::PublishDataset) {
            break;
        }
    }
    assert_eq!(learner.phase(), Phase::Verify);
    learner
}

/// A serve `policy` misses (beyond those `into_verification` plays) and its diagnosis's labels.
fn repairable_miss(pong: &PongConfig, policy: &Policy) -> (Trajectory, Vec<ExpertLabel>) {
    let mut diagnoser = Diagnoser::new(pong.clone(), DiagnosisConfig::default()).unwrap();
    (5_000..10_000u64)
        .find_map(|seed| {
            let (t, outcome) = record_serve(pong, policy, seed, seed);
            let d = diagnoser.diagnose(policy, &t, LabelSource::Rollout).unwrap();
            (outcome == Outcome::Missed && !d.labels.is_empty()).then_some((t, d.labels))
        })
        .expect("a random policy misses a serve the diagnoser can repair")
}

/// `config` with a single DAgger iteration of one serve.
fn one_serve_iteration(mut config: PipelineConfig) -> PipelineConfig {
    config.dagger.max_serves_per_iteration = 1;
    config.dagger.max_iterations = 1;
    config
}

/// Both halves of D reported without a counterexample (as the verifiers' `sequence`-th
/// reports): the round ends verification.
fn close_verification(learner: &mut Learner, sequence: u64) -> Vec<Command> {
    let n = learner.dataset().len() as u32;
    let version = learner.policy().version;
    let share = |worker: u32| ShareReport {
        policy_version: version,
        round: 1,
        worker,
        workers: 2,
        query_indices: (0..n).filter(|i| i % 2 == worker).collect(),
        summary: VerifySummary::default(),
    };
    learner.on_share_report(&MessageKey::new("/v0", sequence), share(0)).unwrap();
    learner.on_share_report(&MessageKey::new("/v1", sequence), share(1)).unwrap()
}

#[test]
fn verification_shares_must_cover_d_exactly_once() {
    let mut learner = into_verification(dagger_only());
    let n = learner.dataset().len() as u32;
    assert!(n >= 2, "D has {n} labels");
    let version = learner.policy().version;
    let share = |worker: u32, indices: Vec<u32>| ShareReport {
        policy_version: version,
        round: 1,
        worker,
        workers: 2,
        query_indices: indices,
        summary: VerifySummary::default(),
    };
    let evens: Vec<u32> = (0..n).filter(|i| i % 2 == 0).collect();
    let odds: Vec<u32> = (0..n).filter(|i| i % 2 == 1).collect();
    // Worker 1 claiming worker 0's queries, or answering only part of its share, is refused.
    let mut stolen = odds.clone();
    stolen[0] = 0;
    assert!(learner.on_share_report(&MessageKey::new("/v1", 0), share(1, stolen)).is_err());
    let partial = odds[1..].to_vec();
    assert!(learner.on_share_report(&MessageKey::new("/v1", 1), share(1, partial)).is_err());
    assert!(learner
        .on_share_report(&MessageKey::new("/v0", 0), share(0, evens))
        .unwrap()
        .is_empty());
    let done = learner.on_share_report(&MessageKey::new("/v1", 2), share(1, odds)).unwrap();
    // No genuine counterexample was reported: the round ends the run.
    assert_eq!(done, vec![Command::Finished]);
    assert!(learner.report().verified);
}

/// A missed serve diagnosed only once verification has begun (its failure event was on its
/// way when the iteration closed) still gives D its labels, but only after the round: D is the
/// round's query set, so a label arriving mid-round must not change it.
#[test]
fn a_diagnosis_arriving_during_verification_joins_d_once_the_round_is_over() {
    let mut learner = into_verification(dagger_only());
    let pong = PongConfig::default();
    let policy = learner.policy().clone();
    let (t, labels) = repairable_miss(&pong, &policy);
    let fresh = labels.iter().filter(|l| !learner.dataset().labels().contains(l)).count();
    assert!(fresh > 0);
    let before = learner.dataset().len();
    let answer = DiagnosisAnswer {
        failure: MessageKey::new("/sim", t.id),
        policy_version: policy.version - 1,
        source: LabelSource::Rollout,
        labels,
        sim_steps: 0,
        smt_checks: 0,
    };
    assert!(learner.on_diagnosis(&MessageKey::new("/d", 9_999), answer).unwrap().is_empty());
    assert_eq!(learner.dataset().len(), before, "D is fixed while its round runs");
    assert_eq!(learner.report().late_answers, 1);
    // Held through a checkpoint, too.
    let config = one_serve_iteration(dagger_only());
    let mut learner = Learner::restore(&learner.checkpoint(), &pong, &config).unwrap();
    close_verification(&mut learner, 0);
    assert_eq!(learner.dataset().len(), before + fresh);
    assert_eq!(learner.report().late_labels, fresh);
}

/// A failure event that arrives after its iteration closed is still awaited: the run does not
/// finish before its diagnosis (whose labels join D), or before the answer timeout gives up.
#[test]
fn the_run_finishes_only_once_every_failure_seen_is_diagnosed() {
    let pong = PongConfig::default();
    for give_up in [false, true] {
        let mut learner = into_verification(dagger_only());
        let policy = learner.policy().clone();
        let (t, labels) = repairable_miss(&pong, &policy);
        let trajectory = MessageKey::new("/sim", t.id);
        let event = MessageKey::new("/sim-failures", 1_000);
        learner.on_failure(&event, &trajectory, policy.version - 1).unwrap();
        // Verification ends the run (no certification here), but one failure is undiagnosed.
        assert!(close_verification(&mut learner, 0).is_empty());
        assert_eq!(learner.phase(), Phase::Done);
        assert!(learner.awaiting_answers());
        assert!(learner.waiting_for().contains("1 failures awaiting"), "{}", learner.waiting_for());
        let before = learner.dataset().len();
        let commands = if give_up {
            learner.give_up_waiting().unwrap()
        } else {
            let answer = DiagnosisAnswer {
                failure: trajectory,
                policy_version: policy.version - 1,
                source: LabelSource::Rollout,
                labels,
                sim_steps: 0,
                smt_checks: 0,
            };
            learner.on_diagnosis(&MessageKey::new("/d", 9_999), answer).unwrap()
        };
        assert_eq!(commands, vec![Command::Finished]);
        assert!(!learner.awaiting_answers());
        assert_eq!(learner.dataset().len() > before, !give_up);
    }
}

/// After verification the learner certifies its policy with two verifiers that run the real
/// prover in process: each asks, is sent a task, answers and is sent the next; a duplicated
/// result is dropped, a result for another version is a late answer. Past the budget the
/// stage ends, and the leaves make a certificate the independent checker accepts.
#[test]
fn certification_hands_out_the_serve_space_and_ends_with_a_checked_certificate() {
    use crate::certify::check::{check, Checked};
    use crate::certify::pool::TaskResult;
    use crate::certify::prove::Subject;
    use crate::certify::search::{certify_region, SearchOptions};
    use std::time::Instant;

    let mut config = dagger_only();
    // One certification: its failing boxes end the run instead of sending it back to DAgger.
    config.certification = CertificationConfig {
        budget_seconds: 3.0,
        tasks: 8,
        task_seconds: 0.5,
        rounds: 1,
        ..Default::default()
    };
    let mut learner = into_verification(config);
    assert_eq!(close_verification(&mut learner, 0), vec![Command::PublishStatus]);
    assert_eq!(learner.phase(), Phase::Certify);
    let version = learner.policy().version;
    let subject = Subject::policy(learner.policy().clone());
    let pong = PongConfig::default();
    let mut sequence = [0u64; 2];
    let mut key = |w: usize| {
        sequence[w] += 1;
        MessageKey::new(["/v0", "/v1"][w], sequence[w] - 1)
    };
    let mut inbox: Vec<Assignment> = Vec::new();
    for w in 0..2 {
        let k = key(w);
        assert!(learner
            .on_certification_request(&k, version - 1, Instant::now())
            .unwrap()
            .is_empty());
        for c in learner.on_certification_request(&key(w), version, Instant::now()).unwrap() {
            let Command::SendTask(a) = c else { panic!("{c:?}") };
            inbox.push(a);
        }
    }
    assert_eq!(inbox.len(), 2);
    let mut finished = false;
    let mut turns = 0;
    while !finished {
        turns += 1;
        assert!(turns < 10_000, "the stage ends");
        let Some(a) = inbox.pop() else {
            finished = learner.on_clock(Instant::now()).contains(&Command::Finished);
            continue;
        };
        let w = usize::from(a.worker == "/v1");
        let options = SearchOptions {
            threads: 1,
            time_limit_seconds: Some(a.time_limit_seconds),
            ..SearchOptions::default()
        };
        let run = certify_region(&pong, &subject, &a.task.serves, &options, &|_| {});
        let result = TaskResult { id: a.task.id, version, leaves: run.leaves };
        let k = key(w);
        let commands = learner
            .on_certification_result(&k, result.clone(), &run.stats, Instant::now())
            .unwrap();
        let again = learner.on_certification_result(&k, result.clone(), &run.stats, Instant::now());
        assert!(again.unwrap().is_empty(), "a duplicate delivery is dropped");
        let stale = TaskResult { version: version - 1, ..result };
        assert!(learner
            .on_certification_result(&key(w), stale, &run.stats, Instant::now())
            .unwrap()
            .is_empty());
        for c in commands {
            match c {
                Command::SendTask(a) => inbox.push(a),
                Command::Finished => finished = true,
                other => panic!("{other:?}"),
            }
        }
    }
    assert_eq!(learner.phase(), Phase::Done);
    let report = learner.report();
    let summary = report.certifications.last().cloned().expect("a summary");
    let f = summary.fractions;
    assert!((f.certified + f.failing + f.open - 1.0).abs() < 1e-9, "{f:?}");
    // A random policy misses serves: no certificate of it can cover the serve space.
    assert!(!summary.covers, "{summary:?}");
    assert!(report.late_answers >= 1 && report.duplicates >= 1);
    let cert = learner.certificate(Instant::now()).expect("a certificate");
    let checked = check(&cert, &Checked::Policy(learner.policy())).expect("the checker accepts it");
    assert_eq!((checked.failing, checked.boxes), (summary.counts.failing, summary.counts.total()));
}

/// A learner in its certification after DAgger and verification (two tasks, two rounds,
/// `refits` refits, `failures` failures an iteration), with the task it hands the first
/// verifier that asks and when it was asked.
fn certifying(
    refits: usize,
    failures: usize,
) -> (Learner, certification::Assignment, std::time::Instant) {
    let mut config = dagger_only();
    config.certification = CertificationConfig {
        budget_seconds: 1.0,
        tasks: 2,
        rounds: 2,
        refits,
        ..Default::default()
    };
    config.dagger.failures_per_iteration = failures;
    let mut learner = into_verification(config);
    learner.set_producer("/fmrl/learner");
    close_verification(&mut learner, 0);
    let version = learner.policy().version;
    let t0 = std::time::Instant::now();
    let commands = learner.on_certification_request(&MessageKey::new("/v", 0), version, t0);
    let commands = commands.unwrap();
    let [Command::SendTask(a)] = &commands[..] else { panic!("one task: {commands:?}") };
    let a = a.clone();
    (learner, a, t0)
}

/// A certification that finds a failing box sends the learner back to DAgger: the box's missed
/// serve is published as a failure of the certified version (under the learner's own name,
/// which it ignores when the event comes back), its diagnosis joins D, and the iteration waits
/// for it like for a missed rollout.
#[test]
fn a_failing_box_of_the_certificate_is_diagnosed_and_dagger_goes_on() {
    use crate::certify::pool::TaskResult;
    use crate::certify::prove::{find_miss, Subject};
    use crate::certify::search::{Leaf, SearchStats, Status};
    use std::time::{Duration, Instant};

    // One refit: the refit goes to verification whatever it misses. Two failing boxes, one
    // failure an iteration: the larger box's serve goes to diagnosis.
    let (mut learner, a, t0) = certifying(1, 1);
    let pong = PongConfig::default();
    let version = learner.policy().version;
    let (failing, rest) = a.task.serves.split(0).unwrap();
    let (smaller, open) = rest.split(0).unwrap();
    let subject = Subject::policy(learner.policy().clone());
    let missed =
        find_miss(&pong, &subject, &failing, &mut 0).expect("a random policy misses serves");
    let also = find_miss(&pong, &subject, &smaller, &mut 0).expect("and misses more");
    let leaf = |serves, status, missed| Leaf { serves, status, missed, proof: None, depth: 1 };
    let leaves = vec![
        leaf(smaller, Status::Failing, Some(also)),
        leaf(failing, Status::Failing, Some(missed)),
        leaf(open, Status::Open, None),
    ];
    let result = TaskResult { id: a.task.id, version, leaves };
    let stats = SearchStats::default();
    learner.on_certification_result(&MessageKey::new("/v", 1), result, &stats, t0).unwrap();
    // The other task is never answered: past the budget and the lease, it is open.
    let late = t0 + Duration::from_secs(60);
    let commands = learner.on_clock(late);
    let [Command::PublishFailures(failures)] = &commands[..] else { panic!("{commands:?}") };
    assert_eq!(failures.len(), 1);
    let (failure_key, trajectory) = &failures[0];
    assert_eq!(trajectory.initial_state, crate::certify::serve_state(&pong, &missed));
    assert_eq!(failure_key.producer, "/fmrl/learner");
    assert_eq!(trajectory.replay(&pong).unwrap().outcome, Outcome::Missed);
    assert_eq!(trajectory.policy_version, version);
    assert_eq!(learner.phase(), Phase::Dagger);
    let summary = learner.report().certifications.last().cloned().unwrap();
    assert!(summary.counts.failing == 2 && !summary.covers, "{summary:?}");
    // Its own event coming back over DDS changes nothing.
    assert!(learner.on_failure(failure_key, failure_key, version).unwrap().is_empty());
    assert!(learner.waiting_for().contains("1 awaiting diagnosis"), "{}", learner.waiting_for());
    let labels_before = learner.dataset().len();
    let mut diagnoser = Diagnoser::new(pong.clone(), DiagnosisConfig::default()).unwrap();
    let d = diagnoser.diagnose(learner.policy(), trajectory, LabelSource::Rollout).unwrap();
    let answer = DiagnosisAnswer {
        failure: failure_key.clone(),
        policy_version: version,
        source: LabelSource::Rollout,
        labels: d.labels.clone(),
        sim_steps: 0,
        smt_checks: 0,
    };
    let commands = learner.on_diagnosis(&MessageKey::new("/another-diagnoser", 0), answer).unwrap();
    assert!(learner.dataset().len() > labels_before || d.labels.is_empty());
    // The version played its serves before certification: the diagnosis closes the iteration,
    // and past DAgger's iteration limit the refitted policy goes to verification again.
    assert_eq!(commands, vec![Command::PublishPolicy, Command::PublishDataset]);
    assert_eq!(learner.phase(), Phase::Verify);
    assert_eq!(learner.report().dagger_stop, Some(StopReason::CertificateFailures));
    assert!(learner.policy().version > version);
    // Verified without a counterexample, the new version is certified: the second of two.
    assert_eq!(close_verification(&mut learner, 1), vec![Command::PublishStatus]);
    assert_eq!(learner.phase(), Phase::Certify);
    // The second certification fails on a whole task (where the first failed on three
    // quarters of one): the run ends with the first policy and its certificate.
    let refitted = learner.policy().version;
    let t1 = Instant::now();
    let key = MessageKey::new("/v", 2);
    let [Command::SendTask(a)] = &learner.on_certification_request(&key, refitted, t1).unwrap()[..]
    else {
        panic!("one task")
    };
    let subject = Subject::policy(learner.policy().clone());
    let missed =
        find_miss(&pong, &subject, &a.task.serves, &mut 0).expect("the refit misses serves");
    let whole = vec![leaf(a.task.serves, Status::Failing, Some(missed))];
    let result = TaskResult { id: a.task.id, version: refitted, leaves: whole };
    learner.on_certification_result(&MessageKey::new("/v", 3), result, &stats, t1).unwrap();
    assert_eq!(learner.on_clock(t1 + Duration::from_secs(60)), vec![Command::Finished]);
    let report = learner.report();
    let [first, second] = &report.certifications[..] else { panic!("two certifications") };
    assert!(first.better_than(second) && !second.better_than(first));
    assert_eq!(learner.policy().version, version);
    assert_eq!(report.certified_version, Some(version));
    let cert = learner.certificate(Instant::now()).expect("the first policy's certificate");
    assert_eq!(cert.header.counts.failing, 2);
    assert_eq!(learner.report().failures_seen, learner.report().dagger_totals.failures);
}

/// After a certification with failing boxes, DAgger refits while the refit still misses serves
/// of those boxes: each refit's misses among them are published as failures of the refit's
/// version (missed, and each one of the box's replayed serves), and after the last refit the
/// policy goes to verification. A barely trained policy fitted on a few labels still misses
/// serves of half the serve space, so every refit is used.
#[test]
fn a_refit_that_still_misses_the_failing_boxes_serves_has_them_diagnosed_again() {
    use crate::certify::pool::TaskResult;
    use crate::certify::prove::{find_miss, Subject};
    use crate::certify::search::{failing_probes, Leaf, SearchStats, Status};
    use crate::certify::serve_state;
    use certification::REFIT_PROBES;
    use std::time::Duration;

    let refits = 3;
    let (mut learner, a, t0) = certifying(refits, 4);
    let pong = PongConfig::default();
    let version = learner.policy().version;
    let failing = a.task.serves;
    let certified = learner.policy().clone();
    let subject = Subject::policy(certified.clone());
    let missed = find_miss(&pong, &subject, &failing, &mut 0).expect("a random policy misses");
    let leaves = vec![Leaf {
        serves: failing,
        status: Status::Failing,
        missed: Some(missed),
        proof: None,
        depth: 1,
    }];
    let replayed: Vec<PongState> =
        failing_probes(&leaves, REFIT_PROBES).iter().map(|s| serve_state(&pong, s)).collect();
    let result = TaskResult { id: a.task.id, version, leaves };
    let stats = SearchStats::default();
    learner.on_certification_result(&MessageKey::new("/v", 1), result, &stats, t0).unwrap();
    let iterations_before = learner.report().iterations.len();
    let mut commands = learner.on_clock(t0 + Duration::from_secs(60));
    let mut diagnoser = Diagnoser::new(pong.clone(), DiagnosisConfig::default()).unwrap();
    let mut answers = 0;
    let mut fits = 0;
    loop {
        let failures = match &commands[..] {
            [Command::PublishFailures(f)] if fits == 0 => f.clone(),
            [Command::PublishPolicy, Command::PublishFailures(f)] if fits > 0 => f.clone(),
            [Command::PublishPolicy, Command::PublishDataset] => break,
            other => panic!("after {fits} refits: {other:?}"),
        };
        assert!((1..=4).contains(&failures.len()), "{}", failures.len());
        for (key, t) in &failures {
            assert_eq!(key.producer, "/fmrl/learner");
            assert_eq!(t.policy_version, learner.policy().version);
            assert_eq!(t.replay(&pong).unwrap().outcome, Outcome::Missed);
            assert!(replayed.contains(&t.initial_state), "a serve of the failing box");
            let d = diagnoser.diagnose(learner.policy(), t, LabelSource::Rollout).unwrap();
            let answer = DiagnosisAnswer {
                failure: key.clone(),
                policy_version: t.policy_version,
                source: LabelSource::Rollout,
                labels: d.labels,
                sim_steps: 0,
                smt_checks: 0,
            };
            answers += 1;
            commands = learner.on_diagnosis(&MessageKey::new("/d", answers), answer).unwrap();
        }
        fits += 1;
        assert!(fits <= refits, "at most {refits} refits");
    }
    assert_eq!(fits, refits);
    assert_eq!(learner.phase(), Phase::Verify);
    // A refit goes on, not the certified version, whatever they validated.
    assert_ne!(learner.policy().net, certified.net);
    assert_eq!(learner.report().dagger_stop, Some(StopReason::CertificateFailures));
    assert_eq!(learner.report().iterations.len() - iterations_before, refits);
    assert_eq!(learner.report().failures_seen, learner.report().dagger_totals.failures);
}

/// A certify-only learner starts in certification with its initial policy and ends after one
/// certification, failing boxes or not; without a budget it is refused.
#[test]
fn a_certify_only_learner_certifies_its_policy_once_and_stops() {
    use crate::certify::pool::halves;
    use crate::certify::search::{SearchStats, Status};
    use std::time::{Duration, Instant};

    let pong = PongConfig::default();
    let init = Policy::new_random(&pong, &crate::policy::DEFAULT_HIDDEN, 4).unwrap();
    let mut config = small_config();
    config.certify_only = true;
    assert!(matches!(
        Learner::new(pong.clone(), config.clone(), init.clone()),
        Err(PipelineError::Config(_))
    ));
    config.certification =
        CertificationConfig { budget_seconds: 1.0, tasks: 2, ..Default::default() };
    let mut learner = Learner::new(pong, config, init.clone()).unwrap();
    assert_eq!(learner.phase(), Phase::Certify);
    assert_eq!(learner.start().unwrap(), vec![Command::PublishPolicy]);
    let t0 = Instant::now();
    let commands = learner.on_certification_request(&MessageKey::new("/v", 0), init.version, t0);
    let [Command::SendTask(a)] = &commands.unwrap()[..] else { panic!("one task") };
    let result = halves(&a.task, Status::Failing, Status::Certified);
    let stats = SearchStats::default();
    learner.on_certification_result(&MessageKey::new("/v", 1), result, &stats, t0).unwrap();
    // A failing box, but no training: the run ends.
    assert_eq!(learner.on_clock(t0 + Duration::from_secs(60)), vec![Command::Finished]);
    assert_eq!(learner.policy().version, init.version);
    assert_eq!(learner.report().certifications.len(), 1);
}

/// A learner with a catch margin judges serves in the stricter game: a serve the game itself
/// counts as returned, but caught outside the narrowed reach, is a miss (a simulator that says
/// otherwise is refused). A margin that leaves no catch is refused at the start.
#[test]
fn a_learner_with_a_catch_margin_judges_serves_in_the_stricter_game() {
    let pong = PongConfig::default();
    let init = Policy::new_random(&pong, &crate::policy::DEFAULT_HIDDEN, 3).unwrap();
    let config = PipelineConfig {
        reinforce: ReinforceConfig { env_steps: 0, ..small_config().reinforce },
        catch_margin: 0.02,
        ..small_config()
    };
    let strict = config.training_game(&pong).unwrap();
    let (trajectory, _) = (0..20_000)
        .map(|i| record_serve(&pong, &init, SeedStream::new(9, Purpose::Training).serve_seed(i), i))
        .find(|(t, outcome)| {
            *outcome == Outcome::Returned && t.replay(&strict).unwrap().outcome == Outcome::Missed
        })
        .expect("a serve returned only within the margin");
    let mut learner = Learner::new(pong.clone(), config.clone(), init.clone()).unwrap();
    learner.start().unwrap();
    let claimed_returned =
        learner.on_trajectory(&MessageKey::new("/sim", 0), &trajectory, Outcome::Returned);
    assert!(matches!(claimed_returned, Err(PipelineError::OutcomeMismatch { .. })));
    learner.on_trajectory(&MessageKey::new("/sim", 1), &trajectory, Outcome::Missed).unwrap();
    let too_wide = PipelineConfig { catch_margin: pong.paddle_half_width, ..config };
    assert!(
        matches!(Learner::new(pong, too_wide, init), Err(PipelineError::Config(m)) if m.contains("catch_margin"))
    );
}
