//! `fmrl launch`: the whole pipeline as separate node processes, without ROS. Every node reads
//! the ROS 2 parameters file; logs go to `<out>/logs/`; a node that dies is restarted (up to
//! `--max-restarts` times); the run ends when the learner finishes, and the launcher then
//! stops the other nodes (SIGTERM; the recorder last, which then indexes the bag), evaluates the
//! final policy on the held-out serves and prints a summary. SIGINT or SIGTERM to the launcher
//! stops every node cleanly. Unless `--no-record`, a recorder writes every pipeline topic to
//! `<out>/bag` (a rosbag2 directory of MCAP files). `--dry-run` prints the plan instead of
//! running it, and `--emit-launch-file` writes it as a `ros2 launch` file ([`launch_file`]).

pub(crate) mod cpu;
mod launch_file;
mod plan;

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::Args;
use fmrl_core::eval::held_out;
use fmrl_core::pipeline::metrics::{Metric, MetricRecord};
use fmrl_core::pong::PongConfig;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use tokio::process::{Child, Command};

use fmrl_node::node::unix_seconds;
pub use plan::NODE_BINARIES;
use plan::{parse_override, plan, select, Layout, ProcessSpec, PIPELINE_NODES};

use super::{load_policy, positive_usize, print_json};

/// Arguments of `fmrl launch`.
#[derive(Args)]
pub struct LaunchArgs {
    /// ROS 2 parameters file every node reads.
    #[arg(long, alias = "config", default_value = "launch_scripts/fmrl_params.yaml")]
    params_file: PathBuf,
    /// Namespace of the pipeline.
    #[arg(long, default_value = "/fmrl")]
    namespace: String,
    /// Simulator/actor pairs (namespaces pair_0, pair_1, ...).
    #[arg(long, default_value_t = 1, value_parser = positive_usize)]
    pairs: usize,
    /// Diagnosers sharing the failures.
    #[arg(long, default_value_t = 2, value_parser = positive_usize)]
    diagnosers: usize,
    /// Verifiers sharing the queries.
    #[arg(long, default_value_t = 2, value_parser = positive_usize)]
    verifiers: usize,
    /// Parameter override for every node of a kind, after the file: NODE:NAME=VALUE
    /// (e.g. learner:reinforce_steps=1000000). May be repeated.
    #[arg(long = "set", value_name = "NODE:NAME=VALUE")]
    overrides: Vec<String>,
    /// Record nothing (by default the recorder writes every pipeline topic to <out>/bag).
    #[arg(long)]
    no_record: bool,
    /// Where results, logs and the bag go (default bags/run-<UTC time>).
    #[arg(long, alias = "bag-dir")]
    out: Option<PathBuf>,
    /// DDS domain (default: ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    domain_id: Option<u16>,
    /// Restarts per node before the launch gives up.
    #[arg(long, default_value_t = 3)]
    max_restarts: u32,
    /// Stop everything if the learner has not finished after this many seconds.
    #[arg(long, value_parser = super::seconds, allow_negative_numbers = true)]
    time_limit_s: Option<f64>,
    /// Held-out serves for the final evaluation.
    #[arg(long, default_value_t = 10_000, value_parser = super::positive_u64)]
    held_out_serves: u64,
    /// Run only these node kinds on this host (comma-separated: learner, pong_sim,
    /// policy_actor, diagnoser, verifier, recorder), for a pipeline spread over several
    /// machines on one DDS domain. Without the learner, the launch runs until SIGINT, SIGTERM or
    /// --time-limit-s, which end it normally.
    #[arg(long, value_delimiter = ',', value_name = "KINDS")]
    only: Vec<String>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Write the plan as a `ros2 launch` file (`-` for stdout) and exit without running it; the
    /// results directory then defaults to bags/ros2-launch.
    #[arg(long, value_name = "FILE")]
    emit_launch_file: Option<PathBuf>,
    /// Print the plan (every process with its arguments) and exit without running it.
    #[arg(long)]
    dry_run: bool,
    /// Run every node secured with DDS Security, each in its own enclave (its fully qualified
    /// name) of this SROS2 keystore, under ROS_SECURITY_STRATEGY=Enforce. A missing keystore
    /// is created (for this launch's domain); missing enclaves are added, and every enclave's
    /// permissions are rewritten from the topic table. For several hosts, create the keystore
    /// once and copy it to each. With --emit-launch-file, the keystore is made ready the same
    /// way and the launch file runs every node secured with it.
    #[arg(long, value_name = "DIR")]
    keystore: Option<PathBuf>,
}

