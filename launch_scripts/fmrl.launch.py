"""ros2 launch file of the fmrl pipeline, written by `fmrl launch --emit-launch-file` (with
the same options as the run it stands for) from the plan `fmrl launch` runs
(nodes/fmrl/src/commands/launch/launch_file.rs); regenerate it rather than edit it. Run it
from the repository root (the paths in PLAN are relative to it):

    ros2 launch launch_scripts/fmrl.launch.py bin_dir:=target/release

A node that dies is started again with FMRL_INCARNATION one higher, up to MAX_RESTARTS times; a
node that finishes stays finished; the launch shuts down when the learner exits. With SECURITY
set (`--keystore`), every node runs under DDS Security in the enclave its `-e` names.
"""
import os

from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, ExecuteProcess, LogInfo,
                            OpaqueFunction, RegisterEventHandler)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown

# (fully qualified node name, binary, arguments), in start order.
PLAN = [
    ("/fmrl/recorder", "recorder", ["--ros-args", "-r", "__ns:=/fmrl", "-r", "__node:=recorder", "-e", "/fmrl/recorder", "--params-file", "launch_scripts/fmrl_params.yaml", "-p", "output:=bags/ros2-launch/bag", "-p", "pipeline_namespace:=/fmrl", "-p", "pairs:=1"]),
    ("/fmrl/learner", "learner", ["--ros-args", "-r", "__ns:=/fmrl", "-r", "__node:=learner", "-e", "/fmrl/learner", "--params-file", "launch_scripts/fmrl_params.yaml", "-p", "output_dir:=bags/ros2-launch/learner"]),
    ("/fmrl/pair_0/pong_sim", "pong_sim", ["--ros-args", "-r", "__ns:=/fmrl/pair_0", "-r", "__node:=pong_sim", "-e", "/fmrl/pair_0/pong_sim", "--params-file", "launch_scripts/fmrl_params.yaml", "-r", "trajectories:=/fmrl/trajectories", "-r", "failures:=/fmrl/failures", "-r", "pipeline_status:=/fmrl/pipeline_status", "-r", "policy_weights:=/fmrl/policy_weights", "-p", "seed:=1000"]),
    ("/fmrl/pair_0/policy_actor", "policy_actor", ["--ros-args", "-r", "__ns:=/fmrl/pair_0", "-r", "__node:=policy_actor", "-e", "/fmrl/pair_0/policy_actor", "--params-file", "launch_scripts/fmrl_params.yaml", "-r", "trajectories:=/fmrl/trajectories", "-r", "failures:=/fmrl/failures", "-r", "pipeline_status:=/fmrl/pipeline_status", "-r", "policy_weights:=/fmrl/policy_weights", "-p", "seed:=0"]),
    ("/fmrl/diagnoser_0", "diagnoser", ["--ros-args", "-r", "__ns:=/fmrl", "-r", "__node:=diagnoser_0", "-e", "/fmrl/diagnoser_0", "--params-file", "launch_scripts/fmrl_params.yaml", "-p", "worker_index:=0", "-p", "workers:=2"]),
    ("/fmrl/diagnoser_1", "diagnoser", ["--ros-args", "-r", "__ns:=/fmrl", "-r", "__node:=diagnoser_1", "-e", "/fmrl/diagnoser_1", "--params-file", "launch_scripts/fmrl_params.yaml", "-p", "worker_index:=1", "-p", "workers:=2"]),
    ("/fmrl/verifier_0", "verifier", ["--ros-args", "-r", "__ns:=/fmrl", "-r", "__node:=verifier_0", "-e", "/fmrl/verifier_0", "--params-file", "launch_scripts/fmrl_params.yaml", "-p", "worker_index:=0", "-p", "workers:=2"]),
    ("/fmrl/verifier_1", "verifier", ["--ros-args", "-r", "__ns:=/fmrl", "-r", "__node:=verifier_1", "-e", "/fmrl/verifier_1", "--params-file", "launch_scripts/fmrl_params.yaml", "-p", "worker_index:=1", "-p", "workers:=2"]),
]
MAX_RESTARTS = 3
# The node whose exit ends the launch.
FINAL = "/fmrl/learner"
# DDS Security's variables for every node (empty: unsecured, or as the launching shell sets them).
SECURITY = {}


def start(bin_dir, node, binary, args, incarnation):
    """The node's process and the handler of its exit."""
    process = ExecuteProcess(cmd=[os.path.join(bin_dir, binary)] + args, name=node, output="log",
                             additional_env={"FMRL_INCARNATION": str(incarnation), **SECURITY})

    def exited(event, context):
        if node == FINAL:
            return [EmitEvent(event=Shutdown(reason=f"{node} exited with {event.returncode}"))]
        if event.returncode == 0:
            return [LogInfo(msg=f"{node} finished")]
        if incarnation >= MAX_RESTARTS:
            return [EmitEvent(event=Shutdown(reason=f"{node} died {incarnation + 1} times"))]
        return start(bin_dir, node, binary, args, incarnation + 1)

    return [process, RegisterEventHandler(OnProcessExit(target_action=process, on_exit=exited))]


def processes(context):
    bin_dir = context.launch_configurations["bin_dir"]
    return [action for node, binary, args in PLAN for action in start(bin_dir, node, binary, args, 0)]


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument("bin_dir", default_value="target/release"),
                              OpaqueFunction(function=processes)])
