//! `fmrl`: the command line of fmrl. Every subcommand is a thin shell around `fmrl-core`;
//! commands that report take `--json` and then print exactly one JSON object on stdout.

mod certmap;
mod commands;
mod logging;
mod machine;
mod plot;
mod render;

use std::process::ExitCode;

use clap::{error::ErrorKind, Parser, Subcommand};

/// Formal-methods-guided reinforcement learning on Pong.
#[derive(Parser)]
#[command(name = "fmrl", version, about, long_about = None)]
struct Cli {
    /// Log filter (error, warn, info, debug, trace, or a tracing directive); it wins over
    /// RUST_LOG, which wins over info.
    #[arg(long, global = true, value_name = "FILTER")]
    log_level: Option<String>,
    /// Hide progress bars.
    #[arg(long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Play a policy or a reference controller on held-out serves and count misses.
    Eval(commands::eval::EvalArgs),
    /// Train a policy.
    #[command(subcommand)]
    Train(commands::train::TrainCommand),
    /// Diagnose a failed serve (Algorithm 2): the actions that avoid the miss, as expert labels.
    Diagnose(commands::diagnose::DiagnoseArgs),
    /// Verify pointwise robustness of a policy on the pairs of D (the paper's section 4).
    Verify(commands::verify::VerifyArgs),
    /// Algorithm 3: verify, diagnose genuine counterexamples, retrain, repeat.
    Repair(commands::verify::RepairArgs),
    /// Export the policy (ONNX) or its verification queries (VNN-LIB) for other tools.
    #[command(subcommand)]
    Export(commands::export::ExportCommand),
    /// The policy's logits for observations read from a JSON file.
    Forward(commands::export::ForwardArgs),
    /// The pong_msgs message types (fields and constants).
    Interfaces(commands::interfaces::InterfacesArgs),
    /// Run an experiment and write its results (docs/RESULTS.md and plots by default).
    #[command(subcommand)]
    Experiment(commands::experiment::ExperimentCommand),
    /// Draw charts from experiment results.
    #[command(subcommand)]
    Plot(commands::plot::PlotCommand),
    /// The whole pipeline as separate node processes over DDS, restarting nodes that die.
    Launch(commands::launch::LaunchArgs),
    /// Inspect recorded bags: summary, episodes, bit-for-bit re-simulation.
    #[command(subcommand)]
    Bag(commands::bag::BagCommand),
    /// Measure every hot path beside its reference and write BENCHMARKS.md.
    Bench(commands::bench::BenchArgs),
    /// Prove that a controller returns every serve: a certificate over the whole serve space
    /// (`fmrl certify check CERT` re-checks one independently).
    Certify(commands::certify::CertifyArgs),
    /// A live dashboard of a running pipeline or a replayed bag: phase, labels, misses,
    /// certification and its map, nodes and topic rates, and /rosout's warnings.
    Watch(commands::watch::WatchArgs),
    /// DDS Security: an SROS2 keystore, and enclaves with each node's least-privilege
    /// permissions.
    #[command(subcommand)]
    Security(commands::security::SecurityCommand),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return usage_error(e),
    };
    let quiet = cli.quiet || commands::wants_json(&cli.command);
    let output = match logging::Output::init(cli.log_level.as_deref(), quiet) {
        Ok(output) => output,
        Err(e) => {
            eprintln!("fmrl: error: {e:#}");
            return ExitCode::from(2);
        }
    };
    match commands::run(cli.command, &output) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fmrl: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Help and version go to stdout as usual; a real usage error becomes one line on stderr.
fn usage_error(e: clap::Error) -> ExitCode {
    match e.kind() {
        ErrorKind::DisplayHelp
        | ErrorKind::DisplayVersion
        | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            let _ = e.print();
            if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            }
        }
        _ => {
            // clap's message is the text before its usage block; keep it on one line.
            let text = e.render().to_string();
            let message: Vec<&str> = text
                .lines()
                .take_while(|l| !l.starts_with("Usage:") && !l.starts_with("For more information"))
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect();
            let message = message.join(" ");
            let message = message.trim_start_matches("error: ");
            eprintln!("fmrl: error: {message} (see 'fmrl --help')");
            ExitCode::from(2)
        }
    }
}
