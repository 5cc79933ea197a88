"""Shared fixtures: the fmrl binary (FMRL_BIN, default target/debug/fmrl) and a trained policy."""
import json
import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def fmrl_bin() -> str:
    path = os.environ.get("FMRL_BIN", str(ROOT / "target" / "debug" / "fmrl"))
    if not pathlib.Path(path).exists():
        pytest.fail(f"fmrl binary {path} not found: run scripts/test.sh (it builds it) or set FMRL_BIN")
    return path


# `fmrl launch --set` settings of a small pipeline run: a short REINFORCE, three DAgger
# iterations, one repair round and one certification (the checks follow one pass through the
# phases; each certification with failing boxes would send DAgger on again).
SMALL_PIPELINE = ["learner:reinforce_steps=200000", "learner:max_iterations=3", "learner:serves_per_iteration=3000",
                  "learner:validation_serves=1000", "learner:repair_rounds=1", "learner:certify_rounds=1"]


# A Fast DDS participant in its first second (its initial announcements) that discovers fmrl
# nodes while they are still creating their endpoints sometimes never reports some of them,
# although it acknowledges their SEDP data (1 run in 10-40 here; 0 in 40 with a participant
# 2.5 s old; docs/RELIABILITY.md). So an rclpy probe joins first and settles, as a running
# `ros2 daemon` would have, and the nodes start under its eyes.
SETTLE_S = 3.0


def rclpy_probe(name: str, domain: int):
    """rclpy (Fast DDS) started on `domain`, and a node `name` of it."""
    import rclpy
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    rclpy.init()
    return rclpy.create_node(name)


def settle(probe):
    """Spins the probe for SETTLE_S, before any node it checks starts."""
    import rclpy
    import time
    settled = time.time() + SETTLE_S
    while time.time() < settled:
        rclpy.spin_once(probe, timeout_sec=0.1)


def stop(probe, procs):
    """Ends the rclpy probe, then each node by SIGTERM, on which it must exit cleanly."""
    import rclpy
    probe.destroy_node()
    rclpy.shutdown()
    for p in procs:
        p.terminate()
        assert p.wait(timeout=10) == 0, "a node must exit cleanly on SIGTERM"


def fmrl(*args: str) -> str:
    done = subprocess.run([fmrl_bin(), "--quiet", "--log-level", "warn", *args], capture_output=True, text=True)
    assert done.returncode == 0, f"fmrl {' '.join(args)} failed: {done.stderr}"
    return done.stdout


@pytest.fixture(scope="session")
def trained(tmp_path_factory):
    """A REINFORCE policy, a DAgger policy repaired from it, and its dataset D."""
    d = tmp_path_factory.mktemp("policies")
    fmrl("train", "reinforce", "--steps", "1000000", "--out", str(d / "reinforce.fmrlpol"), "--eval-serves", "0", "--json")
    fmrl("train", "dagger", "--init", str(d / "reinforce.fmrlpol"), "--out", str(d / "dagger.fmrlpol"),
         "--dataset-out", str(d / "d.jsonl"), "--max-iterations", "4", "--validation-serves", "2000",
         "--eval-serves", "0", "--json")
    return d


def forward(policy: pathlib.Path, inputs, tmp: pathlib.Path):
    path = tmp / "inputs.json"
    path.write_text(json.dumps([[float(v) for v in row] for row in inputs]))
    return json.loads(fmrl("forward", "--policy", str(policy), "--inputs", str(path)))
