"""An intruder on the domain of a secured pipeline (`fmrl launch --keystore`): an unsecured Cyclone
DDS participant (PyPI `cyclonedds`, built without security, types from the .msg files) joins the
domain from the start, reads every pong_msgs topic with best-effort readers (which would match
any writer) and keeps publishing forged ExpertLabels, DatasetEdit, FailureEvent and
PolicyWeights, each marked with its own producer name and a sentinel serve.

Against the same kind of participant on an unsecured pipeline, the same reads decode every
topic and forged weights are taken by the actor (test_cyclone.py). Here:

- it discovers no endpoint of any node and receives no sample of any topic;
- no forged sample reaches a node: the learner's D holds no sentinel pair and none of its
  failures, the secured recorder's bag (read with PyPI `mcap`) holds no message of the
  intruder's, and every policy version in the bag is the learner's;
- every node's log holds RustDDS's refusal of the intruder's participant (its GUID), which is
  where RustDDS accounts for what it rejects: no endpoint of it is ever matched, so none of its
  samples is delivered;
- the secured run itself ends as a plain one does: done, every failure diagnosed once.

The pipeline as a whole does not replay bit for bit (its nodes' timing decides which serves
each version plays), so "the same result as without the intruder" is checked where the
result is determined: a secured simulator/actor pair with an intruder forging newer weights
plays the held-out serves exactly as `fmrl eval` does in process, while a plain pair's actor
takes the forgery."""
import json
import os
import subprocess
import time

from conftest import ROOT, SMALL_PIPELINE, fmrl_bin
from test_cyclone import idl_types
from test_pipeline_interop import CYCLONE_CONFIG

INTRUDER = "/intruder"
SENTINEL_ID = 987_654_321
SENTINEL_STEP = 4242
PAIR_TOPICS = {"states", "actions"}


def pong_topics():
    """Every pong_msgs topic of the pipeline as the launcher names it, with its message type."""
    rows = json.loads(subprocess.run([fmrl_bin(), "interfaces", "--topics", "--json"],
                                     capture_output=True, text=True, check=True).stdout)
    topics = {}
    for row in rows:
        package, kind, name = row["type"].split("/")
        if package == "pong_msgs" and kind == "msg":
            where = "/fmrl/pair_0/" if row["topic"] in PAIR_TOPICS else "/fmrl/"
            topics[where + row["topic"]] = name
    return topics


def forgeries(T):
    """One forged sample of each kind an attacker would want a node to take."""
    mid = lambda seq: T["MessageId"](producer=INTRUDER, sequence=seq)
    state = T["GameState"](ball_x=0.123456789, ball_y=0.05, ball_vx=0.01, ball_vy=-0.02,
                           paddle_x=0.5, opponent_x=0.5, step=SENTINEL_STEP)
    provenance = T["Provenance"](failure_id=SENTINEL_ID, step=SENTINEL_STEP, alternative=2, depth=1,
                                 policy_version=1, source=0)
    label = T["ExpertLabel"](state=state, action=2, provenance=provenance)
    trajectory = T["Trajectory"](id=mid(0), trajectory_id=SENTINEL_ID, has_serve_seed=False, serve_seed=0,
                                 policy_version=1, initial_state=state, actions=[1] * 30, outcome=1)
    return {
        "/fmrl/expert_labels": lambda seq: T["ExpertLabels"](
            id=mid(seq), failure=mid(0), failure_id=SENTINEL_ID, policy_version=1, source=0,
            unavoidable=False, labels=[label] * 8, sim_steps=1, rollouts=1, smt_checks=0, wall_seconds=0.0),
        "/fmrl/dataset_edits": lambda seq: T["DatasetEdit"](
            id=mid(seq), counterexample=mid(0), policy_version=1, kind=0, state=state, reason="forged"),
        "/fmrl/failures": lambda seq: T["FailureEvent"](id=mid(seq), trajectory=trajectory),
        "/fmrl/policy_weights": lambda seq: T["PolicyWeights"](
            id=mid(seq), version=SENTINEL_ID, layer_sizes=[5, 3], input_offset=[0.0] * 5,
            input_scale=[1.0] * 5, parameters=[0.0] * 18, info_json="{}"),
    }


