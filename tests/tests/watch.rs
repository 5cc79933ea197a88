//! `fmrl watch` as its users see it. Under tmux (a real terminal), against a small running
//! pipeline (a simulator/actor pair, the learner and the recorder; no diagnoser, so the
//! learner warns on `/rosout` that answers are missing), the screen shows the learner's phase,
//! the nodes alive with their traffic, the topics and the warning, and `q` quits with status 0.
//! The launch, in a terminal of its own, shows its progress line, and Ctrl-C ends it.
//! `--json --duration` gives the same view as data: the id-only readers count topics they do
//! not decode whole. Then the player replays the recorded bag and the watch shows its topics
//! and, for the recorded producers, that no such node is running.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use fmrl_e2e::{binary, private_domain};

/// tmux on a socket of this test's own, so no user's tmux server is touched.
struct Tmux {
    socket: String,
}

impl Tmux {
    fn run(&self, args: &[&str]) -> Output {
        Command::new("tmux").args(["-L", &self.socket]).args(args).output().unwrap_or_else(|e| {
            panic!("tmux cannot run ({e}): scripts/setup-debian.sh installs the pinned tmux")
        })
    }

    fn screen(&self, session: &str) -> String {
        String::from_utf8_lossy(&self.run(&["capture-pane", "-p", "-t", session]).stdout).into()
    }

    /// Runs `command` in a new terminal (180 x 50) named `session`.
    fn start(&self, session: &str, command: &str) {
        let args = ["new-session", "-d", "-s", session, "-x", "180", "-y", "50", command];
        let started = self.run(&args);
        assert!(started.status.success(), "{}", String::from_utf8_lossy(&started.stderr));
    }

    /// The screen of `session` once every one of `wanted` is on it, or a panic with it.
    fn wait_for(&self, session: &str, wanted: &[&str], limit: Duration) -> String {
        let deadline = Instant::now() + limit;
        loop {
            let screen = self.screen(session);
            if wanted.iter().all(|w| screen.contains(w)) {
                return screen;
            }
            assert!(
                Instant::now() < deadline,
                "the screen never showed all of {wanted:?}:\n{screen}"
            );
            std::thread::sleep(Duration::from_millis(500));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.run(&["kill-server"]);
    }
}

fn fmrl() -> Command {
    Command::new(binary("fmrl"))
}

/// `fmrl watch --json` for `seconds` on `domain`: its snapshot.
fn snapshot(domain: &str, seconds: u32) -> serde_json::Value {
    let out = fmrl()
        .args(["--quiet", "--log-level", "error", "watch", "--json", "--duration"])
        .arg(seconds.to_string())
        .args(["--domain-id", domain])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn messages(snapshot: &serde_json::Value, topic: &str) -> u64 {
    snapshot["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["name"] == topic)
        .and_then(|t| t["messages"].as_u64())
        .unwrap_or(0)
}

fn node<'a>(snapshot: &'a serde_json::Value, name: &str) -> Option<&'a serde_json::Value> {
    snapshot["nodes"].as_array().unwrap().iter().find(|n| n["name"] == name)
}

#[test]
fn the_dashboard_shows_a_running_pipeline_and_a_replayed_bag() {
    let version = Command::new("tmux").arg("-V").output();
    assert!(
        version.as_ref().is_ok_and(|o| o.status.success()),
        "tmux is missing: scripts/setup-debian.sh installs the pinned version"
    );
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let domain = private_domain(0).to_string();
    let tmux = Tmux { socket: format!("fmrl-watch-test-{}", std::process::id()) };
    let fmrl = binary("fmrl").display().to_string();
    let repo = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let launch = format!(
        "cd {repo} && {fmrl} --log-level warn launch --only pong_sim,policy_actor,learner,recorder \
         --domain-id {domain} --time-limit-s 300 --out {} \
         --set learner:reinforce_steps=100000 --set learner:answer_timeout_s=1; \
         echo LAUNCH-EXIT=$?; sleep 600",
        run.display(),
    );
    tmux.start("launch", &launch);
    let watch = format!(
        "{fmrl} watch --domain-id {domain} --refresh-ms 300; echo WATCH-EXIT=$?; sleep 600"
    );
    tmux.start("watch", &watch);
    let screen = tmux.wait_for(
        "watch",
        &[
            "phase       dagger",
            "/fmrl/learner",
            "/fmrl/pair_0/pong_sim",
            "/fmrl/trajectories",
            "WARN [fmrl.learner] answers missing",
        ],
        Duration::from_secs(180),
    );
    for line in screen.lines().filter(|l| l.contains("/fmrl/learner ")) {
        assert!(line.contains("alive"), "the learner is alive: {line}");
    }
    // The same view as data.
    let live = snapshot(&domain, 6);
    assert_eq!(live["status"]["phase"], "dagger", "{live}");
    assert!(messages(&live, "/fmrl/trajectories") > 0, "{live}");
    assert!(messages(&live, "/fmrl/pair_0/states") > 0, "an id-only reader counts: {live}");
    assert!(live["serves"].as_u64().unwrap() >= live["misses"].as_u64().unwrap());
    for name in ["/fmrl/learner", "/fmrl/pair_0/pong_sim", "/fmrl/pair_0/policy_actor"] {
        assert_eq!(
            node(&live, name).map(|n| &n["alive"]),
            Some(&serde_json::json!(true)),
            "{live}"
        );
    }
    assert!(!live["warnings"].as_array().unwrap().is_empty(), "{live}");
    assert!(tmux.run(&["send-keys", "-t", "watch", "q"]).status.success());
    tmux.wait_for("watch", &["WATCH-EXIT=0"], Duration::from_secs(20));
    // The launch's own terminal: its progress line, then Ctrl-C stops the pipeline.
    tmux.wait_for("launch", &["4 nodes, 0 restarts; DAgger iteration"], Duration::from_secs(30));
    assert!(tmux.run(&["send-keys", "-t", "launch", "C-c"]).status.success());
    tmux.wait_for("launch", &["LAUNCH-EXIT=1"], Duration::from_secs(30));

    // The recorded bag, replayed by the player to a watch on another domain.
    let bag = run.join("bag");
    assert!(Path::new(&bag).is_dir(), "the recorder wrote no bag");
    let replay_domain = private_domain(1).to_string();
    let watch = std::thread::spawn({
        let d = replay_domain.clone();
        move || snapshot(&d, 12)
    });
    let played = Command::new(binary("player"))
        .arg(&bag)
        .args(["--rate", "20", "--ros-args", "-p", "wait_for_subscribers_s:=10.0"])
        .env("ROS_DOMAIN_ID", &replay_domain)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(tmp.path().join("player.log")).unwrap())
        .status()
        .unwrap();
    assert!(played.success(), "the player plays the bag");
    let replayed = watch.join().unwrap();
    assert!(messages(&replayed, "/fmrl/trajectories") > 0, "{replayed}");
    assert!(replayed["status"]["phase"].is_string(), "the recorded status: {replayed}");
    let sim = node(&replayed, "/fmrl/pair_0/pong_sim").expect("the recorded producer");
    assert_eq!(sim["alive"], false, "no such node runs: the player publishes its messages");
}

