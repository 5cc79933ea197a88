//! Garbage at the door. Every node kind runs on a private domain (pong_sim, policy_actor,
//! learner, diagnoser and verifier idle in one namespace; a recorder records a reliable stream
//! of 20,000 trajectories that a test node sends in another). Meanwhile 40,000 datagrams go to
//! every RTPS port of the domain on 127.0.0.1: random bytes, RTPS headers followed by random
//! submessages, and mutated copies of real datagrams the nodes sent, captured from the domain's
//! ports and re-sent from a foreign participant. Every node must still be running afterwards,
//! stop cleanly with no panic in its log, and the stream must reach the bag whole.

use std::collections::BTreeSet;
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fmrl_core::bag::read_bag;
use fmrl_core::policy::{Policy, DEFAULT_HIDDEN};
use fmrl_core::pong::PongConfig;
use fmrl_e2e::{binary, private_domain};
use fmrl_node::topics::from_cdr;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use socket2::{Domain, Protocol, Socket, Type};

const DATAGRAMS: usize = 40_000;
const STREAM: u64 = 20_000;
/// RTPS v2.5 section 9.6.2.3: port base 7400, domain gain 250, participant gain 2.
const PARTICIPANT_IDS: u16 = 12;

struct Node {
    name: &'static str,
    child: Child,
}

impl Drop for Node {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn spawn(name: &'static str, args: &[String], domain: u16, logs: &Path) -> Node {
    let child = Command::new(binary(name))
        .arg("--ros-args")
        .args(args)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(logs.join(format!("{name}.log"))).unwrap())
        .spawn()
        .unwrap();
    Node { name, child }
}

fn ports(domain: u16) -> Vec<u16> {
    let base = 7400 + 250 * domain;
    let mut ports = vec![base, base + 1];
    for p in 0..PARTICIPANT_IDS {
        ports.extend([base + 10 + 2 * p, base + 11 + 2 * p]);
    }
    ports
}

/// A socket on `port` that shares it with the nodes (they bind the multicast ports with
/// SO_REUSEADDR too) and has joined the RTPS multicast group.
fn listener(port: u16) -> Option<UdpSocket> {
    let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).ok()?;
    s.set_reuse_address(true).ok()?;
    s.set_reuse_port(true).ok()?;
    s.bind(&SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, port).into()).ok()?;
    let _ = s.join_multicast_v4(&Ipv4Addr::new(239, 255, 0, 1), &Ipv4Addr::UNSPECIFIED);
    s.set_read_timeout(Some(Duration::from_millis(50))).ok()?;
    Some(s.into())
}

/// Real datagrams of the domain: its multicast traffic, and the discovery announcements
/// RustDDS sends to the unicast port of the highest participant id (which no node takes).
fn capture(domain: u16, for_how_long: Duration) -> Vec<Vec<u8>> {
    let base = 7400 + 250 * domain;
    let sockets: Vec<UdpSocket> = [base, base + 1, base + 10 + 2 * (PARTICIPANT_IDS - 1)]
        .into_iter()
        .filter_map(listener)
        .collect();
    let mut captured = Vec::new();
    let until = Instant::now() + for_how_long;
    let mut buf = [0u8; 65_536];
    while Instant::now() < until && captured.len() < 2_000 {
        for s in &sockets {
            if let Ok(n) = s.recv(&mut buf) {
                if buf[..n].starts_with(b"RTPS") {
                    captured.push(buf[..n].to_vec());
                }
            }
        }
    }
    captured
}

fn random_bytes(rng: &mut ChaCha8Rng, max: usize) -> Vec<u8> {
    let n = rng.random_range(0..max);
    (0..n).map(|_| rng.random()).collect()
}

/// An RTPS header from a foreign participant followed by random submessages, most with a
/// plausible id and a length that is sometimes wrong.
fn random_rtps(rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut d = b"RTPS\x02\x05\x01\x0f".to_vec();
    d.extend((0..12).map(|_| rng.random::<u8>()));
    for _ in 0..rng.random_range(1..6) {
        let id = *[0x01u8, 0x06, 0x07, 0x08, 0x09, 0x0c, 0x0e, 0x0f, 0x12, 0x13, 0x15, 0x16, 0x80]
            .get(rng.random_range(0..14))
            .unwrap_or(&rng.random());
        let body = random_bytes(rng, 200);
        let len = if rng.random_bool(0.7) { body.len() as u16 } else { rng.random() };
        d.extend([id, rng.random::<u8>() | 1]);
        d.extend(len.to_le_bytes());
        d.extend(body);
    }
    d
}

/// A captured datagram, re-sent from a foreign participant and damaged.
fn mutated(rng: &mut ChaCha8Rng, original: &[u8]) -> Vec<u8> {
    let mut d = original.to_vec();
    if d.len() >= 20 {
        rng.fill(&mut d[8..20]);
    }
    for _ in 0..rng.random_range(1..4) {
        match rng.random_range(0..5) {
            0 => {
                let i = rng.random_range(0..d.len());
                d[i] ^= 1 << rng.random_range(0..8);
            }
            1 => {
                let i = rng.random_range(0..d.len());
                d[i] = rng.random();
            }
            2 => d.truncate(rng.random_range(0..=d.len())),
            3 => {
                let (a, b) = (rng.random_range(0..d.len()), rng.random_range(0..d.len()));
                let piece = d[a.min(b)..a.max(b)].to_vec();
                let at = rng.random_range(0..=d.len());
                d.splice(at..at, piece);
            }
            _ => {
                // A submessage length field (offset 22 in the first submessage) set at random.
                if d.len() > 24 {
                    let len: u16 = rng.random();
                    d[22..24].copy_from_slice(&len.to_le_bytes());
                }
            }
        }
        if d.is_empty() {
            d.push(rng.random());
        }
    }
    d
}

