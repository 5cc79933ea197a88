//! The sample-efficiency experiment: REINFORCE at growing budgets against DAgger with the
//! diagnosis expert started from a poor REINFORCE policy, every miss rate on the same held-out
//! serves.
//!
//! REINFORCE is one run to the largest budget, evaluated whenever it passes a budget (a run
//! evaluated along the way is a learning curve; separate runs per budget would only add noise).
//! DAgger starts from the REINFORCE policy at `dagger_init_steps` and is evaluated on the
//! held-out serves after every iteration (evaluation is not charged to either method). DAgger's
//! simulator total includes the REINFORCE warm-up that produced its starting policy.

use serde::{Deserialize, Serialize};

use crate::dagger::{self, DaggerConfig, DaggerError, Totals};
use crate::eval::held_out;
use crate::policy::Policy;
use crate::pong::{PongConfig, PongError};
use crate::reinforce::{self, ReinforceConfig, ReinforceError};
use crate::seeds::HELD_OUT_SEED;

/// Settings of the experiment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleEfficiencyConfig {
    /// Seed of both methods' training.
    pub seed: u64,
    /// REINFORCE budgets (environment steps) at which it is evaluated, ascending.
    pub reinforce_budgets: Vec<u64>,
    /// The REINFORCE budget whose policy DAgger starts from (must be one of the budgets).
    pub dagger_init_steps: u64,
    /// DAgger settings.
    pub dagger: DaggerConfig,
    /// REINFORCE settings (its `env_steps` is replaced by the largest budget).
    pub reinforce: ReinforceConfig,
    /// Held-out serves per evaluation.
    pub held_out_serves: u64,
}

impl Default for SampleEfficiencyConfig {
    fn default() -> Self {
        SampleEfficiencyConfig {
            seed: 0,
            reinforce_budgets: vec![
                100_000,
                300_000,
                1_000_000,
                3_000_000,
                10_000_000,
                30_000_000,
                100_000_000,
            ],
            dagger_init_steps: 3_000_000,
            dagger: DaggerConfig::default(),
            reinforce: ReinforceConfig::default(),
            held_out_serves: 10_000,
        }
    }
}

/// One point of a learning curve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Expert labels used so far (0 for REINFORCE).
    pub labels: u64,
    /// Simulator ticks used so far, everything included.
    pub simulator_steps: u64,
    /// State-action samples the learner trained on (REINFORCE: environment steps; DAgger: labels).
    pub training_samples: u64,
    /// Held-out misses.
    pub misses: u64,
    /// Held-out miss rate.
    pub miss_rate: f64,
}

/// Everything the experiment measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleEfficiencyResult {
    /// The settings.
    pub config: SampleEfficiencyConfig,
    /// Seed of the held-out serves.
    pub held_out_seed: u64,
    /// REINFORCE at each budget.
    pub reinforce: Vec<CurvePoint>,
    /// REINFORCE wall time, seconds.
    pub reinforce_seconds: f64,
    /// The starting policy of DAgger, on the held-out serves.
    pub dagger_init: CurvePoint,
    /// DAgger after each iteration.
    pub dagger: Vec<CurvePoint>,
    /// The policy DAgger returned (best on validation), charged with every tick of the run
    /// (the last iteration's and the clean rollout's) and every label of D.
    pub dagger_returned: CurvePoint,
    /// The iteration whose policy that is (0: DAgger's starting policy).
    pub dagger_returned_iteration: usize,
    /// DAgger's sample accounting (without the warm-up).
    pub dagger_totals: Totals,
    /// DAgger wall time, seconds.
    pub dagger_seconds: f64,
    /// Why DAgger stopped.
    pub dagger_stop: String,
}

