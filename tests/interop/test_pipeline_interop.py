"""The whole pipeline (`fmrl launch`: learner, a pong_sim/policy_actor pair, two diagnosers, two
verifiers, each a separate process) seen by independent ROS 2 peers while it runs:

- Cyclone DDS (PyPI `cyclonedds`, types built from the .msg files) decodes every pong_msgs topic
  of a small run from REINFORCE to the end of verification, with content that makes sense and
  agrees across topics (counterexamples name pairs of the Dataset they were found in, the
  verifiers' shares partition the queries), and a late joiner still gets the LATEST topics.
- rclpy from the PyPI ROS 2 wheels (Fast DDS) lists every node with its namespace and every topic
  with its ROS type, gets and sets a parameter on every node through the rcl_interfaces
  services, and receives the MarkerArray view.

Both stop the launcher with SIGINT, which must stop every node cleanly and exit with 1 and
"fmrl: error: interrupted (SIGINT): nodes stopped" (an interrupted launch has no summary)."""
import contextlib
import json
import math
import os
import re
import signal
import subprocess
import time

from rosidl_adapter.parser import parse_message_string

from conftest import ROOT, SMALL_PIPELINE, fmrl_bin
from test_cyclone import idl_types

NS = "/fmrl"
# The layout `fmrl launch --diagnosers 2 --verifiers 2` starts (nodes/fmrl/src/commands/launch/plan.rs).
NODES = {("learner", NS), ("pong_sim", f"{NS}/pair_0"), ("policy_actor", f"{NS}/pair_0"),
         ("diagnoser_0", NS), ("diagnoser_1", NS), ("verifier_0", NS), ("verifier_1", NS),
         ("recorder", NS)}
TOPICS = {  # name -> pong_msgs type
    f"{NS}/trajectories": "TrajectoryBatch",
    f"{NS}/failures": "FailureEvent",
    f"{NS}/policy_weights": "PolicyWeights",
    f"{NS}/pipeline_status": "PipelineStatus",
    f"{NS}/dataset": "Dataset",
    f"{NS}/expert_labels": "ExpertLabels",
    f"{NS}/dataset_edits": "DatasetEdit",
    f"{NS}/counterexamples": "Counterexample",
    f"{NS}/verification_reports": "VerificationReport",
    f"{NS}/certification_requests": "CertificationRequest",
    f"{NS}/certification_tasks": "CertificationTask",
    f"{NS}/certification_results": "CertificationResult",
    f"{NS}/pair_0/states": "StateBatch",
    f"{NS}/pair_0/actions": "ActionBatch",
}
# Writers of each topic: pong_sim, the actor, the learner, two diagnosers, two verifiers (and
# failures: pong_sim, and the learner for the missed serves of failing certificate boxes).
WRITERS = {name: 2 if name.rsplit("/", 1)[1] in ("failures", "expert_labels", "dataset_edits", "counterexamples",
                                                 "verification_reports", "certification_requests",
                                                 "certification_results") else 1 for name in TOPICS}
VIEW_TOPIC = f"{NS}/pair_0/view"
PAIR_TOPICS = {f"{NS}/pair_0/states", f"{NS}/pair_0/actions"}  # pong_msgs::qos::CONTROL_LOOP, volatile
LATEST_TOPICS = {f"{NS}/policy_weights", f"{NS}/pipeline_status", f"{NS}/dataset"}  # pong_msgs::qos::LATEST
INTERRUPTED = "fmrl: error: interrupted (SIGINT): nodes stopped"

# Domains: test_cyclone.py uses 150-189, test_rclpy.py 190-229, the Rust end-to-end tests
# 100-219; 230-232 are the last valid ROS domains (the launcher refuses more). Each test here
# takes its own.
_BASE = os.getpid() % 3


def private_domain(k):
    return 230 + (_BASE + k) % 3


def constants(name):
    """The constants of msgs/msg/NAME.msg, by name, as the official parser reads them."""
    spec = parse_message_string("pong_msgs", name, (ROOT / "msgs" / "msg" / f"{name}.msg").read_text())
    return {c.name: c.value for c in spec.constants}


