//! Verification queries as VNN-LIB properties and verdicts in the VNN-COMP result format.
//!
//! A property states the *unsafe* region, as VNN-LIB does: the input box, and that some other
//! action's logit is at least `a*`'s. (`>=` for every competitor: VNN-LIB has no strict
//! comparison, so at exact ties this is slightly stronger than the concrete lowest-index rule.)
//! `unsat` therefore means robust. Bounds are the box's `f32` values printed exactly.

use std::fmt::Write;

use crate::pong::{Action, OBS_DIM, OBS_NAMES};
use crate::verify::{QueryResult, Verdict};

fn exact(x: f32) -> String {
    // Every f32 has a finite decimal expansion; f64's Display of it round-trips, and an f32
    // converted to f64 is exact, so this prints a decimal equal to the f32 within 1e-17.
    let v = f64::from(x);
    if v == v.trunc() && v.abs() < 1e15 {
        format!("{v:.1}")
    } else {
        format!("{v}")
    }
}

/// The VNN-LIB text of one query.
pub fn property(
    index: usize,
    lo: &[f32; OBS_DIM],
    hi: &[f32; OBS_DIM],
    action: Action,
    outputs: usize,
) -> String {
    let mut p = String::new();
    let _ = writeln!(
        p,
        "; fmrl query {index}: the policy must choose {action:?} (output {}) everywhere in the box",
        action.index()
    );
    let _ = writeln!(p, "; inputs: {}", OBS_NAMES.join(", "));
    for d in 0..OBS_DIM {
        let _ = writeln!(p, "(declare-const X_{d} Real)");
    }
    for a in 0..outputs {
        let _ = writeln!(p, "(declare-const Y_{a} Real)");
    }
    for d in 0..OBS_DIM {
        let _ = writeln!(p, "(assert (>= X_{d} {}))", exact(lo[d]));
        let _ = writeln!(p, "(assert (<= X_{d} {}))", exact(hi[d]));
    }
    let target = action.index();
    let rivals: Vec<String> = (0..outputs)
        .filter(|&a| a != target)
        .map(|a| format!("(and (>= Y_{a} Y_{target}))"))
        .collect();
    let _ = writeln!(p, "(assert (or {}))", rivals.join(" "));
    p
}

/// A verdict in the VNN-COMP result format (`unsat`, `sat` with the witness, or `unknown`).
pub fn result(r: &QueryResult, logits_at: impl Fn(&[f32]) -> Vec<f32>) -> String {
    match &r.verdict {
        Verdict::Robust { .. } => "unsat\n".into(),
        Verdict::Unknown { .. } => "unknown\n".into(),
        Verdict::Counterexample { state, .. } => {
            let x = state.observation();
            let y = logits_at(&x);
            let mut s = String::from("sat\n(");
            for (d, v) in x.iter().enumerate() {
                let _ = write!(s, "(X_{d} {})", exact(*v));
                s.push(if d + 1 < x.len() || !y.is_empty() { '\n' } else { ')' });
            }
            for (a, v) in y.iter().enumerate() {
                let _ = write!(s, "(Y_{a} {})", exact(*v));
                s.push(if a + 1 < y.len() { '\n' } else { ')' });
            }
            s.push('\n');
            s
        }
    }
}
