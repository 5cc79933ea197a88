//! The simulator node's games, without I/O: which serve each game plays (serves come from a
//! seed stream in order, each game takes the next when its serve ends, until the serve limit),
//! which games a step asks actions for, whether an answer fits the step it answers, and the
//! finished serves as trajectories. The node sends and receives; this decides.

use crate::pong::{Action, Outcome, PongBatch, PongConfig, PongError, PongState};
use crate::seeds::SeedStream;
use crate::trajectory::Trajectory;

/// One game: the serve it plays and the actions taken so far.
#[derive(Clone, Debug)]
struct Game {
    serve: u64,
    seed: u64,
    initial: PongState,
    actions: Vec<Action>,
    active: bool,
}

/// A step's request: the games asked for an action, and their states, in that order.
#[derive(Clone, Debug, PartialEq)]
pub struct Request {
    /// The step it is for.
    pub batch_step: u64,
    /// The games asked.
    pub env_ids: Vec<u32>,
    /// Their states.
    pub states: Vec<PongState>,
}

/// An answer to a step: the actions' codes (`Action::from_index`), one per game asked.
#[derive(Clone, Copy, Debug)]
pub struct Answer<'a> {
    /// The step it answers.
    pub batch_step: u64,
    /// The games it answers for.
    pub env_ids: &'a [u32],
    /// One action code per game.
    pub actions: &'a [u8],
}

/// Why an answer is not taken for the current step.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Refused {
    /// It answers an earlier step (a duplicate of one taken, or sent again): harmless.
    #[error("a late answer to step {got}")]
    Late {
        /// The step it answers.
        got: u64,
    },
    /// It answers a later step than the one asked.
    #[error("does not answer the current step: it answers step {got}, not step {expected}")]
    OtherStep {
        /// The step asked.
        expected: u64,
        /// The step it answers.
        got: u64,
    },
    /// It answers the step asked, but for other games, or with another number of actions.
    #[error("does not answer the current step: it answers {games} games with {actions} actions, not the {asked} games asked")]
    OtherGames {
        /// Games asked.
        asked: usize,
        /// Games it answers for.
        games: usize,
        /// Actions it holds.
        actions: usize,
    },
    /// It answers the step but holds a code that is no action.
    #[error("action code {0} is none of LEFT, STAY, RIGHT")]
    Action(u8),
}

/// A serve that ended on this step.
#[derive(Clone, Debug, PartialEq)]
pub struct Finished {
    /// Its whole play.
    pub trajectory: Trajectory,
    /// How it ended.
    pub outcome: Outcome,
}

/// The simulator's games and the serves they play.
#[derive(Clone, Debug)]
pub struct Table {
    stream: SeedStream,
    /// Serves to play in all; 0 for no limit.
    serves_limit: u64,
    next_serve: u64,
    games: Vec<Game>,
    batch: PongBatch,
    batch_step: u64,
    ticks: u64,
    played: u64,
    misses: u64,
}

impl Table {
    /// `envs` games (fewer if the serve limit is smaller) playing the stream's serves in order.
    pub fn new(
        config: PongConfig,
        stream: SeedStream,
        envs: usize,
        serves_limit: u64,
    ) -> Result<Table, PongError> {
        let width = match usize::try_from(serves_limit) {
            Ok(limit) if limit > 0 => envs.min(limit),
            _ => envs,
        };
        let seeds: Vec<u64> = (0..width as u64).map(|i| stream.serve_seed(i)).collect();
        let batch = PongBatch::new(config, &seeds)?;
        let games = (0..width)
            .map(|i| Game {
                serve: i as u64,
                seed: seeds[i],
                initial: batch.states()[i],
                actions: Vec::new(),
                active: true,
            })
            .collect();
        Ok(Table {
            stream,
            serves_limit,
            next_serve: width as u64,
            games,
            batch,
            batch_step: 0,
            ticks: 0,
            played: 0,
            misses: 0,
        })
    }

    /// Games in the table.
    pub fn width(&self) -> usize {
        self.games.len()
    }

    /// Whether any game still has a serve to play.
    pub fn playing(&self) -> bool {
        self.games.iter().any(|g| g.active)
    }

    /// The current states of every game (finished games keep their last state).
    pub fn states(&self) -> &[PongState] {
        self.batch.states()
    }

