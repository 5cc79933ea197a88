//! The learner node's clock, without I/O: when to save the checkpoint between publications,
//! when to stop waiting for answers that do not come, and when each phase began. The node
//! passes the time in; this decides.

use std::time::{Duration, Instant};

use super::Phase;

/// What the learner node does on a tick of its clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tick {
    /// Inputs arrived since the last save: save the checkpoint, so a restart needs fewer of
    /// them again from the writers' history.
    pub save: bool,
    /// The learner waited longer than the timeout for diagnoses or verification shares:
    /// go on without them ([`super::Learner::give_up_waiting`]).
    pub give_up: bool,
}

/// The learner's progress over time.
#[derive(Clone, Debug)]
pub struct Pace {
    timeout: Duration,
    last_progress: Instant,
    inputs_since_save: u64,
    phase: (Phase, u32),
    /// When each phase began, Unix seconds.
    phase_starts: Vec<(Phase, f64)>,
}

impl Pace {
    /// Starting at `now` (Unix time `unix_s`) in `phase` and DAgger iteration `iteration`.
    pub fn new(timeout: Duration, now: Instant, unix_s: f64, phase: Phase, iteration: u32) -> Pace {
        Pace {
            timeout,
            last_progress: now,
            inputs_since_save: 0,
            phase: (phase, iteration),
            phase_starts: vec![(phase, unix_s)],
        }
    }

    /// An input was handled; the learner is now in `phase` and `iteration` and gave
    /// `commands` commands. Returns the new phase and iteration if they changed.
    pub fn on_input(
        &mut self,
        now: Instant,
        unix_s: f64,
        phase: Phase,
        iteration: u32,
        commands: usize,
    ) -> Option<(Phase, u32)> {
        self.inputs_since_save += 1;
        if commands > 0 {
            self.last_progress = now;
        }
        if (phase, iteration) == self.phase {
            return None;
        }
        self.last_progress = now;
        if phase != self.phase.0 {
            self.phase_starts.push((phase, unix_s));
        }
        self.phase = (phase, iteration);
        Some(self.phase)
    }

    /// The checkpoint was saved.
    pub fn saved(&mut self) {
        self.inputs_since_save = 0;
    }

    /// What to do on a tick at `now`, `awaiting` answers or not
    /// ([`super::Learner::awaiting_answers`]). Giving up counts as progress, so the next
    /// give-up comes a timeout later.
    pub fn on_tick(&mut self, now: Instant, awaiting: bool) -> Tick {
        let give_up = awaiting && now.duration_since(self.last_progress) > self.timeout;
        if give_up {
            self.last_progress = now;
        }
        Tick { save: self.inputs_since_save > 0, give_up }
    }

    /// How long answers are awaited.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// When each phase began, Unix seconds, in order.
    pub fn phase_starts(&self) -> &[(Phase, f64)] {
        &self.phase_starts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TIMEOUT: Duration = Duration::from_secs(10);

    #[test]
    fn the_checkpoint_is_saved_on_a_tick_only_after_inputs() {
        let t0 = Instant::now();
        let mut pace = Pace::new(TIMEOUT, t0, 0.0, Phase::Reinforce, 0);
        assert!(!pace.on_tick(t0, false).save);
        pace.on_input(t0, 0.0, Phase::Reinforce, 0, 0);
        assert!(pace.on_tick(t0, false).save);
        pace.saved();
        assert!(!pace.on_tick(t0, false).save);
    }

    #[test]
    fn waiting_gives_up_a_timeout_after_the_last_progress_and_only_while_answers_are_due() {
        let t0 = Instant::now();
        let later = |s: u64| t0 + Duration::from_secs(s);
        let mut pace = Pace::new(TIMEOUT, t0, 0.0, Phase::Dagger, 1);
        assert!(!pace.on_tick(later(10), true).give_up, "not past the timeout");
        assert!(pace.on_tick(later(11), true).give_up);
        assert!(!pace.on_tick(later(20), true).give_up, "the give-up was progress");
        // Inputs without commands are no progress; commands are.
        pace.on_input(later(15), 0.0, Phase::Dagger, 1, 0);
        assert!(pace.on_tick(later(22), true).give_up);
        pace.on_input(later(25), 0.0, Phase::Dagger, 1, 2);
        assert!(!pace.on_tick(later(34), true).give_up);
        assert!(pace.on_tick(later(36), true).give_up);
        // A learner awaiting no answer never gives up.
        let mut pace = Pace::new(TIMEOUT, t0, 0.0, Phase::Reinforce, 0);
        assert!(!pace.on_tick(later(100), false).give_up);
        assert!(pace.on_tick(later(100), true).give_up);
    }

    #[test]
    fn a_new_phase_or_iteration_is_progress_and_phase_starts_are_kept_in_order() {
        let t0 = Instant::now();
        let later = |s: u64| t0 + Duration::from_secs(s);
        let mut pace = Pace::new(TIMEOUT, t0, 100.0, Phase::Reinforce, 0);
        assert_eq!(pace.on_input(later(1), 101.0, Phase::Reinforce, 0, 0), None);
        assert_eq!(pace.on_input(later(5), 105.0, Phase::Dagger, 1, 0), Some((Phase::Dagger, 1)));
        assert_eq!(pace.on_input(later(12), 112.0, Phase::Dagger, 2, 0), Some((Phase::Dagger, 2)));
        assert!(!pace.on_tick(later(21), true).give_up, "iteration 2 began at 12 s");
        assert_eq!(pace.on_input(later(30), 130.0, Phase::Verify, 2, 0), Some((Phase::Verify, 2)));
        let starts: Vec<(Phase, f64)> = pace.phase_starts().to_vec();
        assert_eq!(
            starts,
            vec![(Phase::Reinforce, 100.0), (Phase::Dagger, 105.0), (Phase::Verify, 130.0)]
        );
    }
}