def test_an_unsecured_participant_gets_nothing_and_forges_nothing_into_a_secured_pipeline(tmp_path):
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import Domain, DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    T = idl_types()
    domain = 200 + os.getpid() % 10
    keystore = tmp_path / "keystore"
    subprocess.run([fmrl_bin(), "security", "create-keystore", str(keystore), "--domain-id", str(domain)],
                   check=True, capture_output=True)

    # Multicast for discovery only (test_pipeline_interop.py says why).
    cyclone_domain = Domain(domain, CYCLONE_CONFIG)
    dp = DomainParticipant(domain)
    intruder_prefix = dp.guid.hex[:24]
    listen = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(100))
    # Reliable and transient-local: the offer every reader of every profile accepts.
    forge = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal,
                Policy.History.KeepLast(100))
    topics = {name: Topic(dp, "rt" + name, T[type_name]) for name, type_name in pong_topics().items()}
    readers = {name: DataReader(dp, topic, qos=listen) for name, topic in topics.items()}
    forged = forgeries(T)
    writers = {name: DataWriter(dp, topics[name], qos=forge) for name in forged}
    publications = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)

    out = tmp_path / "run"
    args = [fmrl_bin(), "launch", "--params-file", str(ROOT / "launch_scripts" / "fmrl_params.yaml"),
            "--out", str(out), "--domain-id", str(domain), "--json", "--time-limit-s", "400",
            "--held-out-serves", "1000", "--keystore", str(keystore)]
    for s in SMALL_PIPELINE + ["learner:certify_budget_s=6", "learner:certify_task_s=2"]:
        args += ["--set", s]
    # RustDDS reports the participants it refuses at info, under its secure discovery.
    env = dict(os.environ, RUST_LOG="info,rustdds::discovery::secure_discovery=info")
    with open(tmp_path / "launch.err", "w") as err:
        launch = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=err, env=env, text=True)
    received = {name: 0 for name in readers}
    discovered = set()
    sent = 0
    try:
        while launch.poll() is None:
            for name, writer in writers.items():
                writer.write(forged[name](sent))
            sent += 1
            # Its own forgeries come back to its own readers and builtin topics: not counted.
            for name, reader in readers.items():
                received[name] += sum(1 for m in reader.take(N=1000)
                                      if getattr(getattr(m, "id", None), "producer", None) != INTRUDER)
            for p in publications.take(N=1000):
                if (p.topic_name or "").startswith("rt/fmrl") and p.participant_key != dp.guid:
                    discovered.add(p.topic_name)
            time.sleep(0.25)
        stdout = launch.stdout.read()
    finally:
        if launch.poll() is None:
            launch.kill()
    stderr = (tmp_path / "launch.err").read_text()
    assert launch.returncode == 0, stderr[-3000:]
    summary = json.loads(stdout)
    print({"forged_per_topic": sent, "received": received, "discovered": sorted(discovered)})

    # The run ends as a plain one does.
    assert summary["learner"]["phase"] == "done" and summary["keystore"] == str(keystore)
    report = json.loads((out / "learner" / "report.json").read_text())
    assert report["failures_seen"] > 0 and report["failures_seen"] == report["dagger_totals"]["failures"]
    assert report["answered_twice"] == 0 and INTRUDER not in report["answers_by_producer"]

    # The intruder saw nothing and sent for the whole run.
    assert sent > 40
    assert discovered == set(), "an unauthenticated participant discovered endpoints"
    assert all(n == 0 for n in received.values()), received

    # None of its samples reached a node: not D, not the bag, not the weights.
    dataset = (out / "learner" / "dataset.jsonl").read_text().splitlines()[1:]
    pairs = [json.loads(line) for line in dataset]
    assert pairs and not any(p["state"]["step"] == SENTINEL_STEP or p["provenance"]["failure_id"] == SENTINEL_ID
                             for p in pairs)
    producers, versions, recorded = set(), set(), 0
    for path in sorted((out / "bag").glob("*.mcap")):
        with open(path, "rb") as f:
            for _, channel, _, decoded in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                recorded += 1
                if hasattr(decoded, "id"):
                    producers.add(decoded.id.producer)
                if channel.topic == "/fmrl/policy_weights":
                    versions.add(decoded.version)
                if channel.topic == "/fmrl/trajectories":
                    versions.update(t.policy_version for t in decoded.trajectories)
    assert recorded > 0 and INTRUDER not in producers, producers
    # The actors played only the learner's versions (a trajectory names the version played).
    assert versions and SENTINEL_ID not in versions and "/fmrl/learner" in producers

    # Where RustDDS accounts for it: every node refused the intruder's participant.
    logs = {p.name: p.read_text() for p in (out / "logs").glob("*.log")}
    assert len(logs) == 8, sorted(logs)
    for name, log in logs.items():
        refusals = [line for line in log.splitlines()
                    if "not matching with it" in line and intruder_prefix in line]
        assert refusals, f"{name} did not report refusing the intruder {intruder_prefix}"
    del cyclone_domain


