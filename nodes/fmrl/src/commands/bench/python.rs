//! The Python package's vector environment against the Rust batch simulator it wraps:
//! `fmrl.make_vector_env(256)` stepped from Python (`python -m fmrl._bench`, another process)
//! beside [`PongBatch`] at 256 games stepped here with the same next-step autoreset, timed
//! before and after the Python run.

use std::path::Path;
use std::process::Command;

use anyhow::Context as _;
use fmrl_core::pong::{Action, PongBatch, PongConfig, OBS_DIM};
use fmrl_core::seeds::{Purpose, SeedStream};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::compute::median_rate;

/// Games per step in both measurements.
pub const ENVS: usize = 256;

/// Python against Rust, game steps per second.
#[derive(Serialize)]
pub struct PythonEnv {
    /// Games per step.
    pub envs: usize,
    /// `PongBatch` stepped in this process (the mean of the runs before and after Python's).
    pub rust_steps_per_s: f64,
    /// `fmrl.make_vector_env` stepped from Python.
    pub python_steps_per_s: f64,
    /// Python's rate over Rust's.
    pub ratio: f64,
    /// Python's version.
    pub python: String,
    /// Gymnasium's version.
    pub gymnasium: String,
}

#[derive(Deserialize)]
struct Measured {
    steps_per_s: f64,
    python: String,
    gymnasium: String,
}

/// The Rust reference: what one `VectorGame.step` does, without Python.
fn rust_rate(quick: bool) -> f64 {
    let config = PongConfig::default();
    let stream = SeedStream::new(0, Purpose::Training);
    let seeds: Vec<u64> = (0..ENVS as u64).map(|i| stream.serve_seed(i)).collect();
    let Ok(mut batch) = PongBatch::new(config, &seeds) else { return 0.0 };
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let table: Vec<Vec<Action>> =
        (0..64).map(|_| (0..ENVS).map(|_| Action::ALL[rng.random_range(0..3)]).collect()).collect();
    let mut pending = vec![false; ENVS];
    let mut selected = Vec::with_capacity(ENVS);
    let mut obs = vec![0.0f32; ENVS * OBS_DIM];
    let (mut k, mut next) = (0usize, ENVS as u64);
    median_rate(ENVS as u64, quick, || {
        selected.clear();
        selected.extend((0..ENVS).filter(|&i| !pending[i]));
        let done: Vec<bool> =
            batch.step_selected(&selected, &table[k % 64]).iter().map(|r| r.done()).collect();
        for i in 0..ENVS {
            if pending[i] {
                batch.reset_env(i, stream.serve_seed(next));
                next += 1;
                pending[i] = false;
            } else if done[i] {
                pending[i] = true;
            }
        }
        batch.observations_into(&mut obs);
        std::hint::black_box(&obs);
        k += 1;
    })
}

/// Runs the section with the interpreter `python` (the `.venv` that scripts/setup-python.sh
/// builds the package into).
pub fn run(python: &Path, quick: bool) -> anyhow::Result<PythonEnv> {
    tracing::info!(python = %python.display(), "python: the vector env against the batch simulator");
    let before = rust_rate(quick);
    let (window, repeats) = if quick { ("0.03", "3") } else { ("0.25", "7") };
    let out = Command::new(python)
        .args(["-m", "fmrl._bench", "--envs", &ENVS.to_string(), "--window", window])
        .args(["--repeats", repeats])
        .output()
        .with_context(|| {
            format!(
                "cannot run {} (make it with scripts/setup-python.sh, or pass --python)",
                python.display()
            )
        })?;
    anyhow::ensure!(
        out.status.success(),
        "{} -m fmrl._bench failed (is the package built? scripts/setup-python.sh builds it): {}",
        python.display(),
        String::from_utf8_lossy(&out.stderr).trim()
    );
    let measured: Measured = serde_json::from_slice(&out.stdout).with_context(|| {
        format!("fmrl._bench printed {:?}", String::from_utf8_lossy(&out.stdout))
    })?;
    let after = rust_rate(quick);
    let rust = (before + after) / 2.0;
    Ok(PythonEnv {
        envs: ENVS,
        rust_steps_per_s: rust,
        python_steps_per_s: measured.steps_per_s,
        ratio: measured.steps_per_s / rust,
        python: measured.python,
        gymnasium: measured.gymnasium,
    })
}
