//! `fmrl bag` on bags written with the recorder's writer and the wire encoding: it lists what
//! they hold, re-simulates every recorded serve bit for bit, catches a tampered serve, and reads
//! a damaged file up to the damage instead of failing.

mod common;

use common::{error_line, fmrl, json};
use fmrl_core::bag::{game_record, BagWriter, RecordedQos, TopicSpec, WriterOptions, GAME_RECORD};
use fmrl_core::policy::{Policy, DEFAULT_HIDDEN};
use fmrl_core::pong::PongConfig;
use fmrl_core::trajectory::record_serve;
use fmrl_node::convert::trajectory_msg;
use fmrl_node::topics::to_cdr;
use pong_msgs::TrajectoryBatch;

/// A bag of `serves` recorded serves, as the simulator publishes them (TrajectoryBatch
/// messages of two or three serves) or, with `per_serve`, one Trajectory message each (bags
/// recorded before batching); `tamper` moves serve 3's recorded initial ball a little away from
/// where its seed serves it (the actions still replay). With `game`, the serves are played in
/// it and the bag names it, as the recorder does; without, they are played in the game itself
/// and the bag names none.
fn write_bag_in(
    dir: &std::path::Path,
    serves: u64,
    tamper: bool,
    per_serve: bool,
    game: Option<&PongConfig>,
) -> std::path::PathBuf {
    let config = game.cloned().unwrap_or_default();
    let policy = Policy::new_random(&config, &DEFAULT_HIDDEN, 5).unwrap();
    let mut bag = BagWriter::create(dir, WriterOptions::default()).unwrap();
    if let Some(game) = game {
        bag.add_metadata(GAME_RECORD, game_record(game)).unwrap();
    }
    let type_name =
        if per_serve { "pong_msgs/msg/Trajectory" } else { "pong_msgs/msg/TrajectoryBatch" };
    let topic = bag.add_topic(TopicSpec {
        name: "/fmrl/trajectories".into(),
        type_name: type_name.into(),
        schema: pong_msgs::definitions::ros2msg_schema(type_name).unwrap(),
        qos: RecordedQos { depth: Some(10), reliable: true, transient_local: false },
    });
    let producer = "/fmrl/pair_0/pong_sim";
    let mut batch = TrajectoryBatch::default();
    for i in 0..serves {
        let (mut t, outcome) = record_serve(&config, &policy, 1000 + i, i);
        if tamper && i == 3 {
            t.initial_state.paddle_x += 1e-4;
        }
        let id = pong_msgs::MessageId { producer: producer.into(), sequence: i };
        let msg = trajectory_msg(&t, outcome, id);
        let time = 1_000_000_000 * (i + 1);
        if per_serve {
            bag.write(topic, time, 0, &to_cdr(&msg)).unwrap();
            continue;
        }
        batch.trajectories.push(msg);
        if i % 3 == 1 || i + 1 == serves {
            batch.id =
                pong_msgs::MessageId { producer: producer.into(), sequence: batch.batch_step };
            bag.write(topic, time, 0, &to_cdr(&batch)).unwrap();
            batch.batch_step += 1;
            batch.trajectories.clear();
        }
    }
    bag.finish().unwrap()
}

fn write_bag(dir: &std::path::Path, serves: u64, tamper: bool) -> std::path::PathBuf {
    write_bag_in(dir, serves, tamper, false, None)
}

#[test]
fn a_bag_is_listed_and_every_serve_resimulates_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = write_bag(&tmp.path().join("b"), 40, false);
    let path = bag.to_str().unwrap();
    let info = json(&fmrl(&["bag", "info", path, "--json"]));
    // 40 serves: two, twelve batches of three, two.
    assert_eq!(info["messages"], 14);
    assert_eq!(info["topics"][0]["type_name"], "pong_msgs/msg/TrajectoryBatch");
    assert_eq!(info["files"][0]["indexed"], true);
    let episodes = json(&fmrl(&["bag", "episodes", path, "--json"]));
    let sequences: Vec<u64> = episodes["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["sequence"].as_u64().unwrap())
        .collect();
    assert_eq!(sequences, (0..40).collect::<Vec<_>>());
    let r = json(&fmrl(&["bag", "resimulate", path, "--json"]));
    assert_eq!((r["episodes"].clone(), r["identical"].clone()), (40.into(), 40.into()));
    assert_eq!(r["checked_against_seed"], 40);
    let no_catch = fmrl(&["bag", "resimulate", path, "--catch-margin", "0.045"]);
    let line = error_line(&no_catch);
    assert!(line.contains("--catch-margin") && line.contains("at most"), "{line}");
}

