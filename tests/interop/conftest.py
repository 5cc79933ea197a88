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
