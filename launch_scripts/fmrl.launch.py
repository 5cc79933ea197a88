"""ros2 launch file for ROS 2 users: the same processes, names, remaps and parameters file as
`fmrl launch` (nodes/fmrl/src/commands/launch/plan.rs), each node respawned if it dies.

    ros2 launch launch_scripts/fmrl.launch.py bin_dir:=target/release diagnosers:=2 verifiers:=2

The nodes are plain executables (pure Rust, no colcon package), so they are started with
ExecuteProcess rather than launch_ros's Node. PyPI has no wheel of ROS 2's `launch`, so this file
is not exercised by the test suite; `fmrl launch` is, and the two must stay in step.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, ExecuteProcess

HERE = os.path.dirname(os.path.abspath(__file__))
SHARED_PAIR_TOPICS = ["trajectories", "failures", "pipeline_status", "policy_weights"]


def node(bin_dir, binary, namespace, name, params_file, extra):
    return ExecuteProcess(
        cmd=[os.path.join(bin_dir, binary), "--ros-args", "-r", f"__ns:={namespace}",
             "-r", f"__node:={name}", "--params-file", params_file] + extra,
        name=f"{namespace}/{name}", output="log", respawn=True, respawn_delay=1.0)


def processes(context):
    get = lambda key: context.launch_configurations[key]
    bin_dir, params, ns = get("bin_dir"), get("params_file"), get("namespace")
    out = [node(bin_dir, "learner", ns, "learner", params, ["-p", f"output_dir:={get('output_dir')}"])]
    for i in range(int(get("pairs"))):
        pair = f"{ns}/pair_{i}"
        shared = [a for t in SHARED_PAIR_TOPICS for a in ("-r", f"{t}:={ns}/{t}")]
        out.append(node(bin_dir, "pong_sim", pair, "pong_sim", params, shared + ["-p", f"seed:={1000 + i}"]))
        out.append(node(bin_dir, "policy_actor", pair, "policy_actor", params, shared + ["-p", f"seed:={i}"]))
    for binary, key in [("diagnoser", "diagnosers"), ("verifier", "verifiers")]:
        count = int(get(key))
        for k in range(count):
            out.append(node(bin_dir, binary, ns, f"{binary}_{k}", params,
                            ["-p", f"worker_index:={k}", "-p", f"workers:={count}"]))
    return out


def generate_launch_description():
    defaults = {
        "bin_dir": os.path.join(HERE, "..", "target", "release"),
        "params_file": os.path.join(HERE, "fmrl_params.yaml"),
        "namespace": "/fmrl",
        "output_dir": os.path.join(HERE, "..", "bags", "ros2-launch"),
        "pairs": "1",
        "diagnosers": "2",
        "verifiers": "2",
    }
    return LaunchDescription(
        [DeclareLaunchArgument(k, default_value=v) for k, v in defaults.items()]
        + [OpaqueFunction(function=processes)])