@contextlib.contextmanager
def pipeline(tmp_path, domain, *settings):
    """`fmrl launch` on `domain` with the small pipeline settings plus `settings`; the learner stays up when done, so every node runs until the launcher is stopped. Yields
    (process, its stderr path, the learner's stdout path)."""
    out = tmp_path / "run"
    small = SMALL_PIPELINE + ["learner:exit_when_done=false", "learner:certify_budget_s=20", "learner:certify_task_s=4"]
    args = [fmrl_bin(), "launch", "--params-file", str(ROOT / "launch_scripts" / "fmrl_params.yaml"),
            "--out", str(out), "--domain-id", str(domain), "--json", "--time-limit-s", "300",
            "--held-out-serves", "1000", "--diagnosers", "2", "--verifiers", "2"]
    for s in small + list(settings):
        args += ["--set", s]
    err = tmp_path / "launch.err"
    with open(err, "w") as e, open(tmp_path / "launch.out", "w") as o:
        # Its own session: if the test dies, the whole group (launcher and nodes) is killed below.
        proc = subprocess.Popen(args, stdout=o, stderr=e, stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        yield proc, err, out / "logs" / "fmrl.learner.out"
    finally:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def stop_and_check(proc, err_path, tmp_path):
    """SIGINT to the launcher: it must stop every node (SIGTERM, none needing SIGKILL), print no
    summary and exit with 1 and the interruption as its last line."""
    assert proc.poll() is None, f"the launcher ended early: {err_path.read_text()[-3000:]}"
    pids = {node: int(pid) for node, pid in re.findall(r"started node=(\S+) pid=(\d+)", err_path.read_text())}
    assert len(pids) == len(NODES), pids
    proc.send_signal(signal.SIGINT)
    code = proc.wait(timeout=30)
    stderr = err_path.read_text()
    assert code == 1, f"exit code {code}: {stderr[-3000:]}"
    assert stderr.rstrip().splitlines()[-1] == INTERRUPTED, stderr[-3000:]
    assert "did not stop on SIGTERM" not in stderr and "restarting" not in stderr, stderr[-3000:]
    assert (tmp_path / "launch.out").read_text() == "", "an interrupted launch prints no summary"
    for node, pid in pids.items():
        # The launcher waited for each node: none is left running.
        with contextlib.suppress(ProcessLookupError, FileNotFoundError):
            os.kill(pid, 0)
            state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
            assert state == "Z", f"{node} (pid {pid}) still runs after the launcher exited"


# Cyclone with multicast for discovery only: with Cyclone's default (multicast data too), a
# Cyclone reader of pair_0/states stalls the simulator/actor loop about a hundredfold (see the
# report with this test); unicast data is what every RustDDS peer gets anyway.
CYCLONE_CONFIG = ("<CycloneDDS><Domain Id='any'><General><AllowMulticast>spdp</AllowMulticast>"
                  "</General></Domain></CycloneDDS>")


def cyclone_participant(domain):
    """A Cyclone participant on `domain` with CYCLONE_CONFIG (keep the Domain alive with it)."""
    from cyclonedds.domain import Domain, DomainParticipant
    return Domain(domain, CYCLONE_CONFIG), DomainParticipant(domain)


def wait_for_writers(dp, wanted, proc, err, timeout=20):
    """Waits until Cyclone has discovered (SEDP) `wanted[name]` writers of each ROS topic."""
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication
    publications = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)
    writers = {}

    def found():
        return {n: len(writers.get("rt" + n, ())) for n in wanted}

    deadline = time.time() + timeout
    while time.time() < deadline and found() != wanted:
        for w in publications.take(N=1000):
            writers.setdefault(w.topic_name, set()).add(w.key)
        assert proc.poll() is None, f"the launcher ended: {err.read_text()[-3000:]}"
        time.sleep(0.05)
    assert found() == wanted, f"writers discovered by Cyclone: {found()}"


def learner_summary(path):
    """The learner's JSON summary (its last stdout line), once it has finished."""
    lines = [line for line in path.read_text().splitlines() if line.startswith("{")] if path.exists() else []
    return json.loads(lines[-1]) if lines else None


# ---------------------------------------------------------------------------------------------
# Cyclone DDS


