"""The ros2 launch file fmrl writes (`fmrl launch --emit-launch-file`) holds the plan `fmrl launch`
runs: the same processes, names, namespaces, parameters and remaps (its PLAN, read with Python's
own parser, equals `fmrl launch --dry-run`). Its description, built with small stand-ins for
ROS 2's `launch` package (PyPI has no wheel of it), starts every node with FMRL_INCARNATION 0
and the recorder first; a node that dies starts again with the next incarnation, up to
MAX_RESTARTS; a node that finishes is not restarted; the learner's exit shuts the launch down.
Written with a keystore, it starts every node with DDS Security's variables, in its own enclave,
and the keystore holds each node's checked enclave. The checked-in launch_scripts/fmrl.launch.py
is the generated one."""
import ast
import importlib.util
import subprocess
import sys
import types

from conftest import ROOT, fmrl_bin


def run_fmrl(*args):
    done = subprocess.run([fmrl_bin(), "--quiet", *args], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return done.stdout


def literal(tree, name):
    for node in tree.body:
        if isinstance(node, ast.Assign) and [t.id for t in node.targets] == [name]:
            return ast.literal_eval(node.value)
    raise AssertionError(f"{name} is not assigned")


class Recorded:
    """Stands in for a `launch` class: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def stand_ins():
    """Modules `launch`, `launch.actions`, `launch.event_handlers` and `launch.events`."""
    names = {
        "launch": ["LaunchDescription"],
        "launch.actions": ["DeclareLaunchArgument", "EmitEvent", "ExecuteProcess", "LogInfo",
                           "OpaqueFunction", "RegisterEventHandler"],
        "launch.event_handlers": ["OnProcessExit"],
        "launch.events": ["Shutdown"],
    }
    modules = {}
    for module, classes in names.items():
        m = types.ModuleType(module)
        for c in classes:
            setattr(m, c, type(c, (Recorded,), {}))
        modules[module] = m
    return modules


def load(path, modules, monkeypatch):
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("fmrl_launch", path)
    launch_file = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(launch_file)
    return launch_file


def test_the_launch_file_holds_the_plan_and_the_restart_rules(tmp_path, monkeypatch):
    args = ["launch", "--pairs", "2", "--verifiers", "3", "--set", "verifier:eta=0.02", "--max-restarts", "2"]
    path = tmp_path / "fmrl.launch.py"
    run_fmrl(*args, "--emit-launch-file", str(path))
    import json
    plan = json.loads(run_fmrl(*args, "--dry-run"))
    tree = ast.parse(path.read_text())
    assert literal(tree, "PLAN") == [(p["node"], p["binary"], p["args"]) for p in plan["processes"]]
    assert literal(tree, "MAX_RESTARTS") == plan["max_restarts"] == 2
    assert literal(tree, "FINAL") == "/fmrl/learner"
    assert any("eta:=0.02" in a for p in plan["processes"] if p["binary"] == "verifier" for a in p["args"])

    modules = stand_ins()
    launch_file = load(path, modules, monkeypatch)
    description = launch_file.generate_launch_description()
    declared, opaque = description.args[0]
    assert declared.args == ("bin_dir",)
    context = types.SimpleNamespace(launch_configurations={"bin_dir": "/opt/fmrl/bin"})
    actions = opaque.kwargs["function"](context)
    processes = actions[0::2]
    handlers = actions[1::2]
    assert [p.kwargs["name"] for p in processes] == [p["node"] for p in plan["processes"]]
    assert processes[0].kwargs["name"] == "/fmrl/recorder", "the recorder starts first"
    for process, planned in zip(processes, plan["processes"]):
        assert process.kwargs["cmd"] == [f"/opt/fmrl/bin/{planned['binary']}"] + planned["args"]
        assert process.kwargs["additional_env"] == {"FMRL_INCARNATION": "0"}
        assert "respawn" not in process.kwargs, "restarts are the exit handler's, not launch's respawn"

    def exit_of(index, returncode):
        handler = handlers[index].args[0]
        assert handler.kwargs["target_action"] is processes[index]
        return handler.kwargs["on_exit"](types.SimpleNamespace(returncode=returncode), context)

    kind = lambda actions: [type(a).__name__ for a in actions]
    verifier = next(i for i, p in enumerate(processes) if p.kwargs["name"] == "/fmrl/verifier_1")
    # Died: started again, as its next incarnation, with the same command.
    again = exit_of(verifier, -9)
    assert kind(again) == ["ExecuteProcess", "RegisterEventHandler"]
    assert again[0].kwargs["additional_env"] == {"FMRL_INCARNATION": "1"}
    assert again[0].kwargs["cmd"] == processes[verifier].kwargs["cmd"]
    # Died more than MAX_RESTARTS times: the launch gives up.
    second = again[1].args[0].kwargs["on_exit"](types.SimpleNamespace(returncode=1), context)
    third = second[1].args[0].kwargs["on_exit"](types.SimpleNamespace(returncode=1), context)
    assert second[0].kwargs["additional_env"] == {"FMRL_INCARNATION": "2"}
    assert kind(third) == ["EmitEvent"] and type(third[0].kwargs["event"]).__name__ == "Shutdown"
    # Finished: left alone.
    assert kind(exit_of(verifier, 0)) == ["LogInfo"]
    # The learner's exit, whatever its code, ends the launch.
    learner = next(i for i, p in enumerate(processes) if p.kwargs["name"] == "/fmrl/learner")
    for code in (0, 1):
        ended = exit_of(learner, code)
        assert kind(ended) == ["EmitEvent"] and type(ended[0].kwargs["event"]).__name__ == "Shutdown"


def test_the_checked_in_launch_file_is_the_generated_one():
    generated = run_fmrl("launch", "--emit-launch-file", "-")
    checked_in = (ROOT / "launch_scripts" / "fmrl.launch.py").read_text()
    assert checked_in == generated, "launch_scripts/fmrl.launch.py is stale: fmrl launch --emit-launch-file launch_scripts/fmrl.launch.py"


def test_a_launch_file_with_a_keystore_runs_every_node_secured_in_its_enclave(tmp_path, monkeypatch):
    keystore = tmp_path / "keys"
    path = tmp_path / "fmrl.launch.py"
    run_fmrl("launch", "--keystore", str(keystore), "--domain-id", "7", "--emit-launch-file", str(path))
    security = {"ROS_SECURITY_ENABLE": "true", "ROS_SECURITY_STRATEGY": "Enforce",
                "ROS_SECURITY_KEYSTORE": str(keystore)}
    assert literal(ast.parse(path.read_text()), "SECURITY") == security
    launch_file = load(path, stand_ins(), monkeypatch)
    context = types.SimpleNamespace(launch_configurations={"bin_dir": "bin"})
    opaque = launch_file.generate_launch_description().args[0][1]
    processes = opaque.kwargs["function"](context)[0::2]
    assert processes
    for process in processes:
        node = process.kwargs["name"]
        assert process.kwargs["additional_env"] == {"FMRL_INCARNATION": "0", **security}
        cmd = process.kwargs["cmd"]
        assert cmd[cmd.index("-e") + 1] == node, f"{node} runs in its own enclave"
        # The keystore was made ready for it: its enclave passes the checks the node makes.
        import json
        check = json.loads(run_fmrl("security", "check", str(keystore), node, "--json"))
        assert check["enclave"] == node