def pair_with_forged_weights(T, trained, tmp_path, domain, keystore):
    """The simulator/actor pair (secured with `keystore`, or plain) playing 300 held-out serves
    with the DAgger policy while an unsecured Cyclone participant keeps publishing the REINFORCE
    policy as newer weights; pong_sim's summary and the actor's log."""
    from cyclonedds.core import Policy, Qos
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration
    from test_cyclone import node_bin, weights_message
    from test_pipeline_interop import cyclone_participant

    _cyclone_domain, dp = cyclone_participant(domain)
    forge = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal,
                Policy.History.KeepLast(1))
    writer = DataWriter(dp, Topic(dp, "rt/fmrl/policy_weights", T["PolicyWeights"]), qos=forge)
    forged = weights_message(T, trained / "reinforce.fmrlpol")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    if keystore:
        env.update(ROS_SECURITY_ENABLE="true", ROS_SECURITY_STRATEGY="Enforce", ROS_SECURITY_KEYSTORE=str(keystore))
    shared = ["-r", "trajectories:=/fmrl/trajectories", "-r", "failures:=/fmrl/failures",
              "-r", "pipeline_status:=/fmrl/pipeline_status", "-r", "policy_weights:=/fmrl/policy_weights"]
    tag = "secured" if keystore else "plain"
    actor_log = tmp_path / f"actor-{tag}.log"
    with open(actor_log, "w") as log:
        actor = subprocess.Popen([node_bin("policy_actor"), "--ros-args", "-r", "__ns:=/fmrl/pair_0", "-e",
                                  "/fmrl/pair_0/policy_actor", "-p",
                                  f"policy_file:={trained / 'dagger.fmrlpol'}", *shared], env=env, stderr=log)
    try:
        deadline = time.time() + 3.0  # the forged weights are on offer while the actor starts
        while time.time() < deadline:
            writer.write(forged)
            time.sleep(0.2)
        sim = subprocess.run([node_bin("pong_sim"), "--ros-args", "-r", "__ns:=/fmrl/pair_0", "-e",
                              "/fmrl/pair_0/pong_sim", "-p", "serves:=300", "-p", "envs:=32", *shared],
                             env=env, capture_output=True, text=True, timeout=120)
        assert sim.returncode == 0, sim.stderr[-3000:]
    finally:
        actor.terminate()
        actor.wait(timeout=10)
    return json.loads(sim.stdout), actor_log.read_text(), forged.version


def test_a_secured_pair_plays_as_without_the_intruder_and_a_plain_one_does_not(trained, tmp_path):
    """The deterministic part of the pipeline, the simulator and actor on held-out serves, with an
    intruder forging newer weights: plain, the actor takes them; secured, the pair plays exactly
    the serves `fmrl eval` plays in process with the actor's own policy, as it would with no
    intruder on the domain."""
    T = idl_types()
    expected = json.loads(subprocess.run([fmrl_bin(), "eval", "--policy", str(trained / "dagger.fmrlpol"),
                                          "--serves", "300", "--json"], capture_output=True, text=True,
                                         check=True).stdout)
    domain = 210 + os.getpid() % 10
    _, plain_log, forged_version = pair_with_forged_weights(T, trained, tmp_path, domain, None)
    assert f"new policy weights version={forged_version}" in plain_log, "the plain actor took the forgery"

    keystore = tmp_path / "keystore"
    for args in (["create-keystore", str(keystore)],
                 ["create-enclave", str(keystore), "/fmrl/pair_0/pong_sim"],
                 ["create-enclave", str(keystore), "/fmrl/pair_0/policy_actor"]):
        subprocess.run([fmrl_bin(), "security", *args, "--domain-id", str(domain)], check=True,
                       capture_output=True)
    summary, secured_log, _ = pair_with_forged_weights(T, trained, tmp_path, domain, keystore)
    assert "DDS Security on" in secured_log
    assert f"version={forged_version}" not in secured_log, "a forged version reached the secured actor"
    assert (summary["serves"], summary["misses"], summary["ticks"]) == \
        (expected["serves"], expected["misses"], expected["steps"])