    /// Steps taken.
    pub fn batch_step(&self) -> u64 {
        self.batch_step
    }

    /// Ticks played (one per game per step).
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Serves finished.
    pub fn played(&self) -> u64 {
        self.played
    }

    /// Serves missed.
    pub fn misses(&self) -> u64 {
        self.misses
    }

    /// The request of the current step, for the active games among the first `stepped`.
    pub fn request(&self, stepped: usize) -> Request {
        let env_ids: Vec<u32> = (0..stepped.min(self.width()))
            .filter(|&i| self.games[i].active)
            .map(|i| i as u32)
            .collect();
        let states = env_ids.iter().map(|&i| self.batch.states()[i as usize]).collect();
        Request { batch_step: self.batch_step, env_ids, states }
    }

    /// The actions of `answer`, one per game of `request`, if it answers that request.
    pub fn accept(&self, request: &Request, answer: Answer<'_>) -> Result<Vec<Action>, Refused> {
        if answer.batch_step < request.batch_step {
            return Err(Refused::Late { got: answer.batch_step });
        }
        if answer.batch_step != request.batch_step {
            return Err(Refused::OtherStep {
                expected: request.batch_step,
                got: answer.batch_step,
            });
        }
        if answer.env_ids != request.env_ids.as_slice()
            || answer.actions.len() != request.env_ids.len()
        {
            return Err(Refused::OtherGames {
                asked: request.env_ids.len(),
                games: answer.env_ids.len(),
                actions: answer.actions.len(),
            });
        }
        answer
            .actions
            .iter()
            .map(|&code| Action::from_index(usize::from(code)).ok_or(Refused::Action(code)))
            .collect()
    }

    /// Plays the request's step with `actions` (from [`Self::accept`]), chosen by
    /// `policy_version`: every serve that ended is returned, and its game takes the next serve
    /// while the limit allows.
    pub fn step(
        &mut self,
        request: &Request,
        actions: &[Action],
        policy_version: u64,
    ) -> Vec<Finished> {
        assert_eq!(request.batch_step, self.batch_step, "a request of the current step");
        assert_eq!(actions.len(), request.env_ids.len(), "one action per game asked");
        let mut chosen = vec![Action::Stay; self.width()];
        let selected: Vec<usize> = request.env_ids.iter().map(|&i| i as usize).collect();
        for (&i, &a) in selected.iter().zip(actions) {
            chosen[i] = a;
        }
        let results = self.batch.step_selected(&selected, &chosen).to_vec();
        self.batch_step += 1;
        let mut finished = Vec::new();
        for &i in &selected {
            self.ticks += 1;
            self.games[i].actions.push(chosen[i]);
            let Some(outcome) = results[i].outcome else { continue };
            self.played += 1;
            self.misses += u64::from(outcome == Outcome::Missed);
            let game = &mut self.games[i];
            finished.push(Finished {
                trajectory: Trajectory {
                    id: game.serve,
                    serve_seed: Some(game.seed),
                    policy_version,
                    initial_state: game.initial,
                    actions: std::mem::take(&mut game.actions),
                },
                outcome,
            });
            self.next_game(i);
        }
        finished
    }

