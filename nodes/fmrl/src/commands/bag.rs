//! `fmrl bag info | episodes | resimulate`: what a recorded bag holds, its episodes, and a
//! bit-for-bit re-simulation of every recorded serve. A damaged bag is read up to the damage,
//! which is reported; the commands then still list what was recovered.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, Subcommand};
use fmrl_core::bag::{read_bag, BagRead};
use fmrl_core::pong::{Outcome, PongConfig};
use fmrl_node::convert;
use fmrl_node::topics::from_cdr;
use serde::Serialize;

use super::print_json;
use crate::logging::Output;

/// `fmrl bag` subcommands.
#[derive(Subcommand)]
pub enum BagCommand {
    /// Files, topics, types, message counts and time span of a bag.
    Info(BagArgs),
    /// The recorded serves: outcome, length, policy version, seed.
    Episodes(EpisodesArgs),
    /// Re-simulates every recorded serve and compares it bit for bit.
    Resimulate(ResimulateArgs),
    /// Draws a recorded serve, or the serve from a recorded counterexample, to PNG, SVG or an
    /// animated GIF.
    Render(RenderArgs),
}

/// Arguments of `fmrl bag render`.
#[derive(Args)]
pub struct RenderArgs {
    /// Bag directory (rosbag2) or a single .mcap file.
    pub bag: PathBuf,
    /// The trajectory with this sequence number (see `fmrl bag episodes`); default: the first
    /// missed serve.
    #[arg(long, conflicts_with = "counterexample")]
    pub episode: Option<u64>,
    /// The counterexample with this index among the recorded ones: the policy of its version
    /// (from the bag's policy weights) is played from the perturbed state.
    #[arg(long)]
    pub counterexample: Option<usize>,
    /// Picture to write: .png, .svg or .gif.
    #[arg(long)]
    pub out: PathBuf,
    /// Print one JSON object (the picture, its caption and its frames).
    #[arg(long)]
    pub json: bool,
}

impl BagCommand {
    /// Whether the command prints JSON.
    pub fn json(&self) -> bool {
        match self {
            BagCommand::Info(a) => a.json,
            BagCommand::Resimulate(a) => a.bag.json,
            BagCommand::Episodes(a) => a.bag.json,
            BagCommand::Render(a) => a.json,
        }
    }
}

