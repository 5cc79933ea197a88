//! The player republishes a bag onto DDS with its recorded timing: a recorder (a real DDS
//! subscriber in its own process) records what the player plays, and the recording must hold
//! the same messages, byte for byte and in order, with the gaps between them within 25 ms of
//! the recorded ones at rate 1.0 (the player's timing promise); the recorder stopped with
//! SIGINT leaves a fully indexed bag. Then a bag that does not exist is refused with a clear
//! error.

use std::process::{Command, Stdio};
use std::time::Duration;

use fmrl_core::bag::{read_bag, BagWriter, RecordedQos, TopicSpec, WriterOptions};
use fmrl_core::policy::{Policy, DEFAULT_HIDDEN};
use fmrl_core::pong::PongConfig;
use fmrl_core::trajectory::record_serve;
use fmrl_e2e::{binary, private_domain};

/// Recorded gaps, in milliseconds: steady, then bursts and pauses.
const GAPS_MS: [u64; 8] = [20, 20, 20, 150, 5, 5, 400, 60];

/// Writes `n` recorded serves on `/fmrl/trajectories` into a new bag at `dir`, one serve a
/// message (a TrajectoryBatch of one), message `i` received `gap_ns(i)` after message `i - 1`.
fn write_source_bag(dir: &std::path::Path, n: u64, gap_ns: impl Fn(u64) -> u64) {
    let config = PongConfig::default();
    let policy = Policy::new_random(&config, &DEFAULT_HIDDEN, 9).unwrap();
    let mut bag = BagWriter::create(dir, WriterOptions::default()).unwrap();
    let topic = bag.add_topic(TopicSpec {
        name: "/fmrl/trajectories".into(),
        type_name: "pong_msgs/msg/TrajectoryBatch".into(),
        schema: pong_msgs::definitions::ros2msg_schema("pong_msgs/msg/TrajectoryBatch").unwrap(),
        qos: RecordedQos { depth: Some(10_000), reliable: true, transient_local: false },
    });
    let mut t = 1_700_000_000_000_000_000u64;
    for i in 0..n {
        let (trajectory, outcome) = record_serve(&config, &policy, 50 + i, i);
        let id = pong_msgs::MessageId { producer: "/fmrl/pair_0/pong_sim".into(), sequence: i };
        let msg = pong_msgs::TrajectoryBatch {
            id: id.clone(),
            batch_step: i,
            trajectories: vec![fmrl_node::convert::trajectory_msg(&trajectory, outcome, id)],
        };
        bag.write(topic, t, t, &fmrl_node::topics::to_cdr(&msg)).unwrap();
        t += gap_ns(i);
    }
    bag.finish().unwrap();
}

