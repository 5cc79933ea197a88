//! No drop under load: four publishers send 20,000 trajectories each on the loss-sensitive QoS
//! profile (`pong_msgs::qos::LOSSLESS`) to a recorder while two busy-loop processes compete for
//! the machine's cores. Every (producer, sequence) must reach the bag exactly once: 0 lost,
//! 0 duplicated. The figures are printed for docs/RELIABILITY.md.

use std::collections::BTreeSet;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fmrl_core::bag::read_bag;
use fmrl_e2e::{binary, private_domain};
use fmrl_node::topics::from_cdr;

const PUBLISHERS: usize = 4;
const PER_PUBLISHER: u64 = 20_000;

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn signal(child: &Child, name: &str) {
    let _ = Command::new("kill").args([&format!("-{name}"), &child.id().to_string()]).status();
}

/// (producer, sequence) of every trajectory in the bag, and the number of messages.
fn recorded(bag: &std::path::Path) -> (BTreeSet<(String, u64)>, usize) {
    let Ok(read) = read_bag(bag) else { return (BTreeSet::new(), 0) };
    let ids = read
        .messages
        .iter()
        .filter_map(|m| from_cdr::<pong_msgs::TrajectoryBatch>(&m.data).ok())
        .map(|t| (t.id.producer, t.id.sequence))
        .collect();
    (ids, read.messages.len())
}

#[test]
fn four_publishers_under_cpu_load_lose_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = tmp.path().join("bag");
    let domain = private_domain(0).to_string();
    let recorder = Command::new(binary("recorder"))
        .args(["--ros-args", "-p", &format!("output:={}", bag.display())])
        .args(["-p", "topics:=[/load/trajectories]", "-p", "flush_interval_ms:=200"])
        .env("ROS_DOMAIN_ID", &domain)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(tmp.path().join("recorder.log")).unwrap())
        .spawn()
        .unwrap();
    let hogs: Vec<Killed> = (0..2)
        .map(|_| Killed(Command::new("sh").args(["-c", "while :; do :; done"]).spawn().unwrap()))
        .collect();
    let started = Instant::now();
    let publishers: Vec<Killed> = (0..PUBLISHERS)
        .map(|i| {
            Killed(
                Command::new(binary("lossless_flood"))
                    .args(["--ros-args", "-r", "__ns:=/load", "-r"])
                    .arg(format!("__node:=flood_{i}"))
                    .args(["-p", &format!("count:={PER_PUBLISHER}")])
                    .env("ROS_DOMAIN_ID", &domain)
                    .stdout(Stdio::null())
                    .stderr(
                        std::fs::File::create(tmp.path().join(format!("flood_{i}.log"))).unwrap(),
                    )
                    .spawn()
                    .unwrap(),
            )
        })
        .collect();
    let expected = PUBLISHERS as u64 * PER_PUBLISHER;
    // Wait until the bag holds everything (flushed every 200 ms) or the deadline passes.
    let deadline = started + Duration::from_secs(240);
    while recorded(&bag).0.len() < expected as usize && Instant::now() < deadline {
        std::thread::sleep(Duration::from_secs(2));
    }
    let elapsed = started.elapsed();
    drop(hogs);
    for p in &publishers {
        signal(&p.0, "TERM");
    }
    signal(&recorder, "INT");
    let mut recorder = Killed(recorder);
    assert!(recorder.0.wait().unwrap().success(), "the recorder finishes its bag");
    let (ids, messages) = recorded(&bag);
    let lost = expected - ids.len() as u64;
    let duplicated = messages - ids.len();
    println!(
        "load: {PUBLISHERS} publishers x {PER_PUBLISHER} trajectories under 2 CPU hogs: \
         {} received, {lost} lost, {duplicated} duplicated, {:.1} s",
        ids.len(),
        elapsed.as_secs_f64()
    );
    for i in 0..PUBLISHERS {
        let producer = format!("/load/flood_{i}");
        let got = ids.iter().filter(|(p, _)| *p == producer).count();
        if got as u64 != PER_PUBLISHER {
            for log in [format!("flood_{i}.log"), "recorder.log".to_string()] {
                let text = std::fs::read_to_string(tmp.path().join(&log)).unwrap_or_default();
                let tail: Vec<&str> = text.lines().rev().take(40).collect();
                eprintln!("--- last lines of {log} ---");
                tail.iter().rev().for_each(|line| eprintln!("{line}"));
            }
        }
        assert_eq!(got as u64, PER_PUBLISHER, "{producer} lost {}", PER_PUBLISHER - got as u64);
    }
    assert_eq!(lost, 0);
    assert_eq!(duplicated, 0, "a message was recorded twice");
}