/// A bag that names its game is judged in it without a flag: serves played with a catch margin
/// re-simulate bit for bit and `bag info` shows the game; judged in the game itself, which
/// returns some of those serves, the same bag is refused.
#[test]
fn a_bag_that_names_its_game_is_judged_in_it() {
    let strict = PongConfig::default().with_catch_margin(0.02).unwrap();
    let serves = 200;
    let policy = Policy::new_random(&strict, &DEFAULT_HIDDEN, 5).unwrap();
    let outcomes = |game: &PongConfig| -> Vec<_> {
        (0..serves).map(|i| record_serve(game, &policy, 1000 + i, i).1).collect()
    };
    let differ = outcomes(&strict)
        .iter()
        .zip(outcomes(&PongConfig::default()))
        .filter(|(a, b)| **a != *b)
        .count();
    assert!(differ > 0, "some serves are missed only in the stricter game");
    let tmp = tempfile::tempdir().unwrap();
    let bag = write_bag_in(&tmp.path().join("strict"), serves, false, false, Some(&strict));
    let path = bag.to_str().unwrap();
    let info = json(&fmrl(&["bag", "info", path, "--json"]));
    assert_eq!(info["game"]["catch_margin"].as_f64().unwrap() as f32, 0.02, "{info}");
    let r = json(&fmrl(&["bag", "resimulate", path, "--json"]));
    assert_eq!((r["episodes"].clone(), r["identical"].clone()), (serves.into(), serves.into()));
    assert_eq!(r["catch_margin"].as_f64().unwrap() as f32, 0.02);
    let in_the_game_itself = fmrl(&["bag", "resimulate", path, "--catch-margin", "0"]);
    let line = error_line(&in_the_game_itself);
    assert!(line.contains(&format!("{differ} episodes do not re-simulate")), "{line}");
    assert!(line.contains("catch margin 0 (--catch-margin)"), "{line}");
}

#[test]
fn a_bag_recorded_before_serves_were_batched_still_reads() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = write_bag_in(&tmp.path().join("old"), 10, false, true, None);
    let path = bag.to_str().unwrap();
    let info = json(&fmrl(&["bag", "info", path, "--json"]));
    assert_eq!(info["messages"], 10);
    assert_eq!(info["topics"][0]["type_name"], "pong_msgs/msg/Trajectory");
    let r = json(&fmrl(&["bag", "resimulate", path, "--json"]));
    assert_eq!((r["episodes"].clone(), r["identical"].clone()), (10.into(), 10.into()));
}

#[test]
fn a_tampered_serve_is_caught_and_a_damaged_file_still_lists_its_prefix() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = write_bag(&tmp.path().join("t"), 40, true);
    let out = fmrl(&["bag", "resimulate", bag.to_str().unwrap(), "--json"]);
    let line = error_line(&out);
    assert!(line.contains("do not re-simulate"), "{line}");
    let bytes = std::fs::read(bag.join("t_0.mcap")).unwrap();
    let cut = tmp.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 4]).unwrap();
    let info = json(&fmrl(&["bag", "info", cut.to_str().unwrap(), "--json"]));
    // Cut after the messages, in the index: every message is kept and the damage is named.
    assert_eq!(info["files"][0]["indexed"], false);
    assert_eq!(info["messages"], 14, "{info}");
    assert!(info["files"][0]["problem"].as_str().unwrap().contains("damaged after 14"), "{info}");
    let garbage = tmp.path().join("garbage.mcap");
    std::fs::write(&garbage, b"definitely not MCAP").unwrap();
    let g = json(&fmrl(&["bag", "info", garbage.to_str().unwrap(), "--json"]));
    assert_eq!(g["messages"], 0);
    assert!(g["files"][0]["problem"].as_str().unwrap().contains("not an MCAP file"), "{g}");
    let missing = fmrl(&["bag", "info", tmp.path().join("nothing").to_str().unwrap()]);
    assert!(error_line(&missing).contains("neither a bag directory nor an .mcap file"));
}

#[test]
fn a_recorded_serve_renders_to_png_svg_and_gif() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = write_bag(&tmp.path().join("r"), 10, false);
    let path = bag.to_str().unwrap();
    for (name, magic) in [("e.png", &b"\x89PNG"[..]), ("e.gif", b"GIF8"), ("e.svg", b"<svg")] {
        let out = tmp.path().join(name);
        let done = fmrl(&["bag", "render", path, "--episode", "2", "--out", out.to_str().unwrap()]);
        assert!(done.status.success(), "{}", String::from_utf8_lossy(&done.stderr));
        let bytes = std::fs::read(&out).unwrap();
        assert!(bytes.len() > 500, "{name}: {} bytes", bytes.len());
        let head = String::from_utf8_lossy(&bytes[..bytes.len().min(200)]).to_string();
        assert!(bytes.starts_with(magic) || head.contains("<svg"), "{name}");
    }
    let out = tmp.path().join("j.png");
    let args = ["bag", "render", path, "--episode", "2", "--json", "--out"];
    let done = json(&fmrl(&[&args[..], &[out.to_str().unwrap()]].concat()));
    assert!(done["frames"].as_u64().unwrap() > 1 && out.exists(), "{done}");
    assert!(done["caption"].as_str().unwrap().contains("#2"), "{done}");
    let bad = fmrl(&["bag", "render", path, "--out", tmp.path().join("e.bmp").to_str().unwrap()]);
    assert!(error_line(&bad).contains(".png, .svg or .gif"));
    let none = fmrl(&[
        "bag",
        "render",
        path,
        "--episode",
        "99",
        "--out",
        tmp.path().join("x.png").to_str().unwrap(),
    ]);
    assert!(error_line(&none).contains("no recorded trajectory has sequence 99"));
    let nocx = fmrl(&[
        "bag",
        "render",
        path,
        "--counterexample",
        "0",
        "--out",
        tmp.path().join("x.png").to_str().unwrap(),
    ]);
    assert!(error_line(&nocx).contains("holds 0 counterexamples"));
}