/// Why the experiment could not run.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// A setting is inconsistent.
    #[error("invalid experiment setting: {0}")]
    Config(String),
    /// REINFORCE failed.
    #[error(transparent)]
    Reinforce(#[from] ReinforceError),
    /// DAgger failed.
    #[error(transparent)]
    Dagger(#[from] DaggerError),
    /// The game configuration is invalid.
    #[error(transparent)]
    Pong(#[from] PongError),
}

/// Progress of the experiment, for the caller's bars and logs.
pub enum Progress<'a> {
    /// REINFORCE passed a budget.
    Reinforce(&'a CurvePoint),
    /// A DAgger iteration finished.
    Dagger(&'a CurvePoint),
}

/// Runs the experiment.
pub fn sample_efficiency(
    pong: &PongConfig,
    config: &SampleEfficiencyConfig,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<SampleEfficiencyResult, ExperimentError> {
    let budgets = &config.reinforce_budgets;
    if budgets.is_empty() || budgets.windows(2).any(|w| w[0] >= w[1]) || budgets[0] == 0 {
        return Err(ExperimentError::Config(
            "REINFORCE budgets must be positive and ascending".into(),
        ));
    }
    if !budgets.contains(&config.dagger_init_steps) {
        return Err(ExperimentError::Config(format!(
            "the DAgger starting budget {} is not one of the REINFORCE budgets {budgets:?}",
            config.dagger_init_steps
        )));
    }
    if config.held_out_serves == 0 {
        return Err(ExperimentError::Config("held_out_serves must be at least 1".into()));
    }
    let measure = |policy: &Policy, labels: u64, simulator_steps: u64, training_samples: u64| {
        held_out(pong, policy, config.held_out_serves).map(|r| CurvePoint {
            labels,
            simulator_steps,
            training_samples,
            misses: r.misses,
            miss_rate: r.miss_rate,
        })
    };

    let reinforce_config = ReinforceConfig {
        env_steps: *budgets.last().unwrap_or(&1),
        seed: config.seed,
        ..config.reinforce.clone()
    };
    let started = std::time::Instant::now();
    let mut curve = Vec::new();
    let mut init = None;
    let mut next = 0;
    let mut failure = None;
    let mut at_budget = |env_steps: u64, policy: &Policy| -> Result<(), PongError> {
        while next < budgets.len() && env_steps >= budgets[next] {
            let point = measure(policy, 0, env_steps, env_steps)?;
            progress(Progress::Reinforce(&point));
            if budgets[next] == config.dagger_init_steps {
                init = Some((policy.clone(), point.clone()));
            }
            curve.push(point);
            next += 1;
        }
        Ok(())
    };
    let (last_policy, last) =
        reinforce::train(pong, &reinforce_config, None, &mut |stats, policy| {
            if failure.is_none() {
                failure = at_budget(stats.env_steps, policy).err();
            }
        })?;
    if let Some(e) = failure {
        return Err(e.into());
    }
    // The run ends on its budget, usually between two updates: the final policy is that budget's.
    at_budget(last.env_steps, &last_policy)?;
    let reinforce_seconds = started.elapsed().as_secs_f64();
    let (init_policy, dagger_init) = init.ok_or_else(|| {
        ExperimentError::Config("REINFORCE never reached the DAgger starting budget".into())
    })?;

    let started = std::time::Instant::now();
    let dagger_config = DaggerConfig { seed: config.seed, ..config.dagger.clone() };
    let warm_up = dagger_init.simulator_steps;
    let mut dagger_curve = Vec::new();
    let mut failure = None;
    let outcome = dagger::train(pong, &dagger_config, init_policy, &mut |it, policy| {
        if failure.is_some() {
            return;
        }
        let labels = it.labels_total as u64;
        match measure(policy, labels, warm_up + it.simulator_steps_so_far, labels) {
            Ok(point) => {
                progress(Progress::Dagger(&point));
                dagger_curve.push(point);
            }
            Err(e) => failure = Some(e),
        }
    })?;
    if let Some(e) = failure {
        return Err(e.into());
    }
    let labels = outcome.dataset.len() as u64;
    let dagger_returned =
        measure(&outcome.policy, labels, warm_up + outcome.totals.all_steps(), labels)?;
    let dagger_seconds = started.elapsed().as_secs_f64();
    Ok(SampleEfficiencyResult {
        config: config.clone(),
        held_out_seed: HELD_OUT_SEED,
        reinforce: curve,
        reinforce_seconds,
        dagger_init,
        dagger: dagger_curve,
        dagger_returned,
        dagger_returned_iteration: outcome.returned_iteration,
        dagger_totals: outcome.totals,
        dagger_seconds,
        dagger_stop: format!("{:?}", outcome.stop),
    })
}