def test_cyclone_decodes_every_pipeline_topic(tmp_path):
    from cyclonedds.core import Policy, Qos
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    T = idl_types()
    domain = private_domain(0)
    _cyclone_domain, dp = cyclone_participant(domain)
    # Reliable keep-all readers (keep-all also for the LATEST topics: every status on the way
    # is seen), transient-local where the writer is (LATEST and LOSSLESS), so nothing written
    # before matching is lost: a volatile reader that joins during a burst of samples can drop
    # the rest of that burst (see below), and pong_sim writes its trajectories in bursts.
    control = Qos(Policy.Reliability.Reliable(duration(seconds=2)), Policy.History.KeepAll)
    durable = Qos(Policy.Reliability.Reliable(duration(seconds=2)), Policy.Durability.TransientLocal,
                  Policy.History.KeepAll)

    topics = {name: Topic(dp, "rt" + name, T[t]) for name, t in TOPICS.items()}

    def reader(name, qos=None):
        return DataReader(dp, topics[name], qos=qos or (control if name in PAIR_TOPICS else durable))

    got = {name: [] for name in TOPICS}
    started = time.time()
    # eta 0.05 (five times the default): verification finds genuine and benign counterexamples
    # in every run, so counterexamples, their diagnoses and dataset_edits all flow; at most 2 s
    # of Z3 per query keeps a round short.
    with pipeline(tmp_path, domain, "verifier:eta=0.05", "learner:eta=0.05", "verifier:timeout_ms=2000") \
            as (proc, err, learner_out):
        # The readers are created once Cyclone knows every writer of the pipeline. A Cyclone
        # reader that matches a RustDDS writer before it has seen that writer's SEDP record
        # ignores the writer's match-time HEARTBEAT; a RustDDS writer that has written nothing
        # yet does not answer the reader's pre-emptive ACKNACKs with a HEARTBEAT, so the reader
        # stays unsynchronised until the writer's first burst, takes that burst's first
        # HEARTBEAT (which already announces the whole burst) as its starting point and drops
        # the samples of the burst sent after it: they never arrive (see the report with this test).
        wait_for_writers(dp, WRITERS, proc, err)
        readers = {name: reader(name) for name in TOPICS}
        # Until every topic has data, the learner has finished (its summary on stdout, the
        # final "done" status received) and every verification report of its rounds and every
        # counterexample they count has arrived, or the deadline: a guard against a hang, not a
        # timing (the loop leaves as soon as all has arrived), so it leaves a slow machine the
        # room of the launcher's own time limit.
        deadline = time.time() + 240
        summary = None
        while time.time() < deadline:
            for name, r in readers.items():
                got[name].extend(r.take(N=10000))
            summary = summary or learner_summary(learner_out)
            if summary and all(got.values()) and got[f"{NS}/pipeline_status"][-1].phase == "done":
                reports = got[f"{NS}/verification_reports"]
                found = sum(r.genuine + r.benign + r.float_artifacts for r in reports)
                if len(reports) == 2 * summary["verification_rounds"] and len(got[f"{NS}/counterexamples"]) >= found:
                    break
            assert proc.poll() is None, f"the launcher ended: {err.read_text()[-3000:]}"
            time.sleep(0.05)
        print({name.removeprefix(NS + "/"): len(v) for name, v in got.items()}, f"{time.time() - started:.1f} s", summary)
        assert summary, f"the learner did not finish: {err.read_text()[-2000:]}"
        missing = [name for name, v in got.items() if not v]
        assert not missing, f"no sample on {missing}; learner: {summary}"

        # A late joiner gets the current value of each LATEST topic: the final status, policy and D.
        late = {name: reader(name, Qos(Policy.Reliability.Reliable(duration(seconds=2)),
                                       Policy.Durability.TransientLocal, Policy.History.KeepLast(1)))
                for name in LATEST_TOPICS}
        late_got = {}
        deadline = time.time() + 15
        while time.time() < deadline and len(late_got) < len(late):
            for name, r in late.items():
                for s in r.take(N=10):
                    late_got[name] = s
            time.sleep(0.05)
        assert set(late_got) == LATEST_TOPICS, f"a late joiner got only {sorted(late_got)}"
        stop_and_check(proc, err, tmp_path)

    check_contents(got, late_got, summary)


