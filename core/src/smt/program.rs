//! The control program's logic, checked by Z3: may the program choose action `a` in (a small box
//! around) state `s`? This is Algorithm 2's "conjoin the symbolic constraint at s_j with the logic
//! constraint to choose a at s_j; if there exists an input satisfying it".
//!
//! * The symbolic constraint of a state is a box: the dimensions in [`SymbolicBox::dims`] may
//!   lie within `radius` of the observed value (sensor uncertainty), every other dimension is
//!   exact, and the paddle stays on the field.
//! * The logic constraint is the program's rule for the action. With actuator limits on, the
//!   program never commands the paddle into the wall it is already touching: `Left` needs
//!   `paddle_x > paddle_min`, `Right` needs `paddle_x < paddle_max`; `Stay` is always allowed.

use serde::{Deserialize, Serialize};
use z3::ast::{Bool, Real};
use z3::{SatResult, Solver};

use super::{real, SmtError};
use crate::pong::{Action, PongConfig, PongState, OBS_DIM, OBS_NAMES};

/// Which observation dimensions are uncertain, and by how much (L-infinity).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SymbolicBox {
    /// Indices into the observation vector (see [`OBS_NAMES`]).
    pub dims: Vec<usize>,
    /// Half-width of the box in each of those dimensions (field units).
    pub radius: f32,
}

impl Default for SymbolicBox {
    /// The ball's position known to within 0.001.
    fn default() -> Self {
        SymbolicBox { dims: vec![0, 1], radius: 1e-3 }
    }
}

/// The rules of the control program beyond the network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProgramLogic {
    /// Forbid commanding the paddle into the wall it touches.
    pub actuator_limits: bool,
}

impl Default for ProgramLogic {
    fn default() -> Self {
        ProgramLogic { actuator_limits: true }
    }
}

/// A Z3 solver holding the program's variables, reused for every check (push / pop).
pub struct ProgramChecker {
    solver: Solver,
    vars: Vec<Real>,
    paddle_min: Real,
    paddle_max: Real,
    symbolic: SymbolicBox,
    logic: ProgramLogic,
    checks: u64,
}

const PADDLE: usize = 4;

impl ProgramChecker {
    /// A checker for games with `config`.
    pub fn new(
        config: &PongConfig,
        symbolic: SymbolicBox,
        logic: ProgramLogic,
    ) -> Result<Self, SmtError> {
        if let Some(&bad) = symbolic.dims.iter().find(|&&d| d >= OBS_DIM) {
            return Err(SmtError::Config(format!("box dimension {bad} is not below {OBS_DIM}")));
        }
        if !(symbolic.radius.is_finite() && symbolic.radius >= 0.0) {
            return Err(SmtError::Config(format!(
                "box radius {} must be finite and >= 0",
                symbolic.radius
            )));
        }
        let (lo, hi) = config.paddle_range();
        let solver = Solver::new();
        let vars: Vec<Real> = OBS_NAMES.iter().map(|name| Real::new_const(*name)).collect();
        let (paddle_min, paddle_max) = (real(lo)?, real(hi)?);
        solver.assert(vars[PADDLE].ge(&paddle_min));
        solver.assert(vars[PADDLE].le(&paddle_max));
        Ok(ProgramChecker { solver, vars, paddle_min, paddle_max, symbolic, logic, checks: 0 })
    }

    /// Number of Z3 checks made so far.
    pub fn checks(&self) -> u64 {
        self.checks
    }

    /// Whether some input in the box around `state` satisfies the program's constraint for
    /// choosing `action` (a Z3 satisfiability check).
    pub fn may_choose(&mut self, state: &PongState, action: Action) -> Result<bool, SmtError> {
        let obs = state.observation();
        self.solver.push();
        let result = self.assert_and_check(&obs, action);
        self.solver.pop(1);
        self.checks += 1;
        result
    }

    fn assert_and_check(&self, obs: &[f32; OBS_DIM], action: Action) -> Result<bool, SmtError> {
        for (d, (&value, var)) in obs.iter().zip(&self.vars).enumerate() {
            if self.symbolic.dims.contains(&d) && self.symbolic.radius > 0.0 {
                let centre = real(value)?;
                let r = real(self.symbolic.radius)?;
                self.solver.assert(var.ge(Real::sub(&[&centre, &r])));
                self.solver.assert(var.le(Real::add(&[&centre, &r])));
            } else {
                self.solver.assert(var.eq(real(value)?));
            }
        }
        let paddle = &self.vars[PADDLE];
        let rule = match (action, self.logic.actuator_limits) {
            (Action::Left, true) => paddle.gt(&self.paddle_min),
            (Action::Right, true) => paddle.lt(&self.paddle_max),
            _ => Bool::from_bool(true),
        };
        self.solver.assert(&rule);
        match self.solver.check() {
            SatResult::Sat => Ok(true),
            SatResult::Unsat => Ok(false),
            SatResult::Unknown => {
                Err(SmtError::Unknown(self.solver.get_reason_unknown().unwrap_or_default()))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pong::serve;

    #[test]
    fn forbids_pushing_into_a_wall_and_allows_the_rest() {
        let config = PongConfig::default();
        let mut checker =
            ProgramChecker::new(&config, SymbolicBox::default(), ProgramLogic::default()).unwrap();
        let (lo, hi) = config.paddle_range();
        let free = PongState { paddle_x: 0.5, ..serve(&config, 1) };
        for a in Action::ALL {
            assert!(checker.may_choose(&free, a).unwrap(), "{a:?} in the middle");
        }
        let at_left = PongState { paddle_x: lo, ..free };
        assert!(!checker.may_choose(&at_left, Action::Left).unwrap());
        assert!(checker.may_choose(&at_left, Action::Right).unwrap());
        let at_right = PongState { paddle_x: hi, ..free };
        assert!(!checker.may_choose(&at_right, Action::Right).unwrap());
        assert!(checker.may_choose(&at_right, Action::Stay).unwrap());
        assert_eq!(checker.checks(), 7);
        let lenient = ProgramLogic { actuator_limits: false };
        let mut checker = ProgramChecker::new(&config, SymbolicBox::default(), lenient).unwrap();
        assert!(checker.may_choose(&at_left, Action::Left).unwrap());
    }

    #[test]
    fn a_box_over_the_paddle_widens_what_is_allowed() {
        let config = PongConfig::default();
        let (lo, _) = config.paddle_range();
        let at_left = PongState { paddle_x: lo, ..serve(&config, 1) };
        let wide = SymbolicBox { dims: vec![PADDLE], radius: 0.01 };
        let mut checker = ProgramChecker::new(&config, wide, ProgramLogic::default()).unwrap();
        assert!(
            checker.may_choose(&at_left, Action::Left).unwrap(),
            "some paddle_x in (lo, lo+0.01] allows Left"
        );
    }

    #[test]
    fn bad_settings_are_refused() {
        let config = PongConfig::default();
        assert!(ProgramChecker::new(
            &config,
            SymbolicBox { dims: vec![9], radius: 0.1 },
            ProgramLogic::default()
        )
        .is_err());
        assert!(ProgramChecker::new(
            &config,
            SymbolicBox { dims: vec![0], radius: f32::NAN },
            ProgramLogic::default()
        )
        .is_err());
    }
}
