//! lossless_flood: a test node that publishes `count` trajectory batches (one serve each) as
//! fast as the loss-sensitive QoS profile lets it, numbered 0.. with its own producer name, then stays up (so reliable
//! delivery can finish) until SIGINT or SIGTERM. It prints one JSON line when all are written.
//! The load test (`tests/tests/load.rs`) runs several of them against a recorder.

use anyhow::Context as _;
use fmrl_core::pong::{serve, Action, Outcome, PongConfig};
use fmrl_core::trajectory::Trajectory;
use fmrl_node::convert::trajectory_msg;
use fmrl_node::node::{self, start, Check, Param};
use fmrl_node::ros_args::ParamValue;
use pong_msgs::{MessageId, TrajectoryBatch};

fn params() -> Vec<Param> {
    vec![Param {
        name: "count",
        default: ParamValue::Integer(20_000),
        description: "trajectories to publish",
        check: Check::Positive,
        live: false,
    }]
}

fn main() -> std::process::ExitCode {
    node::main_handling_signals("lossless_flood", run())
}

async fn run() -> anyhow::Result<()> {
    let mut started = start("lossless_flood", &params())?;
    let count = started.count("count")?;
    let producer = started.producer();
    let topic = started.topic(&fmrl_node::topics::TRAJECTORIES)?;
    let publisher = started.node.create_publisher::<TrajectoryBatch>(&topic, None)?;
    started.spawn_spinner()?;
    node::wait_for_subscription(&publisher, &started.node).await;
    tracing::info!(%producer, "a subscription matched: publishing");
    let config = PongConfig::default();
    let started_at = std::time::Instant::now();
    for sequence in 0..count {
        // A real serve's first state and a trajectory's typical length (about 60 ticks).
        let t = Trajectory {
            id: sequence,
            serve_seed: Some(sequence),
            policy_version: 1,
            initial_state: serve(&config, sequence),
            actions: vec![Action::Stay; 60],
        };
        let id = MessageId { producer: producer.clone(), sequence };
        let msg = TrajectoryBatch {
            id: id.clone(),
            batch_step: sequence,
            trajectories: vec![trajectory_msg(&t, Outcome::Returned, id)],
        };
        publisher.async_publish(msg).await.with_context(|| format!("publish {sequence} failed"))?;
        if (sequence + 1) % 5000 == 0 {
            tracing::info!(published = sequence + 1, "progress");
        }
    }
    let seconds = started_at.elapsed().as_secs_f64();
    println!(
        "{}",
        serde_json::json!({ "producer": producer, "published": count, "seconds": seconds })
    );
    node::shutdown_signal().await;
    Ok(())
}
