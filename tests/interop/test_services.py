"""A ROS user reaches the learner's services with the standard std_srvs/srv/Trigger type, from
rclpy (Fast DDS) with no fmrl-specific Python types: `~/write_report` writes report.json and the
checkpoint of the run so far, `~/export_policy` writes the current policy as .fmrlpol and as the
batch-1 ONNX model `fmrl export onnx --batch 1` writes. A call that cannot be carried out answers
success=false with the reason, and the learner keeps running."""
import json
import os
import pathlib
import subprocess

from conftest import fmrl, fmrl_bin, rclpy_probe, settle, stop


def call(probe, service, timeout=30.0):
    """The response of one Trigger call to `service`."""
    import rclpy
    from std_srvs.srv import Trigger

    client = probe.create_client(Trigger, service)
    assert client.wait_for_service(timeout_sec=timeout), f"{service} is not offered"
    future = client.call_async(Trigger.Request())
    rclpy.spin_until_future_complete(probe, future, timeout_sec=timeout)
    assert future.done(), f"{service} did not answer"
    probe.destroy_client(client)
    return future.result()


def learner(tmp_path, name, output_dir, policy):
    """A learner under /svc with no simulator: it publishes its status and waits for serves."""
    binaries = pathlib.Path(fmrl_bin()).parent
    return subprocess.Popen(
        [str(binaries / "learner"), "--ros-args", "-r", "__ns:=/svc", "-r", f"__node:={name}",
         "-p", f"output_dir:={output_dir}", "-p", f"checkpoint_file:={tmp_path / name / 'checkpoint.json'}",
         "-p", f"init_policy:={policy}"],
        env=dict(os.environ), stdout=subprocess.DEVNULL, stderr=open(tmp_path / f"{name}.log", "w"))


def test_rclpy_calls_the_learners_trigger_services(trained, tmp_path):
    probe = rclpy_probe("fmrl_services_probe", 140 + os.getpid() % 30)
    settle(probe)
    out = tmp_path / "run"
    # A run directory whose `exports` is a regular file: no policy can be exported into it.
    blocked = tmp_path / "blocked_run"
    blocked.mkdir()
    (blocked / "exports").write_text("")
    procs = [learner(tmp_path, "learner", out, trained / "dagger.fmrlpol"),
             learner(tmp_path, "blocked", blocked, trained / "dagger.fmrlpol")]
    try:
        report = call(probe, "/svc/learner/write_report")
        assert report.success, report.message
        assert str(out / "report.json") in report.message
        written = json.loads((out / "report.json").read_text())
        assert written["phase"] == "reinforce", "no serve was played: the run is in its first phase"
        assert (tmp_path / "learner" / "checkpoint.json").exists()

        export = call(probe, "/svc/learner/export_policy")
        assert export.success, export.message
        exported = sorted((out / "exports").glob("policy_v*.fmrlpol"))
        assert len(exported) == 1 and str(exported[0]) in export.message
        onnx = exported[0].with_suffix(".onnx")
        assert str(onnx) in export.message
        # The same model `fmrl export onnx --batch 1` writes for the exported policy file ...
        again = tmp_path / "again.onnx"
        fmrl("export", "onnx", "--policy", str(exported[0]), "--out", str(again), "--batch", "1")
        assert onnx.read_bytes() == again.read_bytes()
        # ... and the policy the learner started from.
        states = tmp_path / "states.json"
        states.write_text(json.dumps([[0.1 * i, 0.5, 0.01, -0.02, 0.4] for i in range(10)]))
        assert fmrl("forward", "--policy", str(exported[0]), "--inputs", str(states)) == \
            fmrl("forward", "--policy", str(trained / "dagger.fmrlpol"), "--inputs", str(states))

        refused = call(probe, "/svc/blocked/export_policy")
        assert not refused.success
        assert "cannot create" in refused.message and str(blocked / "exports") in refused.message, \
            refused.message
        assert all(p.poll() is None for p in procs), "a refused call must not end the learner"
    finally:
        stop(probe, procs)
