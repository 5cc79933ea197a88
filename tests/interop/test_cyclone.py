"""A second, independent DDS implementation (Eclipse Cyclone DDS, PyPI `cyclonedds`) talks to
fmrl's nodes. Its types are built from the .msg files themselves (parsed by rosidl_adapter), with
ROS 2's DDS type names. It decodes every topic pong_sim and policy_actor publish while they play
(every failure event arrives, matching pong_sim's own count), and policy weights it publishes are
accepted by policy_actor, while weights with a NaN are refused with a log line. Samples that do
not decode, on every input topic of every node, are dropped with a log line."""
import json
import os
import pathlib
import subprocess
import time
import types as pytypes
from dataclasses import dataclass

import cyclonedds.idl.types as t
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration
from rosidl_adapter.parser import parse_message_string

from conftest import ROOT, fmrl_bin

PRIMITIVES = {"bool": bool, "uint8": t.uint8, "uint32": t.uint32, "uint64": t.uint64,
              "float32": t.float32, "float64": t.float64, "string": str}


def idl_types():
    """One IdlStruct per .msg file, nested types resolved, named as ROS 2 names them on DDS."""
    specs = {p.stem: parse_message_string("pong_msgs", p.stem, p.read_text())
             for p in (ROOT / "msgs" / "msg").glob("*.msg")}
    built = {}

    def build(name):
        if name in built:
            return built[name]
        fields = {}
        for f in specs[name].fields:
            base = PRIMITIVES.get(f.type.type) or build(f.type.type)
            fields[f.name] = t.sequence[base] if f.type.is_array else base
        cls = pytypes.new_class(name, (IdlStruct,), {"typename": f"pong_msgs::msg::dds_::{name}_"},
                                lambda ns: ns.update({"__annotations__": fields}))
        built[name] = dataclass(cls)
        return built[name]

    for name in specs:
        build(name)
    return built


def node_bin(name):
    return str(pathlib.Path(fmrl_bin()).parent / name)


def test_cyclone_decodes_the_nodes_topics_and_its_weights_reach_the_actor(trained, tmp_path):
    T = idl_types()
    domain = 150 + os.getpid() % 40
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    dp = DomainParticipant(domain)
    lossless = Qos(Policy.Reliability.Reliable(duration(seconds=2)), Policy.History.KeepAll)
    readers = {name: DataReader(dp, Topic(dp, f"rt/cy/{name}", T[type_name], qos=lossless), qos=lossless)
               for name, type_name in [("states", "StateBatch"), ("actions", "ActionBatch"),
                                       ("trajectories", "TrajectoryBatch"), ("failures", "FailureEvent")]}
    latest = Qos(Policy.Reliability.Reliable(duration(seconds=2)), Policy.Durability.TransientLocal,
                 Policy.History.KeepLast(1))
    weights_writer = DataWriter(dp, Topic(dp, "rt/cy/policy_weights", T["PolicyWeights"], qos=latest), qos=latest)

    actor_log = tmp_path / "actor.log"
    with open(actor_log, "w") as log:
        actor = subprocess.Popen([node_bin("policy_actor"), "--ros-args", "-r", "__ns:=/cy", "-p",
                                  f"policy_file:={trained / 'reinforce.fmrlpol'}"], env=env, stderr=log)
    try:
        time.sleep(2.0)  # discovery between the Cyclone participant and the actor
        # Weights from Cyclone: a NaN is refused, a valid policy (the DAgger one) is taken.
        params = weights_message(T, trained / "dagger.fmrlpol", nan=True)
        weights_writer.write(params)
        time.sleep(1.0)
        weights_writer.write(weights_message(T, trained / "dagger.fmrlpol", nan=False))
        time.sleep(1.0)
        sim = subprocess.run([node_bin("pong_sim"), "--ros-args", "-r", "__ns:=/cy", "-p", "serves:=600",
                              "-p", "envs:=32"], env=env, capture_output=True, text=True, timeout=120)
        assert sim.returncode == 0, sim.stderr
        summary = json.loads(sim.stdout)
    finally:
        actor.terminate()
        actor.wait(timeout=10)
    received = {name: [] for name in readers}
    deadline = time.time() + 10
    while time.time() < deadline and len(received["failures"]) < summary["misses"]:
        for name, reader in readers.items():
            received[name].extend(reader.take(1000))
        time.sleep(0.05)
    for name, reader in readers.items():
        received[name].extend(reader.take(100000))
    print({k: len(v) for k, v in received.items()}, summary)

    assert received["states"] and received["actions"] and received["trajectories"]
    for batch in received["states"]:
        assert len(batch.env_ids) == len(batch.states) and batch.id.producer == "/cy/pong_sim"
        assert all(0.0 <= s.ball_x <= 1.0 and 0.05 <= s.paddle_x <= 0.95 for s in batch.states)
    for batch in received["actions"]:
        assert len(batch.actions) == len(batch.env_ids) and set(batch.actions) <= {0, 1, 2}
    # One batch per step that finished serves; each serve once, numbered in order.
    serves = [t for batch in received["trajectories"] for t in batch.trajectories]
    assert all(batch.trajectories for batch in received["trajectories"])
    assert [t.id.sequence for t in serves] == list(range(summary["serves"]))
    for trajectory in serves:
        assert trajectory.outcome in (0, 1, 2) and set(trajectory.actions) <= {0, 1, 2}
    assert len(received["failures"]) == summary["misses"], "every failure event arrives, decoded"
    assert all(f.trajectory.outcome == 1 for f in received["failures"])
    log = actor_log.read_text()
    assert "refusing policy weights" in log and "non-finite" in log, log[-2000:]
    assert "new policy weights" in log, log[-2000:]
    # The actor acted with the Cyclone-published (DAgger) weights: its version is on the actions.
    assert {a.policy_version for a in received["actions"]} == {weights_message(T, trained / "dagger.fmrlpol").version}


