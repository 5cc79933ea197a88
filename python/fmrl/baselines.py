"""`python -m fmrl.baselines`: PPO and DQN from stable-baselines3 on `fmrl.PongEnv`, measured
as fmrl measures its own learners: held-out misses (the serves `fmrl eval` plays) against
environment steps, and the closed-loop certificate of the best policy each reaches.

`fmrl experiment baselines` runs this with the interpreter of `.venv-baselines`
(`scripts/setup-baselines.sh` installs the pinned learning libraries there) and renders the
results into docs/RESULTS.md beside REINFORCE and DAgger. Each algorithm first runs a small
sweep of settings (the library's defaults and the RL Zoo's tuned settings for a task of this
size) at a short budget; the setting with the fewest held-out misses then runs to the full
budget. Policies are ReLU networks of fmrl's width, so fmrl can certify them; each checkpoint
is copied out of PyTorch into an `fmrl.Policy` (checked against PyTorch's own greedy actions)
and evaluated by fmrl's forward pass. Observations are normalised as fmrl's own policies
normalise them, so the network fmrl evaluates computes what PyTorch was trained on.

Writes one JSON file (`--out`); the `.fmrlpol` of each algorithm's best policy and its
certificate go beside it (certificates run to tens of megabytes: git ignores them in docs/)."""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np

import fmrl

HIDDEN = [32, 32]

# The settings swept per algorithm: the library's defaults, and the RL Zoo's tuned settings
# for CartPole-v1 (rl-baselines3-zoo hyperparams/ppo.yml and dqn.yml), a discrete task with
# episodes of Pong's length. Networks are fmrl's width with ReLU in both.
SETTINGS: dict[str, dict[str, dict[str, Any]]] = {
    "PPO": {
        "sb3 defaults": {"n_envs": 8},
        "rl-zoo CartPole": {"n_envs": 8, "n_steps": 32, "batch_size": 256, "gae_lambda": 0.8, "gamma": 0.98,
                            "n_epochs": 20, "ent_coef": 0.0, "learning_rate": ("linear", 1e-3),
                            "clip_range": ("linear", 0.2)},
    },
    "DQN": {
        "sb3 defaults": {"n_envs": 1},
        "rl-zoo CartPole": {"n_envs": 1, "learning_rate": 2.3e-3, "batch_size": 64, "buffer_size": 100_000,
                            "learning_starts": 1000, "gamma": 0.99, "target_update_interval": 10,
                            "train_freq": 256, "gradient_steps": 128, "exploration_fraction": 0.16,
                            "exploration_final_eps": 0.04},
    },
}


class Normalized(gym.ObservationWrapper):
    """`(obs - offset) * scale` in float32: the input normalisation of fmrl's policies."""

    def __init__(self, env: gym.Env, offset: np.ndarray, scale: np.ndarray):
        super().__init__(env)
        self.offset, self.scale = offset, scale
        space = env.observation_space
        ends = np.sort(np.stack([(space.low - offset) * scale, (space.high - offset) * scale]), axis=0)
        self.observation_space = gym.spaces.Box(ends[0], ends[1], dtype=np.float32)

    def observation(self, obs):
        return (obs - self.offset) * self.scale


def normaliser() -> tuple[np.ndarray, np.ndarray]:
    offset, scale = fmrl.observation_normalizer()
    return np.array(offset, dtype=np.float32), np.array(scale, dtype=np.float32)


def schedule(value):
    if isinstance(value, (tuple, list)) and value[0] == "linear":
        start = float(value[1])
        return lambda progress: progress * start
    return value


def checkpoints(budget: int) -> list[int]:
    """1, 2 and 5 times the powers of ten from 10^4 up to the budget, and the budget."""
    points = [m * 10**e for e in range(4, 10) for m in (1, 2, 5) if m * 10**e < budget]
    return points + [budget]


def extract(model, algorithm: str, offset, scale) -> fmrl.Policy:
    """The greedy network of `model` as an fmrl policy: PPO's policy network and action head,
    DQN's Q network; Linear layers with ReLU between them."""
    import torch

    if algorithm == "PPO":
        modules = list(model.policy.mlp_extractor.policy_net) + [model.policy.action_net]
    else:
        modules = list(model.q_net.q_net)
    linears = [m for m in modules if isinstance(m, torch.nn.Linear)]
    others = [m for m in modules if not isinstance(m, (torch.nn.Linear, torch.nn.ReLU))]
    if others or len(linears) != len(HIDDEN) + 1:
        raise RuntimeError(f"not a ReLU network of widths {HIDDEN}: {modules}")
    weights = [l.weight.detach().cpu().numpy().astype(np.float32) for l in linears]
    biases = [l.bias.detach().cpu().numpy().astype(np.float32) for l in linears]
    return fmrl.Policy.from_layers(weights, biases, [float(v) for v in offset], [float(v) for v in scale])


def agreement(model, policy: fmrl.Policy, offset, scale, rng) -> float:
    """Fraction of 10,000 states of the observation box on which fmrl's copy acts as PyTorch's
    model does (only near-ties may differ: the two sum in different orders)."""
    space = fmrl.PongEnv().observation_space
    states = (space.low + (space.high - space.low) * rng.random((10_000, 5))).astype(np.float32)
    theirs, _ = model.predict((states - offset) * scale, deterministic=True)
    return float(np.mean(policy.act(states) == theirs))


