//! The paper's SMT encoding of the network (section 4), for Z3.
//!
//! Inputs in the box are real variables, the others constants; the input normalisation is an
//! exact affine map; every affine output gets a variable and one equality
//! `z_j = sum_k W_jk h_k + b_j`; a ReLU `y = max(z, 0)` is the disjunction
//! `(z < 0 and y = 0) or (z >= 0 and y = z)`; the query asks for an input whose argmax is not
//! `a*` under the concrete tie-breaking (lowest index wins): some `a < a*` with `z_a >= z_a*`
//! or some `a > a*` with `z_a > z_a*`. Every number is the exact rational of its `f32`.
//!
//! The tightened encoding adds what the bounds proved: a ReLU known active is the identity, one
//! known inactive is zero (its neuron disappears), and every remaining pre-activation carries
//! its bounds `l <= z <= u` as extra (implied, hence sound) constraints.

use z3::ast::{Bool, Real};
use z3::{Params, SatResult, Solver};

use super::bounds::{LayerBounds, Phase, SOUNDNESS_MARGIN};
use crate::policy::Mlp;
use crate::smt::{real, real64, SmtError};

/// The network's numbers as Z3 rationals, built once per thread and policy.
pub struct EncodedNet {
    offset: Vec<Real>,
    scale: Vec<Real>,
    weights: Vec<Vec<Vec<Real>>>,
    biases: Vec<Vec<Real>>,
}

/// What Z3 said.
#[derive(Clone, Debug, PartialEq)]
pub enum SmtAnswer {
    /// No input in the box changes the action.
    Unsat,
    /// An input in the box (values of the box dimensions, as `f64` approximations of Z3's
    /// rationals) that changes the action.
    Sat(Vec<f64>),
    /// Z3 gave up (timeout or incompleteness).
    Unknown(String),
}

/// A query in the terms of the encoding.
pub struct SmtQuery<'a> {
    /// Lower corner of the input box (equal to `hi` in fixed dimensions).
    pub lo: &'a [f32],
    /// Upper corner of the input box.
    pub hi: &'a [f32],
    /// The action that must not change.
    pub action: usize,
    /// Bounds for the tightened encoding; `None` gives the plain one.
    pub bounds: Option<&'a LayerBounds>,
    /// Z3 time limit in milliseconds.
    pub timeout_ms: u32,
    /// Required lead of the competing logit (0: the concrete tie-breaking rule). A positive
    /// margin asks for a witness away from ties, where `f32` rounding cannot undo it.
    pub margin: f32,
}

impl EncodedNet {
    /// Converts every parameter of `net` to an exact rational.
    pub fn new(net: &Mlp) -> Result<EncodedNet, SmtError> {
        let reals =
            |v: &mut dyn Iterator<Item = f32>| v.map(real).collect::<Result<Vec<Real>, SmtError>>();
        let offset = reals(&mut net.input_offset().iter().copied())?;
        let scale = reals(&mut net.input_scale().iter().copied())?;
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        for layer in net.layers() {
            let rows = layer
                .weights
                .rows()
                .into_iter()
                .map(|row| reals(&mut row.iter().copied()))
                .collect::<Result<Vec<_>, _>>()?;
            weights.push(rows);
            biases.push(reals(&mut layer.bias.iter().copied())?);
        }
        Ok(EncodedNet { offset, scale, weights, biases })
    }

    /// Decides the query with Z3.
    pub fn check(&self, query: &SmtQuery<'_>) -> Result<SmtAnswer, SmtError> {
        let solver = Solver::new();
        let mut params = Params::new();
        params.set_u32("timeout", query.timeout_ms);
        solver.set_params(&params);
        let mut inputs = Vec::with_capacity(query.lo.len());
        let mut free = Vec::new();
        for d in 0..query.lo.len() {
            if query.lo[d] == query.hi[d] {
                inputs.push(real(query.lo[d])?);
            } else {
                let x = Real::new_const(format!("x{d}"));
                solver.assert(x.ge(real(query.lo[d])?));
                solver.assert(x.le(real(query.hi[d])?));
                free.push((d, x.clone()));
                inputs.push(x);
            }
        }
        let mut h: Vec<Real> = inputs
            .iter()
            .zip(self.offset.iter().zip(&self.scale))
            .map(|(x, (o, s))| Real::mul(&[&Real::sub(&[x, o]), s]))
            .collect();
        let zero = real(0.0)?;
        let last = self.weights.len() - 1;
        for (l, (rows, biases)) in self.weights.iter().zip(&self.biases).enumerate() {
            let mut next = Vec::with_capacity(rows.len());
            for (j, (row, b)) in rows.iter().zip(biases).enumerate() {
                let phase = match (query.bounds, l < last) {
                    (Some(bounds), true) => bounds.phase(l, j),
                    _ => Phase::Unstable,
                };
                if phase == Phase::Inactive {
                    next.push(zero.clone());
                    continue;
                }
                let mut terms: Vec<Real> =
                    row.iter().zip(&h).map(|(w, x)| Real::mul(&[w, x])).collect();
                terms.push(b.clone());
                let z = Real::new_const(format!("z{l}_{j}"));
                solver.assert(z.eq(Real::add(&terms)));
                if l == last {
                    next.push(z);
                    continue;
                }
                match phase {
                    Phase::Active => next.push(z),
                    _ => {
                        if let Some(bounds) = query.bounds {
                            // Padded by the margin that covers the bounds' own f64 rounding.
                            solver.assert(z.ge(real64(bounds.lower[l][j] - SOUNDNESS_MARGIN)?));
                            solver.assert(z.le(real64(bounds.upper[l][j] + SOUNDNESS_MARGIN)?));
                        }
                        let y = Real::new_const(format!("y{l}_{j}"));
                        let off = Bool::and(&[z.lt(&zero), y.eq(&zero)]);
                        let on = Bool::and(&[z.ge(&zero), y.eq(&z)]);
                        solver.assert(Bool::or(&[off, on]));
                        next.push(y);
                    }
                }
            }
            h = next;
        }
        let target = &h[query.action];
        let lead = Real::add(&[target, &real(query.margin)?]);
        let flips: Vec<Bool> = h
            .iter()
            .enumerate()
            .filter(|(a, _)| *a != query.action)
            .map(|(a, z)| {
                if query.margin > 0.0 {
                    z.ge(&lead)
                } else if a < query.action {
                    z.ge(target)
                } else {
                    z.gt(target)
                }
            })
            .collect();
        solver.assert(Bool::or(&flips));
        match solver.check() {
            SatResult::Unsat => Ok(SmtAnswer::Unsat),
            SatResult::Unknown => Ok(SmtAnswer::Unknown(
                solver.get_reason_unknown().unwrap_or_else(|| "unknown".into()),
            )),
            SatResult::Sat => {
                let model = solver
                    .get_model()
                    .ok_or_else(|| SmtError::Unknown("no model for a sat answer".into()))?;
                let mut witness: Vec<f64> = query.lo.iter().map(|&v| f64::from(v)).collect();
                for (d, x) in &free {
                    let value = model
                        .eval(x, true)
                        .ok_or_else(|| SmtError::Unknown("model lacks an input".into()))?;
                    witness[*d] = value
                        .approx(20)
                        .parse::<f64>()
                        .map_err(|e| SmtError::Unknown(format!("model value: {e}")))?;
                }
                Ok(SmtAnswer::Sat(witness))
            }
        }
    }
}