def weights_message(T, policy_path, nan=False):
    """A PolicyWeights message for the policy file, built from `fmrl forward`-independent data:
    the policy file's header and raw little-endian floats (format in core/src/policy/file.rs)."""
    import struct
    raw = pathlib.Path(policy_path).read_bytes()
    header_len = struct.unpack_from("<I", raw, 12)[0]
    header = json.loads(raw[16:16 + header_len])
    floats = list(struct.unpack_from(f"<{(len(raw) - 20 - header_len) // 4}f", raw, 16 + header_len))
    sizes = header["layer_sizes"]
    offset, scale, params = floats[:sizes[0]], floats[sizes[0]:2 * sizes[0]], floats[2 * sizes[0]:]
    if nan:
        params = list(params)
        params[3] = float("nan")
    return T["PolicyWeights"](id=T["MessageId"](producer="/cyclone_test", sequence=1 if nan else 2),
                              version=header["version"] + 1000, layer_sizes=sizes, input_offset=offset,
                              input_scale=scale, parameters=params, info_json="{}")


def test_bad_action_batches_are_refused_and_the_simulator_plays_on(trained, tmp_path):
    """Action batches from another DDS implementation that answer a step not asked, name games
    that do not exist or hold an action code that is no action are refused with a log line, and
    bytes that do not decode as an ActionBatch are dropped with one; the simulator then plays
    its serves to the end with a real actor, losing nothing."""
    T = idl_types()
    domain = 190 + os.getpid() % 10
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    dp = DomainParticipant(domain)
    reliable = Qos(Policy.Reliability.Reliable(duration(seconds=2)), Policy.History.KeepLast(64))
    states = DataReader(dp, Topic(dp, "rt/bad/states", T["StateBatch"], qos=reliable), qos=reliable)
    actions = DataWriter(dp, Topic(dp, "rt/bad/actions", T["ActionBatch"], qos=reliable), qos=reliable)
    sim_log = tmp_path / "sim.log"
    with open(sim_log, "w") as log:
        sim = subprocess.Popen([node_bin("pong_sim"), "--ros-args", "-r", "__ns:=/bad", "-p", "serves:=20",
                                "-p", "envs:=4", "-p", "action_timeout_ms:=0"],
                               env=env, stdout=subprocess.PIPE, stderr=log, text=True)
    actor = None
    try:
        batch, deadline = None, time.time() + 20
        while batch is None and time.time() < deadline:
            got = states.take(10)
            batch = got[-1] if got else None
            time.sleep(0.05)
        assert batch is not None, "no state batch reached Cyclone"
        step, envs = batch.batch_step, list(batch.env_ids)

        def answer(batch_step, env_ids, codes, sequence):
            actions.write(T["ActionBatch"](id=T["MessageId"](producer="/cyclone_bad", sequence=sequence),
                                           batch_step=batch_step, policy_version=0, env_ids=env_ids,
                                           actions=codes))
        answer(step + 5, envs, [1] * len(envs), 0)            # a step not asked
        answer(step, [99] + envs[1:], [1] * len(envs), 1)     # a game that does not exist
        answer(step, envs, [7] + [1] * (len(envs) - 1), 2)    # not an action
        # Bytes that do not decode as an ActionBatch: a type of one octet under its DDS name,
        # from a participant of its own.
        @dataclass
        class NotAnActionBatch(IdlStruct, typename="pong_msgs::msg::dds_::ActionBatch_"):
            x: t.uint8
        other = DomainParticipant(domain)
        garbage = DataWriter(other, Topic(other, "rt/bad/actions", NotAnActionBatch, qos=reliable), qos=reliable)
        deadline = time.time() + 10
        while time.time() < deadline and "does not decode" not in sim_log.read_text():
            garbage.write(NotAnActionBatch(x=3))
            time.sleep(0.2)
        while time.time() < deadline and sim_log.read_text().count("refusing") < 3:
            time.sleep(0.1)
        assert sim.poll() is None, "the simulator must keep running"
        actor = subprocess.Popen([node_bin("policy_actor"), "--ros-args", "-r", "__ns:=/bad", "-p",
                                  f"policy_file:={trained / 'dagger.fmrlpol'}"],
                                 env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        out, _ = sim.communicate(timeout=60)
    finally:
        for p in (sim, actor):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
    assert sim.returncode == 0, sim_log.read_text()[-3000:]
    assert json.loads(out)["serves"] == 20, "every serve is played to its end"
    log = sim_log.read_text()
    assert log.count("refusing an action batch that does not answer the current step") >= 2, log[-3000:]
    assert "action code 7" in log, log[-3000:]
    assert "dropping an action batch that does not decode" in log, log[-3000:]


def test_every_node_drops_samples_that_do_not_decode(trained, tmp_path):
    """Every node that takes pipeline input (learner, diagnoser, verifier, policy_actor, recorder)
    gets, on each of its input topics, samples of one octet under the topic's DDS type name
    (from Cyclone, with the topic's durability). Each is dropped with a log line naming what
    could not be read, and every node keeps running and stops cleanly."""
    domain = 180 + os.getpid() % 10
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    ns = "/undecodable"
    logs = {}

    def start(binary, *args):
        logs[binary] = tmp_path / f"{binary}.log"
        return subprocess.Popen([node_bin(binary), "--ros-args", "-r", f"__ns:={ns}", *args], env=env,
                                stdout=subprocess.DEVNULL, stderr=open(logs[binary], "w"))
    nodes = {
        "learner": start("learner", "-p", f"output_dir:={tmp_path / 'learner'}"),
        "diagnoser": start("diagnoser"),
        "verifier": start("verifier"),
        "policy_actor": start("policy_actor", "-p", f"policy_file:={trained / 'dagger.fmrlpol'}"),
        "recorder": start("recorder", "-p", f"output:={tmp_path / 'bag'}", "-p", f"topics:=[{ns}/trajectories]"),
    }
    lossless = Qos(Policy.Reliability.Reliable(duration(seconds=2)), Policy.Durability.TransientLocal,
                   Policy.History.KeepLast(100))
    latest = Qos(Policy.Reliability.Reliable(duration(seconds=2)), Policy.Durability.TransientLocal,
                 Policy.History.KeepLast(1))
    control = Qos(Policy.Reliability.Reliable(duration(seconds=2)), Policy.History.KeepLast(64))
    # topic, type, QoS, and the log line of each node that reads it.
    inputs = [
        ("trajectories", "TrajectoryBatch", lossless, {"learner": "unreadable trajectory", "recorder": "unreadable message"}),
        ("failures", "FailureEvent", lossless, {"learner": "unreadable failure event", "diagnoser": "unreadable failure event"}),
        ("expert_labels", "ExpertLabels", lossless, {"learner": "unreadable expert labels"}),
        ("dataset_edits", "DatasetEdit", lossless, {"learner": "unreadable dataset edit"}),
        ("verification_reports", "VerificationReport", lossless, {"learner": "unreadable verification report"}),
        ("certification_requests", "CertificationRequest", lossless, {"learner": "unreadable certification request"}),
        ("certification_results", "CertificationResult", lossless, {"learner": "unreadable certification result"}),
        ("certification_tasks", "CertificationTask", lossless, {"verifier": "unreadable certification task"}),
        ("counterexamples", "Counterexample", lossless, {"diagnoser": "unreadable counterexample"}),
        ("policy_weights", "PolicyWeights", latest, {n: "unreadable policy weights" for n in ("diagnoser", "verifier", "policy_actor")}),
        ("dataset", "Dataset", latest, {"verifier": "unreadable dataset"}),
        ("pipeline_status", "PipelineStatus", latest, {n: "unreadable pipeline status" for n in ("policy_actor", "verifier")}),
        ("states", "StateBatch", control, {"policy_actor": "unreadable state batch"}),
    ]
    dp = DomainParticipant(domain)
    writers = []
    for topic, type_name, qos, _ in inputs:
        cls = pytypes.new_class(f"Not{type_name}", (IdlStruct,), {"typename": f"pong_msgs::msg::dds_::{type_name}_"},
                                lambda body: body.update({"__annotations__": {"x": t.uint8}}))
        cls = dataclass(cls)
        writers.append((DataWriter(dp, Topic(dp, f"rt{ns}/{topic}", cls, qos=qos), qos=qos), cls))
    try:
        wanted = [(node, line) for _, _, _, readers in inputs for node, line in readers.items()]
        deadline = time.time() + 40
        missing = wanted
        while time.time() < deadline and missing:
            for w, cls in writers:
                w.write(cls(x=3))
            time.sleep(0.3)
            missing = [(n, l) for n, l in wanted if l not in logs[n].read_text()]
        assert not missing, f"no log line for {missing}"
        for name, p in nodes.items():
            assert p.poll() is None, f"{name} stopped: {logs[name].read_text()[-2000:]}"
    finally:
        for p in nodes.values():
            if p.poll() is None:
                p.terminate()
    for name, p in nodes.items():
        assert p.wait(timeout=15) == 0, f"{name} did not stop cleanly: {logs[name].read_text()[-2000:]}"
        assert "panicked" not in logs[name].read_text()
