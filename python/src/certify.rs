//! Certification from Python: [`fmrl_core::certify`]'s prover and independent checker, the
//! code `fmrl certify` and `fmrl certify check` run.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::PathBuf;

use pyo3::prelude::*;

use fmrl_core::certify::cert::{policy_id, Certificate, Summary};
use fmrl_core::certify::check::{check, Checked};
use fmrl_core::certify::prove::{ProofLimits, Subject};
use fmrl_core::certify::search::{certify_region, SearchOptions};
use fmrl_core::certify::ServeSpace;

use crate::policy::Policy;
use crate::{config_from_json, os_error, value_error};

/// Decides the whole serve space of the game `config` (JSON) for `policy` within `time_limit`
/// seconds (none: to the end) on `threads` threads (none: every core); writes the certificate
/// to `out` when given. The summary as JSON, the same as `fmrl certify --json` prints.
#[pyfunction]
#[pyo3(signature = (policy, config, time_limit = None, threads = None, out = None))]
pub fn certify(
    py: Python<'_>,
    policy: &Policy,
    config: &str,
    time_limit: Option<f64>,
    threads: Option<usize>,
    out: Option<PathBuf>,
) -> PyResult<String> {
    let config = config_from_json(config)?;
    if let Some(t) = time_limit {
        if !(t.is_finite() && t > 0.0) {
            return Err(value_error(format!("time_limit {t} is not a positive number of seconds")));
        }
    }
    if threads == Some(0) {
        return Err(value_error("threads must be at least 1"));
    }
    let defaults = SearchOptions::default();
    let limits = ProofLimits::for_game(&config);
    let options = SearchOptions {
        threads: threads.unwrap_or(defaults.threads),
        time_limit_seconds: time_limit,
        max_spans: limits.max_spans,
        paddle_resolution: limits.paddle_resolution,
        ..defaults
    };
    // An unwritable path fails before the work, not after.
    let file = out.as_ref().map(|p| File::create(p).map_err(|e| os_error(p, e))).transpose()?;
    let core_policy = policy.inner.clone();
    let cert = py.detach(|| {
        let region = ServeSpace::of(&config).bounds;
        let id = policy_id(&core_policy);
        let result =
            certify_region(&config, &Subject::policy(core_policy), &region, &options, &|_| {});
        Certificate::new(id, &config, &region, &options, &result)
    });
    if let (Some(file), Some(path)) = (file, &out) {
        cert.write(&mut BufWriter::new(file)).map_err(|e| os_error(path, e))?;
    }
    serde_json::to_string(&Summary::of(&cert)).map_err(value_error)
}

/// Re-checks the certificate at `path` for `policy` with the independent checker; its report
/// as JSON, or a `ValueError` naming the flaw of a rejected certificate.
#[pyfunction]
pub fn check_certificate(py: Python<'_>, path: PathBuf, policy: &Policy) -> PyResult<String> {
    let file = File::open(&path).map_err(|e| os_error(&path, e))?;
    let cert = Certificate::read(BufReader::new(file))
        .map_err(|e| value_error(format!("{} is not a valid certificate: {e}", path.display())))?;
    let core_policy = policy.inner.clone();
    let report = py
        .detach(|| check(&cert, &Checked::Policy(&core_policy)))
        .map_err(|flaw| value_error(format!("certificate {} rejected: {flaw}", path.display())))?;
    serde_json::to_string(&report).map_err(value_error)
}
