"""Bags the pipeline records are ordinary rosbag2 bags: two independent readers — PyPI `mcap`
with `mcap-ros2-support`, and `rosbags` — decode every message of a bag recorded by
`fmrl launch` (a small pipeline run), with the types from the schemas in the bag itself, and
count exactly what the recorder says it wrote; the decoded content is the pipeline's. Every
file names the game its serves were played in (an MCAP metadata record): the learner's."""
import collections
import json
import os
import pathlib
import subprocess

from conftest import SMALL_PIPELINE, fmrl_bin

SMALL = [arg for s in SMALL_PIPELINE + ["verifier:eta=0.05", "learner:eta=0.05", "learner:certify_budget_s=6",
                                       "learner:certify_task_s=2"] for arg in ("--set", s)] + ["--held-out-serves", "1000"]


def test_independent_readers_decode_every_recorded_message(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    out = tmp_path / "run"
    domain = 140 + os.getpid() % 10
    done = subprocess.run([fmrl_bin(), "launch", "--out", str(out), "--domain-id", str(domain), "--json",
                           "--time-limit-s", "300", *SMALL], capture_output=True, text=True, timeout=400)
    assert done.returncode == 0, done.stderr
    bag = pathlib.Path(json.loads(done.stdout)["bag"])
    recorded = json.loads((out / "logs" / "fmrl.recorder.out").read_text().splitlines()[-1])["messages"]
    assert recorded["/fmrl/trajectories"] > 0 and recorded["/fmrl/counterexamples"] > 0, recorded
    assert "metadata.yaml" in os.listdir(bag)

    margin = json.loads((out / "learner" / "report.json").read_text())["config"]["catch_margin"]
    by_mcap = collections.Counter()
    phases = []
    for path in sorted(bag.glob("*.mcap")):
        with open(path, "rb") as f:
            games = [m for m in make_reader(f).iter_metadata() if m.name == "fmrl_game"]
        assert len(games) == 1, path
        assert abs(json.loads(games[0].metadata["pong_config"])["catch_margin"] - margin) < 1e-6, games
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            assert reader.get_header().profile == "ros2"
            for schema, channel, message, decoded in reader.iter_decoded_messages():
                assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
                assert "offered_qos_profiles" in channel.metadata
                by_mcap[channel.topic] += 1
                if channel.topic == "/fmrl/trajectories":
                    assert len(decoded.trajectories) > 0
                    for t in decoded.trajectories:
                        assert t.outcome in (0, 1, 2) and len(t.actions) > 0
                if channel.topic == "/fmrl/pipeline_status":
                    phases.append(decoded.phase)
    assert dict(by_mcap) == recorded
    assert phases[-1] == "done" and "dagger" in phases, phases

    by_rosbags = collections.Counter()
    with AnyReader([bag]) as reader:
        for connection, timestamp, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            by_rosbags[connection.topic] += 1
            if connection.msgtype == "pong_msgs/msg/VerificationReport":
                assert message.worker < message.workers and len(message.query_indices) == message.queries
            if connection.msgtype == "pong_msgs/msg/CertificationResult":
                assert message.boxes and all(len(b.lo) == len(b.hi) == 4 for b in message.boxes)
    assert dict(by_rosbags) == recorded