def check_contents(got, late, summary):
    c_status = constants("PipelineStatus")
    c_traj = constants("Trajectory")
    c_action = constants("ActionBatch")
    c_prov = constants("Provenance")
    c_cx = constants("Counterexample")
    c_edit = constants("DatasetEdit")
    actions_ok = set(c_action.values())
    sim, actor, learner = f"{NS}/pair_0/pong_sim", f"{NS}/pair_0/policy_actor", f"{NS}/learner"
    diagnosers = {f"{NS}/diagnoser_0", f"{NS}/diagnoser_1"}
    verifiers = {f"{NS}/verifier_0", f"{NS}/verifier_1"}

    def finite(xs):
        return all(math.isfinite(x) for x in xs)

    def observed(s):
        return [s.ball_x, s.ball_y, s.ball_vx, s.ball_vy, s.paddle_x]

    def in_field(s):
        return 0.0 <= s.ball_x <= 1.0 and -0.05 <= s.ball_y <= 1.0 and 0.05 <= s.paddle_x <= 0.95 and finite(observed(s))

    def unique_ids(msgs):
        ids = [(m.id.producer, m.id.sequence) for m in msgs]
        return len(ids) == len(set(ids))

    for name, msgs in got.items():
        assert unique_ids(msgs), f"{name}: a (producer, sequence) id twice"
    # Reliable delivery: from the first sample a reader got from a writer on, none is missing
    # (the readers join after the pipeline started, so a prefix may be).
    first = {}
    for name, msgs in got.items():
        if name in LATEST_TOPICS:
            continue  # keep-last 1: a newer value may replace one not yet delivered
        by = {}
        for m in msgs:
            by.setdefault(m.id.producer, []).append(m.id.sequence)
        for producer, seqs in by.items():
            assert seqs == list(range(min(seqs), max(seqs) + 1)), f"{name} from {producer}: samples missing or out of order"
            first[(name, producer)] = min(seqs)

    for b in got[f"{NS}/pair_0/states"]:
        assert b.id.producer == sim and len(b.env_ids) == len(b.states) > 0
        assert all(in_field(s) for s in b.states), b
    for b in got[f"{NS}/pair_0/actions"]:
        assert b.id.producer == actor and len(b.actions) == len(b.env_ids) > 0 and set(b.actions) <= actions_ok
    serves = [t for b in got[f"{NS}/trajectories"] for t in b.trajectories]
    assert all(b.id.producer == sim and b.trajectories for b in got[f"{NS}/trajectories"])
    assert unique_ids(serves), "a serve twice"
    for t in serves:
        assert t.id.producer == sim and t.outcome in set(c_traj.values()) and t.actions and set(t.actions) <= actions_ok
        assert in_field(t.initial_state) and t.initial_state.step == 0
    for f in got[f"{NS}/failures"]:
        assert f.id.producer in (sim, learner) and f.trajectory.outcome == c_traj["MISSED"] and f.trajectory.actions
    # Every failure event pong_sim published is the learner's too, as are the missed serves of
    # failing certificate boxes the learner published itself.
    from_sim = max(f.id.sequence for f in got[f"{NS}/failures"] if f.id.producer == sim) + 1
    from_learner = sum(1 for f in got[f"{NS}/failures"] if f.id.producer == learner)
    assert from_sim + from_learner == summary["failures_seen"]

    weights = got[f"{NS}/policy_weights"]
    for w in weights:
        sizes = list(w.layer_sizes)
        assert w.id.producer == learner and len(sizes) >= 2 and sizes[-1] == 3
        assert len(w.input_offset) == len(w.input_scale) == sizes[0]
        assert len(w.parameters) == sum(i * o + o for i, o in zip(sizes, sizes[1:]))
        assert finite(w.parameters) and finite(w.input_offset) and finite(w.input_scale)
    versions = [w.version for w in weights]
    assert versions == sorted(versions) and len(set(versions)) == len(versions), versions

    statuses = got[f"{NS}/pipeline_status"]
    phases = list(c_status.values())  # reinforce, dagger, verify, certify, done: the order of the run
    assert phases == ["reinforce", "dagger", "verify", "certify", "done"], c_status
    assert all(s.id.producer == learner and s.phase in phases for s in statuses)
    seen = [phases.index(s.phase) for s in statuses]
    # The phases go forward, but for a certification with failing boxes, which sends DAgger on.
    steps = [(a, b) for a, b in zip(seen, seen[1:]) if a != b]
    back = (phases.index("certify"), phases.index("dagger"))
    assert all(b > a or (a, b) == back for a, b in steps), [s.phase for s in statuses]
    # The reader joins about a second in, when REINFORCE (about two seconds) may be over.
    assert set(seen) >= {1, 2, 3, 4}, f"every phase after REINFORCE is announced: {[s.phase for s in statuses]}"
    assert statuses[-1].phase == "done" and statuses[-1].labels == summary["labels"]

    datasets = got[f"{NS}/dataset"]
    by_round = {}
    for d in datasets:
        assert d.id.producer == learner and d.round >= 1 and d.labels
        for label in d.labels:
            assert label.action in actions_ok and in_field(label.state)
            assert label.provenance.source in set(c_prov.values()) and label.provenance.alternative in actions_ok
        by_round[d.round] = d
    assert sorted(by_round) == list(range(1, summary["verification_rounds"] + 1)), sorted(by_round)

    labels_msgs = got[f"{NS}/expert_labels"]
    for m in labels_msgs:
        assert m.id.producer in diagnosers and m.failure.producer.startswith(NS + "/")
        assert m.source in set(c_prov.values()) and m.unavoidable == (len(m.labels) == 0)
        assert math.isfinite(m.wall_seconds) and m.wall_seconds >= 0
        for label in m.labels:
            assert label.action in actions_ok and in_field(label.state)
            assert label.provenance.source == m.source and label.provenance.policy_version == m.policy_version
        if m.source == c_prov["ROLLOUT"]:
            assert m.failure.producer == sim, m.failure
        else:
            assert m.failure.producer in verifiers, m.failure
    assert {m.id.producer for m in labels_msgs} == diagnosers, "both diagnosers answered"
    # One answer per diagnosed failure and per genuine counterexample, counting those published
    # before the reader joined.
    published = sum(max(m.id.sequence for m in labels_msgs if m.id.producer == d) + 1 for d in diagnosers)
    before = sum(first[(f"{NS}/expert_labels", d)] for d in diagnosers)
    assert published == len(labels_msgs) + before
    assert published == summary["failures_diagnosed"] + sum(m.source == c_prov["COUNTEREXAMPLE"] for m in labels_msgs)

    reports = got[f"{NS}/verification_reports"]
    shares = {}
    for r in reports:
        assert r.workers == 2 and r.worker < r.workers and r.id.producer == f"{NS}/verifier_{r.worker}"
        assert len(r.query_indices) == r.queries
        assert r.robust_by_bounds + r.robust_by_smt + r.genuine + r.benign + r.float_artifacts + r.unknown == r.queries
        assert abs(r.eta - 0.05) < 1e-6 and r.wall_seconds >= 0
        assert (r.round, r.worker) not in shares, "one report per share"
        shares[(r.round, r.worker)] = r
    for rnd, d in by_round.items():
        # The two shares of a round partition the queries of that round's D.
        indices = [i for w in range(2) for i in shares[(rnd, w)].query_indices]
        assert sorted(indices) == list(range(len(d.labels))), f"round {rnd}"
        assert all(shares[(rnd, w)].policy_version == d.policy_version for w in range(2))

    cxs = got[f"{NS}/counterexamples"]
    for c in cxs:
        assert c.id.producer in verifiers and c.counterexample_class in {c_cx[k] for k in ("GENUINE", "BENIGN", "FLOAT_ARTIFACT")}
        assert c.found_by in {c_cx["FOUND_BY_ATTACK"], c_cx["FOUND_BY_SMT"]}
        assert c.action in actions_ok and c.expert_action in actions_ok and in_field(c.state)
        # The pair of D the counterexample is about, and a state within eta of it.
        d = by_round[c.round]
        assert c.policy_version == d.policy_version and c.query_index < len(d.labels)
        pair = d.labels[c.query_index]
        assert observed(c.expert_state) == observed(pair.state) and c.expert_action == pair.action
        assert max(abs(a - b) for a, b in zip(observed(c.state), observed(c.expert_state))) <= 0.05 + 1e-6
        assert c.query_index in shares[(c.round, int(c.id.producer[-1]))].query_indices
    for (rnd, w), r in shares.items():
        mine = [c for c in cxs if c.round == rnd and c.id.producer == f"{NS}/verifier_{w}"]
        assert len(mine) == r.genuine + r.benign + r.float_artifacts, f"round {rnd} worker {w}"

    edits = got[f"{NS}/dataset_edits"]
    benign = {(c.id.producer, c.id.sequence): c for c in cxs if c.counterexample_class == c_cx["BENIGN"]}
    for e in edits:
        assert e.id.producer in diagnosers and e.kind == c_edit["REMOVE_STATE"] and e.reason
        cx = benign.get((e.counterexample.producer, e.counterexample.sequence))
        assert cx is not None, f"an edit names no benign counterexample: {e.counterexample}"
        assert observed(e.state) == observed(cx.expert_state) and e.policy_version == cx.policy_version
    assert len(edits) == len(benign), "every benign counterexample becomes one removal"

    # Certification: verifiers ask, the learner hands each a box of the serve space, and each
    # result partitions a box handed to its verifier, with four coordinates per corner.
    c_box = constants("CertifiedBox")
    final = weights[-1].version
    for r in got[f"{NS}/certification_requests"]:
        assert r.id.producer in verifiers and r.policy_version == final
    tasks = {}
    for t in got[f"{NS}/certification_tasks"]:
        assert t.id.producer == learner and t.worker in verifiers and t.policy_version == final
        assert len(t.lo) == len(t.hi) == 4 and all(a <= b for a, b in zip(t.lo, t.hi)) and t.time_limit_seconds > 0
        tasks[t.task_id] = t
    results = got[f"{NS}/certification_results"]
    for r in results:
        assert r.id.producer in verifiers and r.policy_version == final and r.boxes
        task = tasks.get(r.task_id)
        if task is None:
            continue  # handed out before the reader joined
        assert task.worker == r.id.producer, "a verifier answers only the tasks sent to it"
        for b in r.boxes:
            assert len(b.lo) == len(b.hi) == 4 and b.status in set(c_box.values())
            assert all(t_lo <= lo <= hi <= t_hi for t_lo, lo, hi, t_hi in zip(task.lo, b.lo, b.hi, task.hi))
            assert len(b.missed) == (4 if b.status == c_box["FAILING"] else 0)
            assert len(b.actions) == (b.landing_tick if b.status == c_box["CERTIFIED"] else 0)
    assert summary["certified_fraction"] > 0 and summary["checker"] == "accepted", summary

    # The late joiner's values are the last ones written.
    assert late[f"{NS}/pipeline_status"].phase == "done"
    assert late[f"{NS}/policy_weights"].version == weights[-1].version == summary["policy_version"]
    assert late[f"{NS}/dataset"].round == max(by_round)


