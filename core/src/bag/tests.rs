//! Writing and reading bags: round trip, splitting, metadata, and what survives damage.

use super::*;
use crate::pong::PongConfig;

fn topic(name: &str) -> TopicSpec {
    TopicSpec {
        name: name.into(),
        type_name: "pong_msgs/msg/MessageId".into(),
        schema: "string producer\nuint64 sequence\n".into(),
        qos: RecordedQos { depth: Some(10), reliable: true, transient_local: false },
    }
}

fn payload(i: u64) -> Vec<u8> {
    let mut v = vec![0, 1, 0, 0];
    v.extend_from_slice(&i.to_le_bytes());
    v.resize(64, i as u8);
    v
}

fn write_bag(dir: &std::path::Path, n: u64, options: WriterOptions) -> std::path::PathBuf {
    let mut w = BagWriter::create(dir, options).unwrap();
    let a = w.add_topic(topic("/a"));
    let b = w.add_topic(topic("/b"));
    for i in 0..n {
        w.write(
            if i % 3 == 0 { b } else { a },
            1_000_000_000 + i * 1_000_000,
            999 + i,
            &payload(i),
        )
        .unwrap();
    }
    w.finish().unwrap()
}

#[test]
fn messages_round_trip_and_metadata_counts_them() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = write_bag(&tmp.path().join("run"), 300, WriterOptions::default());
    let read = read_bag(&dir).unwrap();
    assert_eq!(read.messages.len(), 300);
    assert!(read.files.iter().all(|f| f.indexed && f.problem.is_none()));
    for (i, m) in read.messages.iter().enumerate() {
        assert_eq!(m.data, payload(i as u64));
        assert_eq!(m.topic, if i % 3 == 0 { "/b" } else { "/a" });
        assert_eq!(m.type_name, "pong_msgs/msg/MessageId");
    }
    let meta = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
    assert!(meta.contains("message_count: 300") && meta.contains("- run_0.mcap"), "{meta}");
    assert!(meta.contains("message_count: 100\n") && meta.contains("message_count: 200\n"));
    assert!(
        BagWriter::create(&dir, WriterOptions::default()).is_err(),
        "an existing bag is never overwritten"
    );
}

#[test]
fn files_split_by_size_and_read_in_order() {
    let tmp = tempfile::tempdir().unwrap();
    let options = WriterOptions { split_bytes: 64 * 50, ..WriterOptions::default() };
    let dir = write_bag(&tmp.path().join("split"), 1_200, options);
    let read = read_bag(&dir).unwrap();
    assert!(read.files.len() >= 12, "{} files", read.files.len());
    assert_eq!(read.messages.len(), 1_200);
    assert!(read.messages.windows(2).all(|w| w[0].log_time < w[1].log_time), "split order kept");
}

/// The game record is written into every file of a split bag and read back as the game;
/// files that name different games, or a record that is no game, are refused with the file
/// named.
#[test]
fn every_file_names_the_bags_game() {
    let tmp = tempfile::tempdir().unwrap();
    let game = PongConfig::default().with_catch_margin(0.02).unwrap();
    let dir = tmp.path().join("game");
    let mut w =
        BagWriter::create(&dir, WriterOptions { split_bytes: 64 * 50, ..WriterOptions::default() })
            .unwrap();
    w.add_metadata(GAME_RECORD, game_record(&game)).unwrap();
    let a = w.add_topic(topic("/a"));
    for i in 0..400 {
        w.write(a, 1_000_000_000 + i, 0, &payload(i)).unwrap();
    }
    w.finish().unwrap();
    let read = read_bag(&dir).unwrap();
    assert!(read.files.len() > 2, "{} files", read.files.len());
    assert!(read.files.iter().all(|f| f.metadata.iter().any(|(n, _)| n == GAME_RECORD)));
    assert_eq!(read.game().unwrap(), Some(game.clone()));
    assert_eq!(
        read_bag(&write_bag(&tmp.path().join("plain"), 10, WriterOptions::default()))
            .unwrap()
            .game()
            .unwrap(),
        None
    );
    let mut mixed = read.clone();
    mixed.files[1].metadata = vec![(GAME_RECORD.into(), game_record(&PongConfig::default()))];
    let e = mixed.game().unwrap_err().to_string();
    assert!(e.contains("record different games") && e.contains("game_1.mcap"), "{e}");
    let mut broken = read.clone();
    broken.files[0].metadata[0].1.insert(GAME_KEY.into(), "{\"width\": 1}".into());
    let e = broken.game().unwrap_err().to_string();
    assert!(e.contains("game_0.mcap") && e.contains("is not a game"), "{e}");
}

