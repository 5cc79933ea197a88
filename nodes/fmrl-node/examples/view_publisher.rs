//! Publishes the live view of a few served Pong games on `view`
//! (`visualization_msgs/MarkerArray`, QoS `pong_msgs::qos::VIEW`) at 10 Hz until SIGINT or
//! SIGTERM, for RViz, Foxglove and the rclpy interop test.
//!
//! ```sh
//! cargo run -p fmrl-node --example view_publisher -- --games 3
//! ```
//!
//! Before publishing it prints one JSON line on stdout: `{"frame_id", "config", "seeds",
//! "states"}`, the games it draws (serves 0, 1, ... of the held-out evaluation stream).
//! `--schema` prints the Rust schema of the view's message types as JSON instead and exits.

use std::time::Duration;

use anyhow::Context;
use fmrl_core::pong::{serve, PongConfig};
use fmrl_core::seeds::{Purpose, SeedStream, HELD_OUT_SEED};
use fmrl_node::node::{main_with, start};
use fmrl_node::view::game_markers;
use pong_msgs::view::{MarkerArray, Time};

/// The coordinate frame of the markers (RViz's default fixed frame).
const FRAME_ID: &str = "map";
/// Time between two views.
const PERIOD: Duration = Duration::from_millis(100);

fn main() -> std::process::ExitCode {
    if std::env::args().skip(1).any(|a| a == "--schema") {
        return match serde_json::to_string(&pong_msgs::view::schema()) {
            Ok(json) => {
                println!("{json}");
                std::process::ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("view_publisher: error: {e}");
                std::process::ExitCode::FAILURE
            }
        };
    }
    main_with("view_publisher", run())
}

/// The value of `--games`, 3 when absent.
fn games_arg(args: &[String]) -> anyhow::Result<usize> {
    match args.iter().position(|a| a == "--games") {
        None => Ok(3),
        Some(i) => args
            .get(i + 1)
            .and_then(|v| v.parse::<usize>().ok())
            .filter(|&n| n > 0)
            .context("--games needs a number of games, at least 1"),
    }
}

async fn run() -> anyhow::Result<()> {
    let mut started = start("view_publisher", &[])?;
    let games = games_arg(&started.own_args)?;
    let config = PongConfig::default();
    let stream = SeedStream::new(HELD_OUT_SEED, Purpose::Evaluation);
    let seeds: Vec<u64> = (0..games as u64).map(|i| stream.serve_seed(i)).collect();
    let states: Vec<_> = seeds.iter().map(|&s| serve(&config, s)).collect();
    let shown = serde_json::json!({
        "frame_id": FRAME_ID, "config": config, "seeds": seeds, "states": states,
    });
    println!("{shown}");

    let topic = started.topic(&fmrl_node::topics::VIEW)?;
    let node = &mut started.node;
    let view = node.create_publisher::<MarkerArray>(&topic, None)?;
    started.spawn_spinner()?;
    tracing::info!(games, topic = fmrl_node::topics::VIEW.name, "publishing the view at 10 Hz");
    let mut tick = tokio::time::interval(PERIOD);
    loop {
        tick.tick().await;
        let markers = game_markers(&states, &config, FRAME_ID, Time::now());
        // A frame that finds the send window full is dropped and replaced by the next one.
        if let Err(e) = view.async_publish(markers).await {
            tracing::warn!(error = %e, "cannot publish the view");
        }
    }
}