/// A bag argument.
#[derive(Args)]
pub struct BagArgs {
    /// Bag directory (rosbag2) or a single .mcap file.
    pub bag: PathBuf,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `fmrl bag resimulate`.
#[derive(Args)]
pub struct ResimulateArgs {
    #[command(flatten)]
    bag: BagArgs,
    /// Judge outcomes in the game with this catch margin rather than the game the bag names
    /// (fmrl's recorder names the simulators' game in every file; a bag that names none is
    /// judged in the game itself, margin 0).
    #[arg(long, value_name = "M")]
    catch_margin: Option<f32>,
}

/// Arguments of `fmrl bag episodes`.
#[derive(Args)]
pub struct EpisodesArgs {
    #[command(flatten)]
    bag: BagArgs,
    /// Only the missed serves.
    #[arg(long)]
    missed: bool,
}

#[derive(Serialize)]
struct FileSummary {
    path: PathBuf,
    messages: u64,
    indexed: bool,
    problem: Option<String>,
}

#[derive(Serialize)]
struct TopicSummary {
    topic: String,
    type_name: String,
    messages: u64,
}

#[derive(Serialize)]
struct Episode {
    producer: String,
    sequence: u64,
    trajectory_id: u64,
    serve_seed: Option<u64>,
    policy_version: u64,
    ticks: usize,
    outcome: Outcome,
}

fn read(path: &std::path::Path) -> anyhow::Result<BagRead> {
    read_bag(path).with_context(|| format!("cannot read the bag {}", path.display()))
}

fn warn_damage(bag: &BagRead) {
    for f in &bag.files {
        if let Some(p) = &f.problem {
            tracing::warn!(file = %f.path.display(), messages = f.messages, "{p}");
        }
    }
}

/// The recorded trajectories (every topic of type TrajectoryBatch, and of type Trajectory in
/// bags recorded before serves were batched per step), decoded; undecodable ones are counted
/// and reported.
fn episodes(bag: &BagRead) -> (Vec<(Episode, fmrl_core::trajectory::Trajectory)>, u64) {
    let mut out = Vec::new();
    let mut bad = 0;
    for m in &bag.messages {
        let messages = match m.type_name.as_str() {
            "pong_msgs/msg/TrajectoryBatch" => {
                from_cdr::<pong_msgs::TrajectoryBatch>(&m.data).map(|b| b.trajectories)
            }
            "pong_msgs/msg/Trajectory" => {
                from_cdr::<pong_msgs::Trajectory>(&m.data).map(|t| vec![t])
            }
            _ => continue,
        };
        let messages = match messages {
            Ok(t) => t,
            Err(e) => {
                bad += 1;
                tracing::warn!(topic = %m.topic, "undecodable trajectories: {e}");
                continue;
            }
        };
        for msg in messages {
            match convert::trajectory(&msg) {
                Ok((trajectory, outcome)) => out.push((
                    Episode {
                        producer: msg.id.producer.clone(),
                        sequence: msg.id.sequence,
                        trajectory_id: msg.trajectory_id,
                        serve_seed: trajectory.serve_seed,
                        policy_version: msg.policy_version,
                        ticks: trajectory.actions.len(),
                        outcome,
                    },
                    trajectory,
                )),
                Err(e) => {
                    bad += 1;
                    tracing::warn!(topic = %m.topic, "undecodable trajectory: {e}");
                }
            }
        }
    }
    (out, bad)
}

/// Runs `fmrl bag ...`.
pub fn run(command: BagCommand, output: &Output) -> anyhow::Result<()> {
    match command {
        BagCommand::Info(args) => info(args),
        BagCommand::Episodes(args) => list_episodes(args),
        BagCommand::Resimulate(args) => resimulate(args, output),
        BagCommand::Render(args) => render(args),
    }
}

fn info(args: BagArgs) -> anyhow::Result<()> {
    let bag = read(&args.bag)?;
    warn_damage(&bag);
    let mut topics: BTreeMap<String, TopicSummary> = BTreeMap::new();
    for m in &bag.messages {
        topics
            .entry(m.topic.clone())
            .or_insert_with(|| TopicSummary {
                topic: m.topic.clone(),
                type_name: m.type_name.clone(),
                messages: 0,
            })
            .messages += 1;
    }
    let first = bag.messages.iter().map(|m| m.log_time).min();
    let last = bag.messages.iter().map(|m| m.log_time).max();
    let files: Vec<FileSummary> = bag
        .files
        .iter()
        .map(|f| FileSummary {
            path: f.path.clone(),
            messages: f.messages,
            indexed: f.indexed,
            problem: f.problem.clone(),
        })
        .collect();
    let duration_s = match (first, last) {
        (Some(a), Some(b)) => (b - a) as f64 / 1e9,
        _ => 0.0,
    };
    if args.json {
        return print_json(&serde_json::json!({
            "bag": args.bag,
            "messages": bag.messages.len(),
            "start_ns": first,
            "duration_s": duration_s,
            "files": files,
            "topics": topics.values().collect::<Vec<_>>(),
            "game": match bag.game() {
                Ok(game) => serde_json::json!(game),
                Err(e) => serde_json::json!({ "error": e.to_string() }),
            },
        }));
    }
    println!("bag {}: {} messages over {duration_s:.1} s", args.bag.display(), bag.messages.len());
    match bag.game() {
        Ok(Some(game)) => println!("  game: catch margin {}", game.catch_margin),
        Ok(None) => println!("  game: not named (bags before fmrl's recorder named it)"),
        Err(e) => println!("  game: {e}"),
    }
    for f in &files {
        let state = match &f.problem {
            None => "indexed".to_string(),
            Some(p) => p.clone(),
        };
        println!("  {} — {} messages, {state}", f.path.display(), f.messages);
    }
    for t in topics.values() {
        println!("  {:<40} {:<36} {:>8}", t.topic, t.type_name, t.messages);
    }
    Ok(())
}

fn list_episodes(args: EpisodesArgs) -> anyhow::Result<()> {
    let bag = read(&args.bag.bag)?;
    warn_damage(&bag);
    let (all, undecodable) = episodes(&bag);
    let shown: Vec<&Episode> = all
        .iter()
        .map(|(e, _)| e)
        .filter(|e| !args.missed || e.outcome == Outcome::Missed)
        .collect();
    if args.bag.json {
        return print_json(&serde_json::json!({ "episodes": shown, "undecodable": undecodable }));
    }
    println!(
        "{:<28} {:>8} {:>8} {:>8} {:>6}  outcome",
        "producer", "sequence", "serve", "policy", "ticks"
    );
    for e in &shown {
        println!(
            "{:<28} {:>8} {:>8} {:>8} {:>6}  {:?}",
            e.producer, e.sequence, e.trajectory_id, e.policy_version, e.ticks, e.outcome
        );
    }
    println!("{} episodes shown, {undecodable} undecodable", shown.len());
    Ok(())
}

/// The game a bag's outcomes are judged in: `--catch-margin`'s, else the one the bag names,
/// else the game itself; and where it comes from.
fn judging_game(bag: &BagRead, catch_margin: Option<f32>) -> anyhow::Result<(PongConfig, String)> {
    let named = bag.game().context("the bag's game record cannot be used")?;
    Ok(match (catch_margin, named) {
        (Some(m), _) => (
            PongConfig::default().with_catch_margin(m).context("--catch-margin")?,
            format!("catch margin {m} (--catch-margin)"),
        ),
        (None, Some(game)) => {
            let m = game.catch_margin;
            (game, format!("catch margin {m} (the bag's game record)"))
        }
        (None, None) => (
            PongConfig::default(),
            "the game itself (the bag names no game; --catch-margin M judges it in another)".into(),
        ),
    })
}

fn resimulate(args: ResimulateArgs, output: &Output) -> anyhow::Result<()> {
    let args_bag = &args.bag;
    let bag = read(&args_bag.bag)?;
    warn_damage(&bag);
    let (config, judged_in) = judging_game(&bag, args.catch_margin)?;
    let (all, undecodable) = episodes(&bag);
    let (mut identical, mut differing, mut unreplayable) = (0u64, Vec::new(), 0u64);
    let mut from_seed = 0u64;
    let bar = output.bar(all.len() as u64, "episodes re-simulated");
    for (episode, trajectory) in &all {
        bar.inc(1);
        match trajectory.resimulate(&config, episode.outcome) {
            Ok(r) if r.identical() => {
                identical += 1;
                from_seed += u64::from(r.from_seed.is_some());
            }
            Ok(r) => differing.push(serde_json::json!({
                "producer": episode.producer, "sequence": episode.sequence, "resimulation": r
            })),
            Err(e) => {
                unreplayable += 1;
                tracing::warn!(producer = %episode.producer, sequence = episode.sequence, "does not replay: {e}");
            }
        }
    }
    bar.finish_and_clear();
    let summary = serde_json::json!({
        "episodes": all.len(),
        "identical": identical,
        "checked_against_seed": from_seed,
        "differing": differing,
        "unreplayable": unreplayable,
        "undecodable": undecodable,
        "catch_margin": config.catch_margin,
    });
    if args_bag.json {
        print_json(&summary)?;
    } else {
        println!(
            "{} episodes judged in {judged_in}: {identical} re-simulate bit for bit ({from_seed} from their serve seed), {} differ, {unreplayable} do not replay, {undecodable} undecodable",
            all.len(),
            differing.len()
        );
    }
    if !differing.is_empty() || unreplayable > 0 {
        anyhow::bail!(
            "{} episodes do not re-simulate as recorded, judged in {judged_in}",
            differing.len() as u64 + unreplayable,
        );
    }
    Ok(())
}

fn render(args: RenderArgs) -> anyhow::Result<()> {
    let bag = read(&args.bag)?;
    warn_damage(&bag);
    let config = PongConfig::default();
    let (states, caption) = match args.counterexample {
        Some(k) => counterexample_serve(&bag, &config, k)?,
        None => {
            let (all, _) = episodes(&bag);
            let (episode, trajectory) = match args.episode {
                Some(seq) => all.iter().find(|(e, _)| e.sequence == seq).with_context(|| {
                    format!("no recorded trajectory has sequence {seq} (see `fmrl bag episodes`)")
                })?,
                None => all
                    .iter()
                    .find(|(e, _)| e.outcome == Outcome::Missed)
                    .context("the bag holds no missed serve: choose one with --episode")?,
            };
            let replay =
                trajectory.replay(&config).context("the recorded serve does not replay")?;
            let caption = format!(
                "{} #{}: serve {}, policy v{}, {:?}",
                episode.producer,
                episode.sequence,
                episode.trajectory_id,
                episode.policy_version,
                episode.outcome
            );
            (replay.states, caption)
        }
    };
    crate::render::render(&config, &states, &caption, &args.out)?;
    if args.json {
        return print_json(
            &serde_json::json!({ "out": args.out, "caption": caption, "frames": states.len() }),
        );
    }
    println!("{}", args.out.display());
    Ok(())
}

/// The serve the policy plays from the `k`-th recorded counterexample's perturbed state.
fn counterexample_serve(
    bag: &BagRead,
    config: &PongConfig,
    k: usize,
) -> anyhow::Result<(Vec<fmrl_core::pong::PongState>, String)> {
    let cxs: Vec<pong_msgs::Counterexample> = bag
        .messages
        .iter()
        .filter(|m| m.type_name == "pong_msgs/msg/Counterexample")
        .filter_map(|m| from_cdr(&m.data).ok())
        .collect();
    let cx = cxs.get(k).with_context(|| {
        format!("the bag holds {} counterexamples; --counterexample {k} is not one", cxs.len())
    })?;
    let policy = bag
        .messages
        .iter()
        .filter(|m| m.type_name == "pong_msgs/msg/PolicyWeights")
        .filter_map(|m| from_cdr::<pong_msgs::PolicyWeights>(&m.data).ok())
        .find(|w| w.version == cx.policy_version)
        .with_context(|| {
            format!("the bag holds no policy weights of version {}", cx.policy_version)
        })?;
    let policy = convert::policy(&policy).context("the recorded weights are not a policy")?;
    let info = fmrl_node::learning::counterexample(cx, config)
        .context("the recorded counterexample is not valid")?;
    let mut scratch = fmrl_core::policy::ForwardScratch::default();
    let t = fmrl_core::verify::repair::counterexample_failure(
        config,
        &policy,
        &info.state,
        cx.query_index,
        &mut scratch,
    );
    let replay = t.replay(config).context("the counterexample's serve does not replay")?;
    let caption = format!(
        "counterexample {k} ({:?}) near query {}, policy v{}",
        info.class, cx.query_index, cx.policy_version
    );
    Ok((replay.states, caption))
}