/// A recorder of `/fmrl/trajectories` into `copy`, with `extra` `--ros-args`.
fn start_recorder(copy: &std::path::Path, domain: &str, extra: &[&str]) -> std::process::Child {
    Command::new(binary("recorder"))
        .args([
            "--ros-args",
            "-p",
            &format!("output:={}", copy.display()),
            "-p",
            "topics:=[/fmrl/trajectories]",
        ])
        .args(extra)
        .env("ROS_DOMAIN_ID", domain)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn played_messages_arrive_with_the_recorded_gaps() {
    let tmp = tempfile::tempdir().unwrap();
    let source = tmp.path().join("source");
    let n = 48u64;
    write_source_bag(&source, n, |i| GAPS_MS[i as usize % GAPS_MS.len()] * 1_000_000);

    let domain = private_domain(1).to_string();
    let copy = tmp.path().join("copy");
    let mut recorder = start_recorder(&copy, &domain, &[]);
    let played = Command::new(binary("player"))
        .arg(&source)
        .args(["--rate", "1.0", "--topics", "/fmrl/trajectories"])
        .args(["--ros-args", "-p", "wait_for_subscribers_s:=20.0"])
        .env("ROS_DOMAIN_ID", &domain)
        .output()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let _ = Command::new("kill").args(["-INT", &recorder.id().to_string()]).status();
    assert!(recorder.wait().unwrap().success(), "the recorder finishes its bag on SIGINT");
    assert!(played.status.success(), "{}", String::from_utf8_lossy(&played.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&played.stdout).unwrap();
    assert_eq!(summary["played"], n);

    let original = read_bag(&source).unwrap().messages;
    let copy_read = read_bag(&copy).unwrap();
    assert!(
        copy_read.files.iter().all(|f| f.indexed && f.problem.is_none()),
        "SIGINT leaves a fully indexed bag"
    );
    assert!(copy.join("metadata.yaml").is_file());
    let recorded = copy_read.messages;
    assert_eq!(recorded.len(), original.len(), "every played message arrives");
    let mut worst = 0i64;
    for (i, (a, b)) in original.iter().zip(&recorded).enumerate() {
        assert_eq!(a.data, b.data, "message {i} arrives byte for byte, in order");
        if i > 0 {
            let want = (a.log_time - original[i - 1].log_time) as i64;
            let got = (b.log_time - recorded[i - 1].log_time) as i64;
            worst = worst.max((got - want).abs());
        }
    }
    println!("largest gap error {:.1} ms over {n} messages", worst as f64 / 1e6);
    assert!(worst < 25_000_000, "a gap is off by {:.1} ms", worst as f64 / 1e6);

    let missing = Command::new(binary("player"))
        .args(["--ros-args", "-p", "bag:=/nonexistent/bag"])
        .env("ROS_DOMAIN_ID", &domain)
        .output()
        .unwrap();
    assert!(!missing.status.success());
    let err = String::from_utf8_lossy(&missing.stderr);
    assert!(
        err.contains("neither a bag directory nor an .mcap file") && !err.contains("panicked"),
        "{err}"
    );
    let bad_rate = Command::new(binary("player")).args(["x", "--rate", "fast"]).output().unwrap();
    assert!(!bad_rate.status.success());
    assert!(String::from_utf8_lossy(&bad_rate.stderr).contains("--rate takes a number"));
}

/// Crash safety: a recorder killed with SIGKILL mid-recording leaves a bag readable up to its
/// last flush, so what is lost is no more than the flush interval (200 ms here) of messages.
#[test]
fn a_killed_recorder_loses_no_more_than_its_flush_interval() {
    let tmp = tempfile::tempdir().unwrap();
    let source = tmp.path().join("source");
    write_source_bag(&source, 400, |_| 10_000_000); // 100 messages a second
    let domain = private_domain(0).to_string();
    let copy = tmp.path().join("copy");
    let mut recorder = start_recorder(&copy, &domain, &["-p", "flush_interval_ms:=200"]);
    let mut player = Command::new(binary("player"))
        .args([
            "--ros-args",
            "-p",
            &format!("bag:={}", source.display()),
            "-p",
            "wait_for_subscribers_s:=20.0",
        ])
        .env("ROS_DOMAIN_ID", &domain)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill 1.5 s after the first flush reached the file (the play takes 4 s).
    let file = copy.join("copy_0.mcap");
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while std::fs::metadata(&file).map_or(0, |m| m.len()) < 2_000
        && std::time::Instant::now() < deadline
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(1500));
    let killed_at =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos()
            as u64;
    assert!(Command::new("kill")
        .args(["-9", &recorder.id().to_string()])
        .status()
        .unwrap()
        .success());
    let _ = recorder.wait();
    let _ = player.wait();
    let read = read_bag(&copy).unwrap();
    let kept = read.messages.len();
    let last = read.messages.last().map(|m| m.log_time).expect("the flushed part is readable");
    let lost_ms = killed_at.saturating_sub(last) as f64 / 1e6;
    println!("after kill -9: {kept} messages readable, the last received {lost_ms:.0} ms before the kill; {:?}", read.files[0].problem);
    assert!(kept > 50 && kept < 400, "{kept}");
    assert!(!read.files[0].indexed && read.files[0].problem.is_some());
    for (i, m) in read.messages.iter().enumerate() {
        let want = read_bag(&source).unwrap().messages[i].data.clone();
        assert_eq!(m.data, want, "a prefix of what was played");
        if i > 20 {
            break;
        }
    }
    // 200 ms flush interval, plus one message gap and scheduling slack.
    assert!(lost_ms < 200.0 + 150.0, "lost {lost_ms:.0} ms of messages");
}