/// The certification block and its map: the learner and a verifier certify a random policy
/// (which misses serves, so some boxes fail) while the watch draws the results as they come.
#[test]
fn the_dashboard_shows_a_certification_and_its_map() {
    let tmp = tempfile::tempdir().unwrap();
    let pong = fmrl_core::pong::PongConfig::default();
    let policy = fmrl_core::policy::Policy::new_random(&pong, &[16, 16], 7).unwrap();
    let path = tmp.path().join("given.fmrlpol");
    policy.save(&path).unwrap();
    let domain = private_domain(1).to_string();
    let tmux = Tmux { socket: format!("fmrl-watch-cert-{}", std::process::id()) };
    let fmrl = binary("fmrl").display().to_string();
    let repo = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let launch = format!(
        "cd {repo} && {fmrl} --quiet launch --only learner,verifier --verifiers 1 --no-record \\
         --domain-id {domain} --out {} --held-out-serves 100 --set learner:certify_only=true \\
         --set learner:init_policy={} --set learner:certify_budget_s=20 \\
         --set learner:certify_task_s=1 > /dev/null 2>&1; sleep 600",
        tmp.path().join("run").display(),
        path.display()
    );
    tmux.start("launch", &launch);
    let watch = format!("{fmrl} watch --domain-id {domain} --refresh-ms 300; sleep 600");
    tmux.start("watch", &watch);
    tmux.wait_for("watch", &["phase       certify"], Duration::from_secs(120));
    // The map's boxes are drawn in braille dots (the canvas's marker).
    let dots =
        |screen: &str| screen.chars().filter(|c| ('\u{2801}'..='\u{28ff}').contains(c)).count();
    let deadline = Instant::now() + Duration::from_secs(60);
    let screen = loop {
        let screen = tmux.screen("watch");
        if dots(&screen) > 0 || Instant::now() > deadline {
            break screen;
        }
        std::thread::sleep(Duration::from_millis(500));
    };
    assert!(dots(&screen) > 0, "no box drawn on the map:\n{screen}");
    let version = format!("policy version {}", policy.version);
    assert!(screen.contains(&version), "the certified version: {screen}");
    let live = snapshot(&domain, 4);
    let c = &live["certification"];
    assert_eq!(c["policy_version"], policy.version, "{live}");
    assert!(c["results"].as_u64().unwrap() > 0, "{live}");
    assert!(c["failing_boxes"].as_u64().unwrap() > 0, "a random policy misses serves: {live}");
    let fractions =
        c["certified_fraction"].as_f64().unwrap() + c["failing_fraction"].as_f64().unwrap();
    assert!(fractions > 0.0 && fractions <= 1.0 + 1e-9, "{live}");
}
