#!/usr/bin/env python3
"""Measures how often a young Fast DDS participant (rclpy) misses fmrl nodes that start while it
is still in its first second, against one that has settled. Each trial starts an rclpy probe in
its own process, starts pong_sim and policy_actor after `--delay` seconds, and counts the trial
as a miss when the probe has not listed both nodes after `--wait` seconds.

    .venv/bin/python scripts/fastdds_startup_race.py --trials 40 --delay 0.7 --policy P.fmrlpol

Prints one JSON line: trials, misses, the delays, and each miss's node and topic lists.
Needs the pinned rclpy (scripts/setup-python.sh) and the debug binaries (cargo build)."""
import argparse
import json
import os
import pathlib
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]

PROBE = """
import json, sys, time, rclpy
rclpy.init()
probe = rclpy.create_node("race_probe")
wanted = {("pong_sim", "/ros"), ("policy_actor", "/ros")}
deadline = time.time() + float(sys.argv[1])
while time.time() < deadline and not wanted <= set(probe.get_node_names_and_namespaces()):
    rclpy.spin_once(probe, timeout_sec=0.2)
print(json.dumps({"nodes": sorted(map(list, probe.get_node_names_and_namespaces())),
                  "topics": sorted(n for n, _ in probe.get_topic_names_and_types())}))
probe.destroy_node()
rclpy.shutdown()
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--delay", type=float, default=0.7, help="seconds from starting the probe to starting the nodes")
    ap.add_argument("--wait", type=float, default=30.0, help="seconds the probe looks for both nodes")
    ap.add_argument("--policy", required=True, help="a .fmrlpol file for policy_actor")
    ap.add_argument("--bin-dir", default=str(ROOT / "target" / "debug"))
    ap.add_argument("--domain", type=int, default=120)
    args = ap.parse_args()
    if args.trials < 1 or args.delay < 0 or args.wait <= 0:
        ap.error("--trials must be >= 1, --delay >= 0 and --wait > 0")
    bins = pathlib.Path(args.bin_dir)
    for name in ("pong_sim", "policy_actor"):
        if not (bins / name).exists():
            ap.error(f"{bins / name} not found: run `cargo build --workspace --bins` or pass --bin-dir")
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain))
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    misses = []
    for trial in range(args.trials):
        probe = subprocess.Popen([sys.executable, "-c", PROBE, str(args.wait)], env=env,
                                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        time.sleep(args.delay)
        nodes = [subprocess.Popen([str(bins / "pong_sim"), "--ros-args", "-r", "__ns:=/ros"], env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
                 subprocess.Popen([str(bins / "policy_actor"), "--ros-args", "-r", "__ns:=/ros",
                                   "-r", "states:=/nowhere/states", "-p", f"policy_file:={args.policy}"],
                                  env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
        out, _ = probe.communicate()
        for n in nodes:
            n.terminate()
            n.wait(timeout=10)
        seen = json.loads(out.strip().splitlines()[-1]) if out.strip() else {"nodes": [], "topics": []}
        names = {tuple(n) for n in seen["nodes"]}
        if not {("pong_sim", "/ros"), ("policy_actor", "/ros")} <= names:
            misses.append(dict(trial=trial, **seen))
        print(f"trial {trial + 1}/{args.trials}: {len(misses)} missed so far", file=sys.stderr)
    print(json.dumps({"trials": args.trials, "misses": len(misses), "delay_s": args.delay,
                      "wait_s": args.wait, "missed": misses}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
