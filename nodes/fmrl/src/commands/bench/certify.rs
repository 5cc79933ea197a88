//! The certifier: boxes and bound passes per second on a fixed region of the serve space, side
//! by side with one and with every thread, for networks of three widths and for the oracle; and
//! a run over all of `S` within the target's budget, of the pipeline's final policy when the
//! pipeline section ran (else of the trained policy), which says how much of `S` that budget
//! decides.

use fmrl_core::certify::prove::Subject;
use fmrl_core::certify::search::{
    certify, certify_region, Progress, SearchOptions, SearchResult, Status,
};
use fmrl_core::certify::ServeBox;
use fmrl_core::policy::Policy;
use fmrl_core::pong::PongConfig;
use serde::Serialize;

/// The region every timed run certifies: the fastest descents (three landing bands) from the
/// right half, slow to the right, so that some land beyond the right wall's reflection.
pub const REGION: ServeBox =
    ServeBox { lo: [0.5, 0.0, -0.02, 0.05], hi: [0.95, 0.012, -0.0196, 0.95] };

/// The budget of the run over all of `S`: the target's own (all of `S` decided within 10
/// minutes), so that the run measures the target rather than a fraction of it.
pub const WHOLE_LIMIT_SECONDS: f64 = 600.0;

/// The open fraction of `S` the target allows.
pub const WHOLE_OPEN_TARGET: f64 = 1e-6;

/// One timed run.
#[derive(Serialize)]
pub struct CertRun {
    /// What was certified.
    pub subject: String,
    /// The proof method: `relational` or `interval`.
    pub method: &'static str,
    /// Worker threads.
    pub threads: usize,
    /// Wall seconds.
    pub seconds: f64,
    /// Boxes tried per second.
    pub boxes_per_s: f64,
    /// Bound passes per second.
    pub bound_passes_per_s: f64,
    /// Fraction of the run's region decided (certified or failing).
    pub decided_fraction: f64,
    /// Fraction certified.
    pub certified_fraction: f64,
    /// Fraction failing.
    pub failing_fraction: f64,
    /// Fraction open.
    pub open_fraction: f64,
    /// Whether the time limit ended it.
    pub timed_out: bool,
}

/// The certifier figures.
#[derive(Serialize)]
pub struct Certify {
    /// The timed region, `[lo, hi]`.
    pub region: [[f32; 4]; 2],
    /// Runs on the region.
    pub runs: Vec<CertRun>,
    /// Their budget each.
    pub region_limit_seconds: f64,
    /// The whole-`S` run's policy (named by its `subject`) over all of `S` within
    /// `whole_limit_seconds`.
    pub whole: CertRun,
    /// That run's budget.
    pub whole_limit_seconds: f64,
    /// Seconds into that run when at most [`WHOLE_OPEN_TARGET`] of `S` was left undecided
    /// (an undecided box ends failing or open, so the open fraction was at most that then);
    /// `None` if not within the budget.
    pub whole_open_target_seconds: Option<f64>,
}

/// One run's figures, its fractions of `region`.
pub(super) fn summarise(
    subject: String,
    options: &SearchOptions,
    region: &ServeBox,
    r: &SearchResult,
) -> CertRun {
    let threads = options.threads;
    let volume = region.volume();
    let share = |s: Status| {
        0.0 + r.leaves.iter().filter(|l| l.status == s).map(|l| l.serves.volume()).sum::<f64>()
            / volume
    };
    let (certified, failing, open) =
        (share(Status::Certified), share(Status::Failing), share(Status::Open));
    let seconds = r.stats.seconds.max(1e-9);
    CertRun {
        subject,
        method: if options.relational { "relational" } else { "interval" },
        threads,
        seconds: r.stats.seconds,
        boxes_per_s: r.stats.boxes_tried as f64 / seconds,
        bound_passes_per_s: r.stats.bound_passes as f64 / seconds,
        decided_fraction: certified + failing,
        certified_fraction: certified,
        failing_fraction: failing,
        open_fraction: open,
        timed_out: r.stats.timed_out,
    }
}

/// Runs the certifier section: the timed region with `policy`, all of `S` with `whole_policy`
/// (named `whole_name` in the report).
pub fn run(
    policy: &Policy,
    whole_policy: &Policy,
    whole_name: &str,
    quick: bool,
) -> anyhow::Result<Certify> {
    let config = PongConfig::default();
    let all = std::thread::available_parallelism().map_or(1, |n| n.get());
    let limit = if quick { 2.0 } else { 20.0 };
    let mut runs = Vec::new();
    let mut timed = |name: String, subject: &Subject, threads: usize, relational: bool| {
        let options = SearchOptions {
            threads,
            time_limit_seconds: Some(limit),
            relational,
            ..SearchOptions::default()
        };
        tracing::info!(subject = %name, threads, relational, "certifier on the bench region");
        let r = certify_region(&config, subject, &REGION, &options, &|_| {});
        runs.push(summarise(name, &options, &REGION, &r));
    };
    let trained = Subject::policy(policy.clone());
    let widths = policy.net.layer_sizes();
    for threads in [1, all] {
        timed(format!("trained policy {widths:?}"), &trained, threads, true);
    }
    // Both methods side by side on one machine state.
    timed(format!("trained policy {widths:?}"), &trained, all, false);
    for hidden in [[16, 16], [32, 32], [64, 64]] {
        let random = Policy::new_random(&config, &hidden, 1)?;
        timed(
            format!("random network {:?}", random.net.layer_sizes()),
            &Subject::policy(random),
            all,
            true,
        );
    }
    timed("oracle".into(), &Subject::Oracle, all, true);
    let whole_limit_seconds = if quick { 3.0 } else { WHOLE_LIMIT_SECONDS };
    tracing::info!(seconds = whole_limit_seconds, "certifier on all of S");
    let options = SearchOptions {
        threads: all,
        time_limit_seconds: Some(whole_limit_seconds),
        ..SearchOptions::default()
    };
    // Only progress before the deadline counts: past it, what is left is labelled open.
    let started = std::time::Instant::now();
    let reached = std::sync::Mutex::new(None);
    let watch = |p: Progress| {
        let at = started.elapsed().as_secs_f64();
        if at < whole_limit_seconds && 1.0 - p.decided <= WHOLE_OPEN_TARGET {
            reached.lock().unwrap_or_else(|e| e.into_inner()).get_or_insert(at);
        }
    };
    let r = certify(&config, &Subject::policy(whole_policy.clone()), &options, &watch);
    let whole_open_target_seconds = reached.into_inner().unwrap_or_else(|e| e.into_inner());
    let space = fmrl_core::certify::ServeSpace::of(&config).bounds;
    let whole = summarise(whole_name.to_string(), &options, &space, &r);
    Ok(Certify {
        region: [REGION.lo, REGION.hi],
        runs,
        region_limit_seconds: limit,
        whole,
        whole_limit_seconds,
        whole_open_target_seconds,
    })
}
