"""`python -m fmrl._bench`: steps/s of `fmrl.make_vector_env(n)` driven from Python, for the
`python` section of `fmrl bench` (which times the Rust batch simulator beside it). Prints one
JSON object."""

import argparse
import json
import sys
import time

import numpy as np

import fmrl


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--window", type=float, default=0.25, help="seconds per timed window")
    p.add_argument("--repeats", type=int, default=7, help="timed windows (the median is reported)")
    a = p.parse_args()
    env = fmrl.make_vector_env(a.envs)
    env.reset(seed=0)
    # Random actions, drawn beforehand as the Rust reference draws its own.
    actions = np.random.default_rng(0).integers(0, 3, (64, a.envs), dtype=np.int64)
    k = 0
    for _ in range(64):
        env.step(actions[k % 64])
        k += 1
    rates = []
    for _ in range(a.repeats):
        started, steps = time.perf_counter(), 0
        while time.perf_counter() - started < a.window:
            env.step(actions[k % 64])
            k += 1
            steps += a.envs
        rates.append(steps / (time.perf_counter() - started))
    rates.sort()
    print(json.dumps({"envs": a.envs, "steps_per_s": rates[len(rates) // 2], "python": sys.version.split()[0],
                      "gymnasium": __import__("gymnasium").__version__}))


if __name__ == "__main__":
    main()