struct Running {
    spec: ProcessSpec,
    child: Child,
    restarts: u32,
    /// CPU seconds of earlier incarnations (restarts), and of the current one when last seen.
    cpu_before: f64,
    cpu_now: f64,
}

impl Running {
    fn sample_cpu(&mut self) {
        if let Some(s) = self.child.id().and_then(cpu::process_cpu_seconds) {
            self.cpu_now = s;
        }
    }
}

/// Where the pipeline's node binaries are: beside this executable (cargo puts every workspace
/// binary in one directory).
pub(crate) fn node_dir() -> anyhow::Result<PathBuf> {
    binaries_dir(PIPELINE_NODES)
}

/// The directory of this executable, which must hold `binaries` too.
pub(crate) fn binaries_dir(binaries: &[&str]) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot locate the fmrl executable")?;
    let dir = exe.parent().context("the fmrl executable has no directory")?.to_path_buf();
    let missing: Vec<&str> = binaries.iter().copied().filter(|b| !dir.join(b).exists()).collect();
    if !missing.is_empty() {
        anyhow::bail!(
            "node binaries {missing:?} are missing beside {}: build them with `cargo build --release --workspace --bins`",
            exe.display()
        );
    }
    Ok(dir)
}

/// Starts `spec`'s process; `incarnation` is how many times it was restarted before (its
/// messages then carry a producer name of their own, see fmrl_node::node::producer_name).
fn spawn(
    spec: &ProcessSpec,
    bin_dir: &Path,
    logs: &Path,
    domain: u16,
    keystore: Option<&Path>,
    incarnation: u32,
) -> anyhow::Result<Child> {
    let open = |ext: &str| -> anyhow::Result<std::fs::File> {
        let path = logs.join(format!("{}.{ext}", spec.log_name()));
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))
    };
    let mut command = Command::new(bin_dir.join(spec.binary));
    command
        .args(&spec.args)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env(fmrl_node::node::INCARNATION_ENV, incarnation.to_string());
    if let Some(keystore) = keystore {
        use fmrl_node::security::enclave as sec;
        command.envs(sec::enforcing(keystore)).env_remove(sec::ENCLAVE_OVERRIDE);
    }
    command
        .stdin(Stdio::null())
        .stdout(open("out")?)
        .stderr(open("log")?)
        .kill_on_drop(true)
        .spawn()
        .with_context(|| format!("cannot start {}", spec.node))
}

fn terminate(child: &Child) {
    if let Some(pid) = child.id().and_then(|p| i32::try_from(p).ok()) {
        let _ = kill(Pid::from_raw(pid), Signal::SIGTERM);
    }
}

/// `--emit-launch-file` and `--dry-run`: the plan, as a launch file or as JSON. A launch file
/// with `--keystore` runs secured: the keystore is made ready for its nodes first, as `fmrl
/// launch --keystore` does.
fn emit(args: &LaunchArgs, specs: &[ProcessSpec], domain: u16) -> anyhow::Result<()> {
    if let Some(file) = &args.emit_launch_file {
        if let Some(dir) = &args.keystore {
            prepare_keystore(dir, specs, domain)?;
        }
        let text = launch_file::render(specs, args.max_restarts, args.keystore.as_deref());
        if file.as_os_str() == "-" {
            print!("{text}");
            return Ok(());
        }
        std::fs::write(file, text).with_context(|| format!("cannot write '{}'", file.display()))?;
        if !args.json {
            println!("wrote {}", file.display());
            return Ok(());
        }
    }
    let processes: Vec<serde_json::Value> = specs
        .iter()
        .map(|s| serde_json::json!({ "node": s.node, "binary": s.binary, "args": s.args }))
        .collect();
    let plan = serde_json::json!({
        "processes": processes,
        "max_restarts": args.max_restarts,
        "launch_file": args.emit_launch_file,
        "keystore": args.keystore,
    });
    if args.json || args.dry_run {
        return print_json(&plan);
    }
    Ok(())
}