def train(job: dict) -> dict:
    """One training run: `job` names the algorithm, setting, budget, seed and output paths."""
    import torch
    from stable_baselines3 import DQN, PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)
    algorithm, setting, budget, seed = job["algorithm"], job["setting"], job["budget"], job["seed"]
    params = dict(SETTINGS[algorithm][setting])
    n_envs = params.pop("n_envs")
    params = {k: schedule(v) for k, v in params.items()}
    offset, scale = normaliser()
    env = make_vec_env(lambda: Normalized(fmrl.PongEnv(), offset, scale), n_envs=n_envs, seed=seed)
    arch = dict(net_arch=HIDDEN, activation_fn=torch.nn.ReLU)
    if algorithm == "PPO":
        arch["net_arch"] = dict(pi=HIDDEN, vf=HIDDEN)
        model = PPO("MlpPolicy", env, seed=seed, policy_kwargs=arch, device="cpu", **params)
    else:
        model = DQN("MlpPolicy", env, seed=seed, policy_kwargs=arch, device="cpu", **params)
    rng = np.random.default_rng(seed)
    curve: list[dict] = []
    best: dict | None = None
    started = time.time()
    marks = checkpoints(budget)

    def measure():
        nonlocal best
        policy = extract(model, algorithm, offset, scale)
        report = fmrl.evaluate(policy, serves=job["held_out_serves"])
        point = {"env_steps": int(model.num_timesteps), "misses": report["misses"], "miss_rate": report["miss_rate"],
                 "seconds": time.time() - started, "torch_agreement": agreement(model, policy, offset, scale, rng)}
        curve.append(point)
        if best is None or point["misses"] <= best["misses"]:
            best = point
            if job.get("policy_out"):
                fmrl.save_policy(policy, job["policy_out"])

    class Checkpoints(BaseCallback):
        def _on_step(self) -> bool:
            while marks and self.num_timesteps >= marks[0]:
                marks.pop(0)
                measure()
            return True

    model.learn(total_timesteps=budget, callback=Checkpoints())
    if not curve or curve[-1]["env_steps"] != model.num_timesteps:
        measure()
    return {"algorithm": algorithm, "setting": setting, "budget": budget, "seed": seed, "curve": curve,
            "best": best, "seconds": time.time() - started, "policy": job.get("policy_out")}


def run_jobs(jobs: list[dict], workers: int) -> list[dict]:
    if workers <= 1 or len(jobs) <= 1:
        return [train(j) for j in jobs]
    with multiprocessing.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
        return pool.map(train, jobs)


def versions() -> dict:
    import stable_baselines3
    import torch

    return {"python": platform.python_version(), "torch": torch.__version__,
            "stable-baselines3": stable_baselines3.__version__, "gymnasium": gym.__version__,
            "numpy": np.__version__}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="the JSON results file; policies and certificates go beside it")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sweep-budget", type=int, default=200_000, help="environment steps per sweep run")
    p.add_argument("--ppo-budget", type=int, default=3_000_000, help="environment steps of PPO's full run")
    p.add_argument("--dqn-budget", type=int, default=1_000_000, help="environment steps of DQN's full run")
    p.add_argument("--held-out-serves", type=int, default=10_000)
    p.add_argument("--certify-seconds", type=float, default=120.0, help="certifier budget per best policy")
    p.add_argument("--workers", type=int, default=2, help="training runs at once (one thread each)")
    a = p.parse_args(argv)
    for name in ("sweep_budget", "ppo_budget", "dqn_budget", "held_out_serves", "workers"):
        if getattr(a, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be at least 1")
    if not a.certify_seconds > 0:
        p.error("--certify-seconds must be positive")
    out_dir = os.path.dirname(a.out) or "."  # relative paths stay relative in the results
    os.makedirs(out_dir, exist_ok=True)
    started = time.time()

    sweep = run_jobs([{"algorithm": alg, "setting": s, "budget": a.sweep_budget, "seed": a.seed,
                       "held_out_serves": a.held_out_serves} for alg in SETTINGS for s in SETTINGS[alg]], a.workers)
    chosen = {}
    for alg in SETTINGS:
        runs = [r for r in sweep if r["algorithm"] == alg]
        # Fewest misses at the sweep budget; on a tie, the one that got there in fewer steps.
        chosen[alg] = min(runs, key=lambda r: (r["best"]["misses"], r["best"]["env_steps"]))["setting"]
    budgets = {"PPO": a.ppo_budget, "DQN": a.dqn_budget}
    full = run_jobs([{"algorithm": alg, "setting": chosen[alg], "budget": budgets[alg], "seed": a.seed,
                      "held_out_serves": a.held_out_serves,
                      "policy_out": os.path.join(out_dir, f"{alg.lower()}.fmrlpol")} for alg in SETTINGS], a.workers)
    for run in full:
        cert = os.path.join(out_dir, f"{run['algorithm'].lower()}.cert.jsonl")
        summary = fmrl.certify(run["policy"], time_limit=a.certify_seconds, threads=a.workers, out=cert)
        summary.pop("failing_serves", None)
        run["certificate"] = {"file": cert, **summary}
        run["checker"] = fmrl.check_certificate(cert, run["policy"])
    result = {
        "command": "python -m fmrl.baselines " + " ".join(sys.argv[1:] if argv is None else argv),
        "versions": versions(), "seed": a.seed, "held_out_serves": a.held_out_serves,
        "held_out_seed": fmrl.HELD_OUT_SEED, "hidden": HIDDEN,
        "settings": {alg: {name: {k: (list(v) if isinstance(v, tuple) else v) for k, v in setting.items()}
                           for name, setting in by_name.items()} for alg, by_name in SETTINGS.items()},
        "sweep": [{k: r[k] for k in ("algorithm", "setting", "budget", "best", "seconds")} for r in sweep],
        "chosen": chosen, "runs": full, "seconds": time.time() - started,
    }
    with open(a.out, "w") as f:
        json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