#[test]
fn a_truncated_file_keeps_a_growing_readable_prefix() {
    let tmp = tempfile::tempdir().unwrap();
    let options = WriterOptions {
        flush_interval: std::time::Duration::from_millis(50),
        ..WriterOptions::default()
    };
    let dir = write_bag(&tmp.path().join("t"), 2_000, options);
    let file = dir.join("t_0.mcap");
    let bytes = std::fs::read(&file).unwrap();
    let mut previous = 0;
    for tenth in 1..10 {
        let cut = tmp.path().join(format!("cut{tenth}.mcap"));
        std::fs::write(&cut, &bytes[..bytes.len() * tenth / 10]).unwrap();
        let read = read_bag(&cut).unwrap();
        let n = read.messages.len();
        println!("{tenth}/10 of the file: {n} of 2000 messages readable");
        assert!(n >= previous, "the readable prefix only grows");
        assert!(read.files[0].problem.is_some(), "the damage is reported");
        for (i, m) in read.messages.iter().enumerate() {
            assert_eq!(m.data, payload(i as u64), "a prefix, in order");
        }
        previous = n;
    }
    assert!(previous > 1_500, "flushes every 50 ms of recorded time bound the loss");
    let garbage = tmp.path().join("garbage.mcap");
    std::fs::write(&garbage, b"not an mcap file at all").unwrap();
    let read = read_bag(&garbage).unwrap();
    assert!(read.messages.is_empty() && read.files[0].problem.is_some());
    assert!(read_bag(&tmp.path().join("missing")).is_err());
}

/// A message record whose length is damaged: the messages before it are read and the damage is
/// reported. (Inside a compressed chunk, such a length aborted the process before; the fuzzer's
/// input for that case is replayed by tests/tests/fuzz_regressions.rs.)
#[test]
fn a_record_claiming_an_absurd_length_is_reported_not_allocated() {
    let tmp = tempfile::tempdir().unwrap();
    let options = WriterOptions { zstd: false, ..WriterOptions::default() };
    let dir = write_bag(&tmp.path().join("c"), 20, options);
    let mut bytes = std::fs::read(dir.join("c_0.mcap")).unwrap();
    // The size in the fuzzer's finding, written over the length of the 10th message record:
    // an opcode 0x05 followed by a u64 length, with the message's channel id, sequence and times.
    const HUGE: u64 = 8_391_720_271_722_279_790;
    let messages_at: Vec<usize> = (0..bytes.len() - 9)
        .filter(|&i| {
            bytes[i] == 0x05 && bytes[i + 1..i + 9] == (2 + 4 + 8 + 8 + 64u64).to_le_bytes()
        })
        .collect();
    assert_eq!(messages_at.len(), 20, "every message record is found");
    bytes[messages_at[10] + 1..messages_at[10] + 9].copy_from_slice(&HUGE.to_le_bytes());
    let mut messages = Vec::new();
    let report = read_mcap(&bytes, std::path::Path::new("c_0.mcap"), &mut messages);
    let problem = report.problem.expect("the damage is reported");
    assert!(problem.contains("runs past its end"), "{problem}");
    assert_eq!(messages.len(), 10);
    for (i, m) in messages.iter().enumerate() {
        assert_eq!(m.data, payload(i as u64));
    }
}

#[test]
fn files_split_by_recorded_duration() {
    let tmp = tempfile::tempdir().unwrap();
    // 300 messages 1 ms apart, split every 50 ms of recorded time.
    let options = WriterOptions {
        split_duration: Some(std::time::Duration::from_millis(50)),
        ..WriterOptions::default()
    };
    let dir = write_bag(&tmp.path().join("timed"), 300, options);
    let read = read_bag(&dir).unwrap();
    assert_eq!(
        read.files.len(),
        6,
        "{:?}",
        read.files.iter().map(|f| f.messages).collect::<Vec<_>>()
    );
    assert_eq!(read.messages.len(), 300);
    let meta = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
    assert!(meta.contains("- timed_5.mcap"), "{meta}");
}