    /// Game `i` takes the next serve, or retires at the limit.
    fn next_game(&mut self, i: usize) {
        if self.serves_limit > 0 && self.next_serve >= self.serves_limit {
            self.games[i].active = false;
            return;
        }
        let seed = self.stream.serve_seed(self.next_serve);
        self.batch.reset_env(i, seed);
        self.games[i] = Game {
            serve: self.next_serve,
            seed,
            initial: self.batch.states()[i],
            actions: Vec::new(),
            active: true,
        };
        self.next_serve += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controllers::Oracle;
    use crate::pong::{serve, Pong};
    use crate::seeds::Purpose;

    fn table(envs: usize, limit: u64) -> Table {
        Table::new(PongConfig::default(), SeedStream::new(7, Purpose::Evaluation), envs, limit)
            .expect("default game")
    }

    fn answer<'a>(request: &'a Request, codes: &'a [u8]) -> Answer<'a> {
        Answer { batch_step: request.batch_step, env_ids: &request.env_ids, actions: codes }
    }

    /// Plays the table to its end with `choose`, returning every finished serve.
    fn play_out(table: &mut Table, stepped: usize, choose: impl Fn(&PongState) -> Action) {
        let mut finished = Vec::new();
        while table.playing() {
            let request = table.request(stepped);
            let codes: Vec<u8> = request.states.iter().map(|s| choose(s) as u8).collect();
            let actions = table.accept(&request, answer(&request, &codes)).expect("fits");
            finished.extend(table.step(&request, &actions, 3));
        }
        let mut ids: Vec<u64> = finished.iter().map(|f| f.trajectory.id).collect();
        ids.sort_unstable();
        assert_eq!(ids, (0..table.played()).collect::<Vec<_>>(), "each serve once, in all");
        let config = PongConfig::default();
        let stream = SeedStream::new(7, Purpose::Evaluation);
        for f in &finished {
            let t = &f.trajectory;
            assert_eq!(t.serve_seed, Some(stream.serve_seed(t.id)), "serve {} of the stream", t.id);
            assert_eq!(t.initial_state, serve(&config, stream.serve_seed(t.id)));
            assert_eq!(t.policy_version, 3);
            let mut game = Pong::new(config.clone()).expect("default game");
            game.reset_to(t.initial_state).expect("a serve");
            let mut end = None;
            for &a in &t.actions {
                end = game.step(a).outcome;
            }
            assert_eq!(end, Some(f.outcome), "serve {} replays to its outcome", t.id);
        }
    }

    #[test]
    fn every_serve_up_to_the_limit_is_played_once_and_replays_to_its_outcome() {
        let mut t = table(8, 30);
        let oracle = Oracle::new(PongConfig::default());
        play_out(&mut t, 8, |s| oracle.act(s));
        assert_eq!(t.played(), 30);
        assert_eq!(t.misses(), 0, "the oracle returns every serve (it is certified on all of S)");
        assert!(!t.playing());
        assert!(t.ticks() >= 30 * 40, "a serve lasts at least 40 ticks: {}", t.ticks());
    }

    #[test]
    fn a_step_asks_only_the_first_games_and_a_limit_below_the_width_narrows_the_table() {
        assert_eq!(table(8, 3).width(), 3);
        let mut t = table(4, 0);
        let untouched = t.states()[2..].to_vec();
        for _ in 0..200 {
            let request = t.request(2);
            assert_eq!(request.env_ids, vec![0, 1]);
            let actions = t.accept(&request, answer(&request, &[1, 1])).expect("fits");
            t.step(&request, &actions, 0);
        }
        assert_eq!(t.ticks(), 400);
        assert!(t.played() >= 4, "a serve lasts at most 80 ticks: {}", t.played());
        assert!(t.misses() > 0, "standing still misses some serve");
        assert_eq!(t.states()[2..], untouched[..], "games not asked stand still");
    }

    #[test]
    fn answers_to_another_step_other_games_or_with_bad_codes_are_refused() {
        let mut t = table(4, 0);
        let first = t.request(4);
        let stay = [1u8; 4];
        let actions = t.accept(&first, answer(&first, &stay)).expect("fits");
        t.step(&first, &actions, 0);
        let second = t.request(4);
        assert_eq!(t.accept(&second, answer(&first, &stay)), Err(Refused::Late { got: 0 }));
        let ahead = Answer { batch_step: 5, ..answer(&second, &stay) };
        assert_eq!(t.accept(&second, ahead), Err(Refused::OtherStep { expected: 1, got: 5 }));
        let fewer =
            Answer { env_ids: &second.env_ids[..3], actions: &stay[..3], ..answer(&second, &stay) };
        let fewer_refused = Refused::OtherGames { asked: 4, games: 3, actions: 3 };
        assert_eq!(t.accept(&second, fewer), Err(fewer_refused));
        let short = Answer { actions: &stay[..3], ..answer(&second, &stay) };
        let short_refused = Refused::OtherGames { asked: 4, games: 4, actions: 3 };
        assert_eq!(t.accept(&second, short), Err(short_refused));
        let renamed = [9, 1, 2, 3];
        let other = Answer { env_ids: &renamed, ..answer(&second, &stay) };
        assert!(matches!(t.accept(&second, other), Err(Refused::OtherGames { .. })));
        assert_eq!(t.accept(&second, answer(&second, &[0, 1, 3, 2])), Err(Refused::Action(3)));
        assert_eq!(t.batch_step(), 1, "no refused answer moves the table");
    }
}