# ---------------------------------------------------------------------------------------------
# rclpy (Fast DDS)

# One harmless parameter per node: its value as launched (fmrl_params.yaml and the launcher's
# -p), a new one, and whether the node takes it while running (else it refuses it).
PARAMETERS = {
    f"{NS}/learner": ("answer_timeout_s", 120.0, 90.5, False),
    f"{NS}/pair_0/pong_sim": ("view_games", 4, 3, True),
    f"{NS}/pair_0/policy_actor": ("seed", 0, 7, False),
    f"{NS}/diagnoser_0": ("max_pending", 10000, 5000, False),
    f"{NS}/diagnoser_1": ("max_pending", 10000, 4000, False),
    f"{NS}/verifier_0": ("threads", 1, 2, False),
    f"{NS}/verifier_1": ("threads", 1, 3, False),
    f"{NS}/recorder": ("flush_interval_ms", 1000, 500, False),
}


def test_rclpy_lists_the_pipeline_reaches_every_node_and_sees_the_view(tmp_path, monkeypatch):
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import Marker, MarkerArray

    domain = private_domain(1)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("RMW_IMPLEMENTATION", os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"))
    started = time.time()
    # A REINFORCE warm-up that outlasts the test: the simulator keeps playing (and publishing
    # the view) and no node finishes while it is looked at.
    expected = {name: f"pong_msgs/msg/{t}" for name, t in TOPICS.items()}
    expected[VIEW_TOPIC] = "visualization_msgs/msg/MarkerArray"
    with pipeline(tmp_path, domain, "learner:reinforce_steps=1000000000") as (proc, err, _):
        # rclpy joins the running pipeline, as `ros2 node list` or RViz would: once every
        # writer exists (Cyclone's view of SEDP; a Fast DDS participant started together with
        # the nodes sometimes never learns some of their nodes or writers, see the report with
        # this test).
        _cyclone_domain, dp = cyclone_participant(domain)
        wait_for_writers(dp, dict(WRITERS, **{VIEW_TOPIC: 1}), proc, err)
        print(f"pipeline up after {time.time() - started:.1f} s")
        rclpy.init(domain_id=domain)
        try:
            probe = rclpy.create_node("fmrl_pipeline_probe")
            # The view reaches a reader with rclpy's default QoS (reliable, as RViz's displays)
            # and a best-effort one (as Foxglove's).
            best_effort = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
                                     history=HistoryPolicy.KEEP_LAST, depth=1)
            views, best_effort_views = [], []
            probe.create_subscription(MarkerArray, VIEW_TOPIC, views.append, 10)
            probe.create_subscription(MarkerArray, VIEW_TOPIC, best_effort_views.append, best_effort)
            deadline = time.time() + 30
            nodes, topics = set(), {}
            while time.time() < deadline and not (
                    NODES <= nodes and all(topics.get(k) == [v] for k, v in expected.items()) and views
                    and best_effort_views):
                rclpy.spin_once(probe, timeout_sec=0.1)
                nodes = set(probe.get_node_names_and_namespaces())
                topics = dict(probe.get_topic_names_and_types())
                assert proc.poll() is None, f"the launcher ended: {err.read_text()[-3000:]}"
            assert NODES <= nodes, f"missing nodes {NODES - nodes}"
            for name, type_name in expected.items():
                assert topics.get(name) == [type_name], (name, topics.get(name))
            print(f"nodes, topics and view after {time.time() - started:.1f} s")

            assert views, "no MarkerArray arrived on the view for a reader with rclpy's default QoS"
            assert best_effort_views, "no MarkerArray arrived on the view for a best-effort reader"
            markers = views[-1].markers
            # view_games: 4 in fmrl_params.yaml; four markers per game (field, paddle, opponent, ball).
            assert len(markers) == 4 * 4 and len({(m.ns, m.id) for m in markers}) == len(markers)
            assert sorted({m.ns for m in markers}) == ["ball", "field", "opponent", "paddle"]
            for m in markers:
                assert m.header.frame_id == "map" and m.action == Marker.ADD
                assert m.type in (Marker.SPHERE, Marker.CUBE, Marker.LINE_STRIP)
                assert all(math.isfinite(v) for v in (m.pose.position.x, m.pose.position.y, m.scale.x))

            # Every client first, so the services of all nodes are discovered together.
            clients = {(node, kind): probe.create_client(srv, f"{node}/{kind}") for node in PARAMETERS
                       for kind, srv in (("get_parameters", GetParameters), ("set_parameters", SetParameters))}

            def call(node, kind, request):
                client = clients[(node, kind)]
                assert client.wait_for_service(timeout_sec=15), f"{node}/{kind}"
                future = client.call_async(request)
                rclpy.spin_until_future_complete(probe, future, timeout_sec=10)
                assert future.result() is not None, f"{node}/{kind}: no answer"
                return future.result()

            def value_of(v):
                return {ParameterType.PARAMETER_INTEGER: v.integer_value,
                        ParameterType.PARAMETER_DOUBLE: v.double_value}.get(v.type, ("type", v.type))

            for node, (param, launched, new, live) in PARAMETERS.items():
                shared = node.rsplit("/", 1)[1].startswith(("diagnoser_", "verifier_"))
                names = [param] + (["worker_index", "workers"] if shared else [])
                got = call(node, "get_parameters", GetParameters.Request(names=names)).values
                assert len(got) == len(names) and value_of(got[0]) == launched, (node, got)
                assert type(value_of(got[0])) is type(launched), (node, got[0])
                if shared:  # the launcher's work share: diagnoser_k / verifier_k of 2
                    assert [value_of(v) for v in got[1:]] == [int(node[-1]), 2], (node, got)
                kind = ParameterType.PARAMETER_DOUBLE if isinstance(new, float) else ParameterType.PARAMETER_INTEGER
                value = ParameterValue(type=kind, double_value=new) if isinstance(new, float) else \
                    ParameterValue(type=kind, integer_value=new)
                result = call(node, "set_parameters",
                              SetParameters.Request(parameters=[Parameter(name=param, value=value)]))
                assert len(result.results) == 1 and result.results[0].successful == live, (node, result)
                if not live:
                    assert "read-only" in result.results[0].reason, (node, result)
                again = call(node, "get_parameters", GetParameters.Request(names=[param])).values
                kept = new if live else launched
                assert len(again) == 1 and again[0].type == kind and value_of(again[0]) == kept, (node, again)
            print(f"parameters checked after {time.time() - started:.1f} s")
            probe.destroy_node()
        finally:
            rclpy.shutdown()
        stop_and_check(proc, err, tmp_path)