/// Runs the launch.
pub fn run(args: LaunchArgs, output: &crate::logging::Output) -> anyhow::Result<()> {
    let overrides =
        args.overrides.iter().map(|o| parse_override(o)).collect::<Result<Vec<_>, _>>()?;
    if !args.params_file.is_file() {
        anyhow::bail!(
            "parameters file '{}' does not exist (the default is launch_scripts/fmrl_params.yaml, relative to the repository)",
            args.params_file.display()
        );
    }
    let domain = super::ros_domain(args.domain_id)?;
    let planning_only = args.emit_launch_file.is_some() || args.dry_run;
    let out = args.out.clone().unwrap_or_else(|| match planning_only {
        true => PathBuf::from("bags/ros2-launch"),
        false => PathBuf::from(format!("bags/run-{}", crate::machine::utc_stamp())),
    });
    let logs = out.join("logs");
    let layout = Layout {
        namespace: args.namespace.clone(),
        pairs: args.pairs,
        diagnosers: args.diagnosers,
        verifiers: args.verifiers,
        bag: (!args.no_record).then(|| out.join("bag")),
    };
    let learner_out = out.join("learner");
    let specs = select(plan(&layout, &args.params_file, &learner_out, &overrides)?, &args.only)?;
    if planning_only {
        return emit(&args, &specs, domain);
    }
    std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
    let keystore = match &args.keystore {
        Some(dir) => Some(prepare_keystore(dir, &specs, domain)?),
        None => None,
    };
    let has_learner = specs.iter().any(|s| s.binary == "learner");
    let nodes: Vec<String> = specs.iter().map(|s| s.node.clone()).collect();
    let bin_dir = node_dir()?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the runtime")?;
    let started = Instant::now();
    let metrics = learner_out.join(fmrl_core::pipeline::metrics::METRICS_FILE);
    let progress = Progress::new(output, has_learner.then_some(metrics.as_path()));
    let (learner_summary, phases, restarts) = runtime.block_on(supervise(
        &args,
        specs,
        &bin_dir,
        &logs,
        domain,
        keystore.as_deref(),
        &progress,
    ))?;
    progress.bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    if !has_learner {
        let summary = serde_json::json!({
            "out": out,
            "domain_id": domain,
            "wall_seconds": wall,
            "nodes": nodes,
            "restarts": restarts,
        });
        if args.json {
            print_json(&summary)?;
        } else {
            println!("{} nodes ran for {wall:.0} s; logs in {}", nodes.len(), logs.display());
        }
        return Ok(());
    }
    let final_policy = learner_out.join("final.fmrlpol");
    let policy = load_policy(&final_policy)?;
    let held = held_out(&PongConfig::default(), &policy, args.held_out_serves)?;
    let dagger_path = learner_out.join("dagger.fmrlpol");
    let dagger_held = match dagger_path.is_file() {
        true => Some(held_out(
            &PongConfig::default(),
            &load_policy(&dagger_path)?,
            args.held_out_serves,
        )?),
        false => None,
    };
    let map = certificate_map(&learner_out)?;
    let curve = crate::commands::plot::run_curve(
        &metrics,
        &learner_out.join(crate::commands::plot::RUN_CURVE),
    )?;
    let summary = serde_json::json!({
        "out": out,
        "bag": (!args.no_record).then(|| out.join("bag")),
        "certificate_map": map,
        "metrics": metrics,
        "learning_curve": curve,
        "domain_id": domain,
        "keystore": keystore,
        "wall_seconds": wall,
        "learner": learner_summary,
        "phases": phases,
        "restarts": restarts,
        "held_out": { "serves": held.serves, "misses": held.misses, "miss_rate": held.miss_rate },
        "dagger_held_out": dagger_held.as_ref().map(|h| serde_json::json!({
            "serves": h.serves, "misses": h.misses, "miss_rate": h.miss_rate
        })),
        // The certificate of the final policy, as the learner's checker found it.
        "certified_fraction": learner_summary.get("certified_fraction"),
        "failing": learner_summary.get("failing"),
        "open_fraction": learner_summary.get("open_fraction"),
        "checker": learner_summary.get("checker"),
    });
    if args.json {
        print_json(&summary)?;
    } else {
        println!("pipeline finished in {wall:.0} s; results in {}", out.display());
        println!("learner: {learner_summary}");
        for p in &phases {
            println!(
                "phase {}: {:.1} s wall, {:.1} s CPU ({})",
                p.phase,
                p.wall_seconds,
                p.cpu_seconds,
                p.cpu_by_node
                    .iter()
                    .map(|(k, v)| format!("{k} {v:.1}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        println!(
            "final policy {}: {} misses on {} held-out serves ({:.4}%)",
            final_policy.display(),
            held.misses,
            held.serves,
            100.0 * held.miss_rate
        );
        if let Some(h) = &dagger_held {
            println!(
                "DAgger's policy {}: {} misses on {} held-out serves",
                dagger_path.display(),
                h.misses,
                h.serves
            );
        }
    }
    Ok(())
}

/// The keystore `dir` made ready for `specs`: created if missing (for `domain`); where it
/// holds the CA's keys, an enclave per node (identities kept if present) with its permissions
/// written from the topic table; and every node's enclave checked as the node will check it
/// (a host given only its enclaves uses them as they are). Returns its absolute path.
fn prepare_keystore(dir: &Path, specs: &[ProcessSpec], domain: u16) -> anyhow::Result<PathBuf> {
    use fmrl_node::security::{documents::Domains, enclave, keystore::Keystore};
    let ks = Keystore::at(dir);
    if !ks.exists() {
        ks.create(Domains::One(domain))
            .with_context(|| format!("cannot create the keystore {}", dir.display()))?;
        tracing::info!(keystore = %dir.display(), "keystore created");
    }
    for spec in specs {
        if ks.can_sign() {
            ks.create_enclave(&spec.node, Some(spec.binary), Domains::One(domain))
                .with_context(|| format!("cannot prepare enclave {}", spec.node))?;
        }
        enclave::check(&ks.enclave_dir(&spec.node))
            .with_context(|| format!("enclave {} is not usable", spec.node))?;
    }
    std::path::absolute(dir).with_context(|| format!("cannot resolve {}", dir.display()))
}

/// Restarts per node, by node name.
type Restarts = std::collections::BTreeMap<String, u32>;

/// Starts every process, restarts those that die, and returns the learner's JSON summary (null
/// on a host without the learner), the CPU each phase took and the restarts.
async fn supervise(
    args: &LaunchArgs,
    specs: Vec<ProcessSpec>,
    bin_dir: &Path,
    logs: &Path,
    domain: u16,
    keystore: Option<&Path>,
    progress: &Progress,
) -> anyhow::Result<(serde_json::Value, Vec<cpu::PhaseCpu>, Restarts)> {
    let has_learner = specs.iter().any(|s| s.binary == "learner");
    // Signal handlers first, for the whole run: a signal never finds the launcher unprepared
    // (which would orphan the nodes) or between two watchers.
    use tokio::signal::unix::{signal, SignalKind};
    let mut interrupt = signal(SignalKind::interrupt()).context("cannot watch SIGINT")?;
    let mut term = signal(SignalKind::terminate()).context("cannot watch SIGTERM")?;
    let mut running = Vec::new();
    for spec in specs {
        let child = spawn(&spec, bin_dir, logs, domain, keystore, 0)?;
        tracing::info!(node = %spec.node, pid = child.id(), "started");
        running.push(Running { spec, child, restarts: 0, cpu_before: 0.0, cpu_now: 0.0 });
    }
    tracing::info!(nodes = running.len(), domain, logs = %logs.display(), "pipeline running");
    let deadline = args.time_limit_s.map(|s| Instant::now() + Duration::from_secs_f64(s));

    let mut tick = tokio::time::interval(Duration::from_millis(200));
    let mut timeline = cpu::CpuTimeline::default();
    let outcome: anyhow::Result<()> = loop {
        // Without the learner nothing else ends this host's share: a signal or the time limit
        // is the normal end.
        let signalled = tokio::select! {
            _ = interrupt.recv() => Some("interrupted (SIGINT)"),
            _ = term.recv() => Some("terminated (SIGTERM)"),
            _ = tick.tick() => None,
        };
        match signalled {
            Some(_) if !has_learner => break Ok(()),
            Some(why) => break Err(anyhow::anyhow!("{why}: nodes stopped")),
            None => {}
        }
        if !has_learner && deadline.is_some_and(|d| Instant::now() > d) {
            break Ok(());
        }
        if deadline.is_some_and(|d| Instant::now() > d) {
            break Err(anyhow::anyhow!(
                "the learner did not finish within --time-limit-s; logs in {}",
                logs.display()
            ));
        }
        let mut cumulative = std::collections::BTreeMap::new();
        for r in running.iter_mut() {
            r.sample_cpu();
            *cumulative.entry(r.spec.binary.to_string()).or_insert(0.0) += r.cpu_before + r.cpu_now;
        }
        timeline.record(unix_seconds(), cumulative);
        let mut failed = None;
        let mut learner_done = false;
        for r in running.iter_mut() {
            let Some(status) = r.child.try_wait().context("cannot poll a node")? else { continue };
            let learner = r.spec.binary == "learner";
            if status.success() {
                if learner {
                    learner_done = true;
                } else {
                    tracing::info!(node = %r.spec.node, "exited");
                }
                continue;
            }
            if r.restarts >= args.max_restarts {
                failed = Some(format!(
                    "{} failed {} times (last: {status}); see {}",
                    r.spec.node,
                    r.restarts + 1,
                    logs.join(format!("{}.log", r.spec.log_name())).display()
                ));
                break;
            }
            r.restarts += 1;
            r.cpu_before += std::mem::take(&mut r.cpu_now);
            tracing::warn!(node = %r.spec.node, %status, restart = r.restarts, "node died: restarting it");
            r.child = spawn(&r.spec, bin_dir, logs, domain, keystore, r.restarts)?;
        }
        if let Some(f) = failed {
            break Err(anyhow::anyhow!(f));
        }
        if learner_done {
            break Ok(());
        }
        let restarts: u32 = running.iter().map(|r| r.restarts).sum();
        progress.update(running.len(), restarts);
    };
    let ended = unix_seconds();
    // Stop everything that still runs: SIGTERM, then SIGKILL after a grace period. The
    // recorder goes last, so it records the others' final messages and then indexes the bag.
    for r in running.iter().filter(|r| r.spec.binary != "recorder") {
        terminate(&r.child);
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    for r in running.iter().filter(|r| r.spec.binary == "recorder") {
        terminate(&r.child);
    }
    let grace = Instant::now() + Duration::from_secs(5);
    for r in running.iter_mut() {
        let left = grace.saturating_duration_since(Instant::now());
        if tokio::time::timeout(left, r.child.wait()).await.is_err() {
            tracing::warn!(node = %r.spec.node, "did not stop on SIGTERM: killing it");
            let _ = r.child.kill().await;
        }
    }
    outcome?;
    let restarts: Restarts = running.iter().map(|r| (r.spec.node.clone(), r.restarts)).collect();
    if !has_learner {
        return Ok((serde_json::Value::Null, timeline.by_phase(&[], ended), restarts));
    }
    let learner = running.iter().find(|r| r.spec.binary == "learner").context("no learner")?;
    let path = logs.join(format!("{}.out", learner.spec.log_name()));
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let last = text
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .with_context(|| format!("the learner printed no summary; see {}", path.display()))?;
    let summary: serde_json::Value = serde_json::from_str(last)
        .with_context(|| format!("the learner's summary in {} is not JSON", path.display()))?;
    let starts: Vec<(String, f64)> = summary["phase_starts"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|p| Some((p["phase"].as_str()?.to_string(), p["unix_s"].as_f64()?)))
                .collect()
        })
        .unwrap_or_default();
    Ok((summary, timeline.by_phase(&starts, ended), restarts))
}

/// Draws the map of the learner's certificate (`certificate-map.png` and `.svg` beside it), if
/// the learner wrote one; the files drawn.
/// The launch's progress line: the nodes, their restarts and the learner's latest metric
/// record (read from the run's `metrics.jsonl` as it grows).
struct Progress {
    bar: indicatif::ProgressBar,
    metrics: Option<PathBuf>,
    latest: std::cell::RefCell<(u64, String)>,
}

impl Progress {
    fn new(output: &crate::logging::Output, metrics: Option<&Path>) -> Progress {
        let bar = output.spinner();
        bar.enable_steady_tick(Duration::from_millis(250));
        Progress {
            bar,
            metrics: metrics.map(Path::to_path_buf),
            latest: std::cell::RefCell::new((0, "the learner has no metric yet".into())),
        }
    }

    /// Shows the nodes, the restarts and what the metrics file gained since the last call.
    fn update(&self, nodes: usize, restarts: u32) {
        let mut latest = self.latest.borrow_mut();
        let (read, describe) = &mut *latest;
        if let Some(new) = self.metrics.as_deref().and_then(|p| appended(p, *read)) {
            // Whole lines only: the learner may be writing the last one.
            let whole = new.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
            if let Some(record) = new[..whole]
                .split(|&b| b == b'\n')
                .rev()
                .find_map(|line| serde_json::from_slice::<MetricRecord>(line).ok())
            {
                *describe = describe_metric(&record);
            }
            *read += whole as u64;
        }
        self.bar.set_message(format!("{nodes} nodes, {restarts} restarts; {describe}"));
    }
}

/// What `path` holds past its first `offset` bytes (none if it cannot be read).
fn appended(path: &Path, offset: u64) -> Option<Vec<u8>> {
    use std::io::{Read, Seek, SeekFrom};
    let mut file = std::fs::File::open(path).ok()?;
    file.seek(SeekFrom::Start(offset)).ok()?;
    let mut new = Vec::new();
    file.read_to_end(&mut new).ok()?;
    Some(new)
}

/// One line about a metric record, for the progress line.
fn describe_metric(record: &MetricRecord) -> String {
    match &record.metric {
        Metric::ReinforceUpdate(u) => format!(
            "REINFORCE update {}: {} ticks, {:.1}% of the batch missed",
            u.update,
            u.env_steps,
            100.0 * u.batch_miss_rate
        ),
        Metric::DaggerIteration(i) => format!(
            "DAgger iteration {}: {} of {} serves missed, |D| {}",
            record.index, i.failures, i.serves, i.labels_total
        ),
        Metric::VerificationRound(r) => format!(
            "verification round {}: {} queries, {} genuine counterexamples",
            record.index, r.queries, r.summary.genuine
        ),
        Metric::Certification(c) => format!(
            "certification {}: {:.4}% certified, {} failing boxes",
            record.index,
            100.0 * c.fractions.certified,
            c.counts.failing
        ),
    }
}

fn certificate_map(learner_out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let path = learner_out.join("certificate.jsonl");
    if !path.is_file() {
        return Ok(Vec::new());
    }
    let file =
        std::fs::File::open(&path).with_context(|| format!("cannot open {}", path.display()))?;
    let cert = fmrl_core::certify::cert::Certificate::read(std::io::BufReader::new(file))
        .with_context(|| format!("cannot read the certificate {}", path.display()))?;
    crate::certmap::write(&cert, &learner_out.join("certificate-map"))
}
