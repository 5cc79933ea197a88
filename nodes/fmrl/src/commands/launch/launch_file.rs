//! `fmrl launch --emit-launch-file`: the plan `fmrl launch` runs, as a `ros2 launch` file. The
//! file holds the plan as data (`PLAN`: node, binary and arguments, in start order) and the
//! launcher's rules as code:
//! - a node that dies (non-zero exit) starts again, with `FMRL_INCARNATION` one higher (its
//!   messages then carry a producer name of their own), up to `MAX_RESTARTS` times, after
//!   which the launch shuts down; a node that finishes (exit 0) stays finished;
//! - the launch shuts down when the learner exits, as `fmrl launch` ends with the learner;
//! - the recorder, when the plan has one, starts first;
//! - with a keystore (`--keystore`), every node runs secured under Enforce in the enclave its
//!   `-e` names, as `fmrl launch --keystore` runs it (`SECURITY`: the ROS_SECURITY_* variables).
//!
//! The nodes are plain executables (no colcon package), so they are started with
//! `ExecuteProcess` from the `bin_dir` launch argument.

use std::path::Path;

use super::plan::ProcessSpec;

/// A Python string literal of `text`.
fn py(text: &str) -> String {
    serde_json::to_string(text).unwrap_or_else(|_| "\"\"".into())
}

/// The launch file of `specs`, `max_restarts` restarts per node, secured with `keystore` if
/// given.
pub fn render(specs: &[ProcessSpec], max_restarts: u32, keystore: Option<&Path>) -> String {
    let mut plan = String::new();
    for s in specs {
        let args: Vec<String> = s.args.iter().map(|a| py(a)).collect();
        plan.push_str(&format!(
            "    ({}, {}, [{}]),\n",
            py(&s.node),
            py(s.binary),
            args.join(", ")
        ));
    }
    let final_node = specs
        .iter()
        .find(|s| s.binary == "learner")
        .map_or_else(|| "None".to_string(), |s| py(&s.node));
    let security = match keystore {
        None => "{}".to_string(),
        Some(dir) => {
            let vars = fmrl_node::security::enclave::enforcing(dir);
            let items: Vec<String> =
                vars.iter().map(|(k, v)| format!("{}: {}", py(k), py(v))).collect();
            format!("{{{}}}", items.join(", "))
        }
    };
    TEMPLATE
        .replace("{plan}", plan.trim_end_matches('\n'))
        .replace("{security}", &security)
        .replace("{max_restarts}", &max_restarts.to_string())
        .replace("{final}", &final_node)
}

const TEMPLATE: &str = r#""""ros2 launch file of the fmrl pipeline, written by `fmrl launch --emit-launch-file` (with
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
{plan}
]
MAX_RESTARTS = {max_restarts}
# The node whose exit ends the launch.
FINAL = {final}
# DDS Security's variables for every node (empty: unsecured, or as the launching shell sets them).
SECURITY = {security}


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
"#;
