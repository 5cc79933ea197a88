//! When a simulator plays: the rule that turns the learner's status (phase, policy version,
//! per-version quotas) into "step the games" or "wait", and "publish failures" or not.
//! Before any status, a simulator used on its own plays and reports every miss; one in a
//! pipeline ([`Gate::waiting_for_learner`]) waits for the learner's first status, so that
//! nothing is played and reported under no quota while the learner is still being discovered
//! (under DDS Security the handshakes take seconds).

use super::Phase;

/// What a simulator knows of the learner's status.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Directive {
    /// The learner's phase.
    pub phase: Phase,
    /// The policy version the quotas are for.
    pub policy_version: u64,
    /// Serves per version at most (0: no limit).
    pub serves_per_version: u64,
    /// Misses reported per version at most (0: no limit).
    pub failures_per_version: u32,
}

/// A simulator's count of what it played under the current directive.
#[derive(Clone, Debug, Default)]
pub struct Gate {
    directive: Option<Directive>,
    serves: u64,
    failures: u32,
    /// Nothing is played before the first directive.
    waits_for_learner: bool,
}

impl Gate {
    /// A gate with no directive yet, for a simulator on its own: it plays meanwhile.
    pub fn new() -> Gate {
        Gate::default()
    }

    /// A gate with no directive yet, for a simulator in a pipeline: it plays and reports
    /// nothing until the learner's first status.
    pub fn waiting_for_learner() -> Gate {
        Gate { waits_for_learner: true, ..Gate::default() }
    }

    /// Takes a new status; counts restart when the policy version changes.
    pub fn apply(&mut self, directive: Directive) {
        if self.directive.is_none_or(|d| d.policy_version != directive.policy_version) {
            self.serves = 0;
            self.failures = 0;
        }
        self.directive = Some(directive);
    }

    /// The current directive.
    pub fn directive(&self) -> Option<Directive> {
        self.directive
    }

    /// Whether to step the games now.
    pub fn may_play(&self) -> bool {
        let Some(d) = self.directive else { return !self.waits_for_learner };
        match d.phase {
            Phase::Reinforce | Phase::Dagger => {
                (d.serves_per_version == 0 || self.serves < d.serves_per_version)
                    && (d.failures_per_version == 0 || self.failures < d.failures_per_version)
            }
            Phase::Verify | Phase::Certify | Phase::Done => false,
        }
    }

    /// Whether a miss of a serve played with `policy_version` goes out as a failure event.
    /// Diagnosis is wanted only in DAgger and only for the version the learner waits on: a serve
    /// still in flight from an older version (REINFORCE's last, or the previous iteration's) is
    /// one the learner neither counts nor waits for.
    pub fn reports_failure(&self, policy_version: u64) -> bool {
        match self.directive {
            None => !self.waits_for_learner,
            Some(d) => d.phase == Phase::Dagger && d.policy_version == policy_version,
        }
    }

    /// Counts a finished serve played with `policy_version`.
    pub fn record(&mut self, policy_version: u64, missed: bool) {
        if self.directive.is_some_and(|d| d.policy_version == policy_version) {
            self.serves += 1;
            self.failures += u32::from(missed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dagger(version: u64) -> Directive {
        Directive {
            phase: Phase::Dagger,
            policy_version: version,
            serves_per_version: 3,
            failures_per_version: 2,
        }
    }

    #[test]
    fn quotas_pause_play_until_the_next_version() {
        let mut g = Gate::new();
        assert!(g.may_play() && g.reports_failure(0));
        g.apply(Directive { phase: Phase::Reinforce, failures_per_version: 0, ..dagger(1) });
        assert!(g.may_play() && !g.reports_failure(1));
        for _ in 0..3 {
            g.record(1, true);
        }
        assert!(!g.may_play(), "REINFORCE plays one update's worth of serves per version");
        g.apply(dagger(2));
        assert!(
            g.reports_failure(2) && !g.reports_failure(1),
            "REINFORCE's last serves are not DAgger's"
        );
        g.record(1, true); // an older version's serve does not count
        g.record(2, true);
        assert!(g.may_play());
        g.record(2, true);
        assert!(!g.may_play(), "two misses reported");
        g.apply(dagger(2));
        assert!(!g.may_play(), "the same version keeps its counts");
        g.apply(dagger(3));
        for _ in 0..3 {
            assert!(g.may_play());
            g.record(3, false);
        }
        assert!(!g.may_play(), "three serves played");
        g.apply(Directive { phase: Phase::Verify, ..dagger(4) });
        assert!(!g.may_play() && !g.reports_failure(4));
    }

    #[test]
    fn a_pipelines_simulator_waits_for_the_first_status() {
        let mut g = Gate::waiting_for_learner();
        assert!(!g.may_play() && !g.reports_failure(0), "nothing before the learner speaks");
        g.apply(Directive { phase: Phase::Reinforce, failures_per_version: 0, ..dagger(0) });
        assert!(g.may_play() && !g.reports_failure(0));
        g.apply(dagger(1));
        assert!(g.may_play() && g.reports_failure(1));
    }
}