fn recorded(bag: &Path) -> BTreeSet<u64> {
    let Ok(read) = read_bag(bag) else { return BTreeSet::new() };
    read.messages
        .iter()
        .filter_map(|m| from_cdr::<pong_msgs::TrajectoryBatch>(&m.data).ok())
        .map(|t| t.id.sequence)
        .collect()
}

#[test]
fn garbage_datagrams_stop_no_node_and_lose_nothing_of_a_reliable_stream() {
    let tmp = tempfile::tempdir().unwrap();
    let logs = tmp.path();
    let domain = private_domain(1);
    let policy = logs.join("random.fmrlpol");
    Policy::new_random(&PongConfig::default(), &DEFAULT_HIDDEN, 0).unwrap().save(&policy).unwrap();
    let bag = logs.join("bag");
    let ns = "__ns:=/garbage".to_string();
    let p = |s: &str| vec!["-p".to_string(), s.to_string()];
    let r = |s: &str| vec!["-r".to_string(), s.to_string()];
    let mut nodes = vec![
        // No actor answers on the simulator's actions topic, so it waits for one: it stays up.
        spawn("pong_sim", &[r(&ns), p("serves:=10")].concat(), domain, logs),
        spawn(
            "policy_actor",
            &[
                r(&ns),
                r("states:=/nowhere/states"),
                p(&format!("policy_file:={}", policy.display())),
            ]
            .concat(),
            domain,
            logs,
        ),
        spawn(
            "learner",
            &[r(&ns), p(&format!("output_dir:={}", logs.join("learner").display()))].concat(),
            domain,
            logs,
        ),
        spawn("diagnoser", &r(&ns), domain, logs),
        spawn("verifier", &r(&ns), domain, logs),
        spawn(
            "recorder",
            &[
                p(&format!("output:={}", bag.display())),
                p("topics:=[/stream/trajectories]"),
                p("flush_interval_ms:=200"),
            ]
            .concat(),
            domain,
            logs,
        ),
    ];
    let corpus = capture(domain, Duration::from_secs(3));
    assert!(!corpus.is_empty(), "no RTPS datagram of the nodes was captured on domain {domain}");
    let stream = spawn(
        "lossless_flood",
        &[r("__ns:=/stream"), p(&format!("count:={STREAM}"))].concat(),
        domain,
        logs,
    );

    let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
    let targets = ports(domain);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let started = Instant::now();
    let mut sent = 0usize;
    let mut kinds = [0usize; 3];
    while sent < DATAGRAMS {
        for _ in 0..500 {
            let kind = rng.random_range(0..3);
            let d = match kind {
                0 => random_bytes(&mut rng, 1500),
                1 => random_rtps(&mut rng),
                _ => {
                    let original = &corpus[rng.random_range(0..corpus.len())];
                    mutated(&mut rng, original)
                }
            };
            let port = targets[rng.random_range(0..targets.len())];
            // A full socket buffer drops datagrams, as a network would: count only those sent.
            if sender.send_to(&d, (Ipv4Addr::LOCALHOST, port)).is_ok() {
                sent += 1;
                kinds[kind] += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let flood_seconds = started.elapsed().as_secs_f64();

    let deadline = Instant::now() + Duration::from_secs(180);
    while recorded(&bag).len() < STREAM as usize && Instant::now() < deadline {
        std::thread::sleep(Duration::from_secs(1));
    }
    for n in &mut nodes {
        assert!(n.child.try_wait().unwrap().is_none(), "{} died during the flood", n.name);
    }
    drop(stream);
    let mut warnings = Vec::new();
    for n in &mut nodes {
        let _ = Command::new("kill").args(["-INT", &n.child.id().to_string()]).status();
        let status = n.child.wait().unwrap();
        let log = std::fs::read_to_string(logs.join(format!("{}.log", n.name))).unwrap();
        assert!(status.success(), "{} did not stop cleanly ({status}):\n{log}", n.name);
        assert!(!log.contains("panicked"), "{} panicked:\n{log}", n.name);
        warnings.push(format!("{} {}", n.name, log.lines().filter(|l| l.contains("WARN")).count()));
    }
    let got = recorded(&bag);
    println!(
        "garbage: {sent} datagrams ({} random, {} random RTPS, {} mutated from {} captured) to \
         {} ports in {flood_seconds:.1} s; 6 nodes up (warnings logged: {}); stream {} of \
         {STREAM} recorded",
        kinds[0],
        kinds[1],
        kinds[2],
        corpus.len(),
        targets.len(),
        warnings.join(", "),
        got.len()
    );
    assert_eq!(got, (0..STREAM).collect::<BTreeSet<u64>>(), "the reliable stream lost messages");
}
