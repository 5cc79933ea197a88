"""rclpy from the PyPI ROS 2 wheels (Fast DDS) sees fmrl's nodes as ordinary ROS 2 nodes: it
lists them with their namespaces, lists their topics with the pong_msgs types, and gets and sets
a parameter on each through the rcl_interfaces parameter services; a value of the wrong type is
refused and the node keeps its old value and keeps running, and the refusal's log record arrives
on /rosout (unless the node was started with --disable-rosout-logs). The live view's standard types
(visualization_msgs/MarkerArray and what it contains) match the ROS 2 Kilted .msg files of the
PyPI wheels, and an rclpy subscriber decodes the view a Rust node publishes."""
import json
import os
import pathlib
import select
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import ROOT, fmrl_bin, rclpy_probe, settle, stop


def rosout_records(node):
    """The list the rcl_interfaces/msg/Log records on /rosout go into, read with rcl's rosout QoS
    (reliable, transient local)."""
    from rcl_interfaces.msg import Log
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    records = []
    node.create_subscription(Log, "/rosout", records.append,
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                                        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    return records


@pytest.fixture
def probe_then_nodes(trained, tmp_path):
    """An rclpy probe node that has settled, then pong_sim and policy_actor in /ros."""
    probe = rclpy_probe("fmrl_interop_probe", 200 + os.getpid() % 30)
    settle(probe)
    binaries = pathlib.Path(fmrl_bin()).parent
    env = dict(os.environ)
    procs = [
        # No actor answers on this namespace's actions topic, so the simulator waits: it stays up.
        subprocess.Popen([str(binaries / "pong_sim"), "--ros-args", "-r", "__ns:=/ros", "-p", "serves:=10"],
                         env=env, stdout=subprocess.DEVNULL, stderr=open(tmp_path / "pong_sim.log", "w")),
        subprocess.Popen([str(binaries / "policy_actor"), "--ros-args", "-r", "__ns:=/ros", "-r", "states:=/nowhere/states",
                          "-p", f"policy_file:={trained / 'reinforce.fmrlpol'}", "--disable-rosout-logs"],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
    ]
    try:
        yield probe, tmp_path / "pong_sim.log"
    finally:
        stop(probe, procs)


def test_rclpy_lists_nodes_topics_and_reaches_parameters(probe_then_nodes):
    import rclpy
    from rcl_interfaces.msg import Log, Parameter, ParameterEvent, ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters

    probe, log_path = probe_then_nodes
    records = rosout_records(probe)
    events = []
    probe.create_subscription(ParameterEvent, "/parameter_events", events.append, 1000)
    wanted = {("pong_sim", "/ros"), ("policy_actor", "/ros")}
    deadline = time.time() + 30
    while time.time() < deadline and not wanted <= set(probe.get_node_names_and_namespaces()):
        rclpy.spin_once(probe, timeout_sec=0.2)
    assert wanted <= set(probe.get_node_names_and_namespaces())
    expected_topics = {
        "/ros/states": "pong_msgs/msg/StateBatch",
        "/ros/actions": "pong_msgs/msg/ActionBatch",
        "/ros/trajectories": "pong_msgs/msg/TrajectoryBatch",
        "/ros/failures": "pong_msgs/msg/FailureEvent",
        "/ros/policy_weights": "pong_msgs/msg/PolicyWeights",
        "/nowhere/states": "pong_msgs/msg/StateBatch",
    }
    while time.time() < deadline:
        topics = dict((name, types[0]) for name, types in probe.get_topic_names_and_types())
        if all(topics.get(k) == v for k, v in expected_topics.items()):
            break
        rclpy.spin_once(probe, timeout_sec=0.2)
    for name, type_name in expected_topics.items():
        assert topics.get(name) == type_name, (name, topics)

    def call(service_type, name, request):
        client = probe.create_client(service_type, name)
        assert client.wait_for_service(timeout_sec=10), name
        future = client.call_async(request)
        rclpy.spin_until_future_complete(probe, future, timeout_sec=10)
        assert future.result() is not None, name
        return future.result()

    # Live parameters (read again by the node after a change) are set.
    for node, param, new_value in [("/ros/pong_sim", "action_timeout_ms", 12345),
                                   ("/ros/policy_actor", "exploration", "greedy")]:
        got = call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=[param]))
        assert len(got.values) == 1 and got.values[0].type in (ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_STRING)
        if isinstance(new_value, int):
            value = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=new_value)
        else:
            value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=new_value)
        result = call(SetParameters, f"{node}/set_parameters",
                      SetParameters.Request(parameters=[Parameter(name=param, value=value)]))
        assert result.results[0].successful, result
        again = call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=[param])).values[0]
        assert (again.integer_value if isinstance(new_value, int) else again.string_value) == new_value
    # The change is announced on /parameter_events under the node's name.
    deadline = time.time() + 10
    while time.time() < deadline and not any(e.node == "/ros/pong_sim" for e in events):
        rclpy.spin_once(probe, timeout_sec=0.2)
    changed = [(p.name, p.value.integer_value) for e in events if e.node == "/ros/pong_sim"
               for p in e.changed_parameters]
    assert changed == [("action_timeout_ms", 12345)], changed
    # A parameter read once at start refuses a new value with the reason, rather than keep it
    # and ignore it.
    other = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="/tmp/other.fmrlpol")
    refused = call(SetParameters, "/ros/policy_actor/set_parameters",
                   SetParameters.Request(parameters=[Parameter(name="policy_file", value=other)]))
    assert not refused.results[0].successful and "read-only" in refused.results[0].reason, refused
    # Descriptions, read-only flags, accepted values and ranges, as `ros2 param describe` shows.
    described = call(DescribeParameters, "/ros/pong_sim/describe_parameters",
                     DescribeParameters.Request(names=["envs", "view_hz", "stream", "use_sim_time", "nope"]))
    envs, view_hz, stream, sim_time, nope = described.descriptors
    assert envs.description == "games stepped per batch" and envs.read_only, envs
    assert envs.type == ParameterType.PARAMETER_INTEGER and envs.integer_range[0].from_value == 1, envs
    assert not view_hz.read_only and view_hz.floating_point_range[0].from_value == 0.0, view_hz
    assert "evaluation" in stream.additional_constraints and stream.read_only, stream
    assert sim_time.type == ParameterType.PARAMETER_BOOL, sim_time
    assert nope.type == ParameterType.PARAMETER_NOT_SET, nope
    listed = call(ListParameters, "/ros/pong_sim/list_parameters", ListParameters.Request()).result.names
    assert {"envs", "view_hz", "view_games", "use_sim_time"} <= set(listed), listed
    # A value of the wrong type is refused, and the node answers on.
    wrong = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="many")
    refused = call(SetParameters, "/ros/pong_sim/set_parameters",
                   SetParameters.Request(parameters=[Parameter(name="envs", value=wrong)]))
    assert not refused.results[0].successful and "type" in refused.results[0].reason.lower(), refused
    # So is a value of the right type outside the parameter's range, with a log line.
    negative = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=-5)
    refused = call(SetParameters, "/ros/pong_sim/set_parameters",
                   SetParameters.Request(parameters=[Parameter(name="envs", value=negative)]))
    assert not refused.results[0].successful and ">= 1" in refused.results[0].reason, refused
    still = call(GetParameters, "/ros/pong_sim/get_parameters", GetParameters.Request(names=["envs"])).values[0]
    assert still.type == ParameterType.PARAMETER_INTEGER and still.integer_value == 64
    log = log_path.read_text()
    assert log.count("refusing a parameter value") == 2 and 'parameter="envs"' in log, log
    assert 'parameter set parameter="action_timeout_ms" value=12345' in log, log

    # The same two records on /rosout, as rcl_interfaces/msg/Log under the node's logger name.
    deadline = time.time() + 10
    refusals = []
    while time.time() < deadline and len(refusals) < 2:
        rclpy.spin_once(probe, timeout_sec=0.2)
        refusals = [r for r in records if "refusing a parameter value" in r.msg]
    assert len(refusals) == 2, [(r.name, r.msg) for r in records]
    for r in refusals:
        assert r.name == "ros.pong_sim" and r.level == Log.WARN, r
        assert 'parameter=envs' in r.msg or 'parameter="envs"' in r.msg, r.msg
        assert r.file.endswith(".rs") and r.line > 0 and r.function, r
        assert abs(r.stamp.sec - time.time()) < 60, r.stamp
    # pong_sim writes /rosout; policy_actor, started with --disable-rosout-logs, does not.
    writers = {(w.node_namespace, w.node_name) for w in probe.get_publishers_info_by_topic("/rosout")}
    assert ("/ros", "pong_sim") in writers and ("/ros", "policy_actor") not in writers, writers


def test_a_live_parameter_takes_effect_while_the_node_runs(trained, tmp_path):
    """pong_sim reads its live parameters again after a change: view_games set through the
    parameter service changes the very next frames of the view, while the pair plays on. Started
    with use_sim_time:=true, it stamps the view, its /parameter_events and its /rosout records with
    the time rclpy publishes on /clock, and the view's frame id is its parameter."""
    import rclpy
    from builtin_interfaces.msg import Time
    from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rosgraph_msgs.msg import Clock
    from visualization_msgs.msg import MarkerArray

    probe = rclpy_probe("fmrl_live_probe", 170 + os.getpid() % 10)
    frames = []
    probe.create_subscription(MarkerArray, "/live/view", frames.append, 10)
    events = []
    probe.create_subscription(ParameterEvent, "/parameter_events", events.append, 10)
    records = rosout_records(probe)
    clock = probe.create_publisher(Clock, "/clock", 10)
    settle(probe)
    binaries = pathlib.Path(fmrl_bin()).parent
    log = tmp_path / "pong_sim.log"
    procs = [
        subprocess.Popen([str(binaries / "pong_sim"), "--ros-args", "-r", "__ns:=/live", "-p", "view_hz:=20.0",
                          "-p", "use_sim_time:=true", "-p", "view_frame_id:=pong"],
                         stdout=subprocess.DEVNULL, stderr=open(log, "w")),
        subprocess.Popen([str(binaries / "policy_actor"), "--ros-args", "-r", "__ns:=/live",
                          "-p", f"policy_file:={trained / 'reinforce.fmrlpol'}"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
    ]
    try:
        def frame_with(markers):
            deadline = time.time() + 30
            while time.time() < deadline:
                clock.publish(Clock(clock=Time(sec=1234, nanosec=5)))
                rclpy.spin_once(probe, timeout_sec=0.1)
                if any(len(f.markers) == markers and f.markers[0].header.stamp.sec == 1234 for f in frames):
                    return True
                assert all(p.poll() is None for p in procs), log.read_text()
            return False

        # Four markers per game shown; four games by default.
        assert frame_with(16), f"no frame of four games: {log.read_text()}"
        client = probe.create_client(SetParameters, "/live/pong_sim/set_parameters")
        assert client.wait_for_service(timeout_sec=10)
        two = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=2)
        future = client.call_async(SetParameters.Request(parameters=[Parameter(name="view_games", value=two)]))
        rclpy.spin_until_future_complete(probe, future, timeout_sec=10)
        assert future.result().results[0].successful, future.result()
        frames.clear()
        assert frame_with(8), f"no frame of two games after the change: {[len(f.markers) for f in frames]}"
        assert {m.header.frame_id for f in frames for m in f.markers} == {"pong"}
        change = [e for e in events if e.node == "/live/pong_sim"]
        assert [p.name for e in change for p in e.changed_parameters] == ["view_games"], events
        assert (change[0].stamp.sec, change[0].stamp.nanosec) == (1234, 5), "stamped by /clock"
        set_record = [r for r in records if r.name == "live.pong_sim" and "parameter set" in r.msg]
        assert set_record, [r.msg for r in records]
        assert (set_record[0].stamp.sec, set_record[0].stamp.nanosec) == (1234, 5), "stamped by /clock"
    finally:
        stop(probe, procs)


def view_publisher() -> str:
    """The view_publisher example of fmrl-node, beside the fmrl binary (FMRL_BIN)."""
    fmrl = pathlib.Path(os.environ.get("FMRL_BIN", str(ROOT / "target" / "debug" / "fmrl")))
    path = fmrl.parent / "examples" / "view_publisher"
    if not path.exists():
        pytest.fail(f"{path} not found: run `cargo build --workspace --examples` (scripts/test.sh does)")
    return str(path)


def msg_type(t):
    """A field type as the Rust schema writes it: primitives bare, nested types as pkg/Type."""
    assert not t.is_upper_bound and (not t.is_array or t.array_size is None), "only unbounded arrays are used"
    base = t.type if t.is_primitive_type() else f"{t.pkg_name}/{t.type}"
    return base + ("[]" if t.is_array else "")


def test_view_types_match_the_kilted_msg_files():
    from rosidl_adapter.parser import parse_message_string

    done = subprocess.run([view_publisher(), "--schema"], capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr
    rust = json.loads(done.stdout)
    names = [f"{m['package']}/{m['name']}" for m in rust]
    assert "visualization_msgs/MarkerArray" in names and "visualization_msgs/Marker" in names
    for m in rust:
        path = pathlib.Path(sys.prefix) / "share" / m["package"] / "msg" / f"{m['name']}.msg"
        assert path.exists(), f"{path}: the wheel ros-{m['package'].replace('_', '-')} is not installed"
        spec = parse_message_string(m["package"], m["name"], path.read_text())
        assert [(f.name, msg_type(f.type)) for f in spec.fields] == \
            [(f["name"], f["ros_type"]) for f in m["fields"]], m["name"]
        assert [(c.name, c.type, str(c.value)) for c in spec.constants] == \
            [(c["name"], c["ros_type"], c["value"]) for c in m["constants"]], m["name"]
        # Every nested type is described too, so the whole MarkerArray tree is checked.
        for f in spec.fields:
            if not f.type.is_primitive_type():
                assert f"{f.type.pkg_name}/{f.type.type}" in names, (m["name"], f.name)


def test_rclpy_receives_the_marker_array_view(tmp_path, monkeypatch):
    import rclpy
    from visualization_msgs.msg import Marker, MarkerArray

    domain = 190 + os.getpid() % 10
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("RMW_IMPLEMENTATION", os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"))
    log = tmp_path / "view_publisher.log"
    with open(log, "w") as err:
        # The root namespace, as RViz users run it: the topic must be /view (not //view).
        # Its records go to /rosout only.
        proc = subprocess.Popen([view_publisher(), "--games", "3", "--ros-args", "--disable-stdout-logs"],
                                stdout=subprocess.PIPE, stderr=err, text=True, env=dict(os.environ))
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 30)
        assert ready, f"view_publisher printed no games: {log.read_text()}"
        shown = json.loads(proc.stdout.readline())
        states, width, height = shown["states"], shown["config"]["width"], shown["config"]["height"]
        assert len(states) == 3

        rclpy.init()
        try:
            node = rclpy.create_node("fmrl_view_probe")
            records = rosout_records(node)
            # rclpy's default QoS, as RViz's displays subscribe: reliable, volatile, keep last 10.
            received = []
            node.create_subscription(MarkerArray, "/view", received.append, 10)
            deadline = time.time() + 30
            while time.time() < deadline and not (received and records):
                rclpy.spin_once(node, timeout_sec=0.2)
            assert received, f"no MarkerArray arrived on /view: {log.read_text()}"
            assert any(r.name == "view_publisher" for r in records), [(r.name, r.msg) for r in records]
            topics = dict(node.get_topic_names_and_types())
            assert topics.get("/view") == ["visualization_msgs/msg/MarkerArray"], topics
            assert "//view" not in topics, topics
            node.destroy_node()
        finally:
            rclpy.shutdown()
    finally:
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=10)
    assert code == 0, f"view_publisher must exit cleanly on SIGINT: {log.read_text()}"
    assert log.read_text() == "", "--disable-stdout-logs leaves stderr empty"

    markers = received[0].markers
    assert len(markers) == 4 * len(states)
    assert len({(m.ns, m.id) for m in markers}) == len(markers)
    by_key = {(m.ns, m.id): m for m in markers}

    def f32(v):
        """The f32 the JSON text stands for (serde_json writes an f32's shortest digits)."""
        return float(np.float32(v))

    for i, s in enumerate(states):
        x0 = i * f32(width) * 1.2
        ball = by_key[("ball", 4 * i + 3)]
        assert ball.type == Marker.SPHERE and ball.action == Marker.ADD
        assert (ball.pose.position.x, ball.pose.position.y, ball.pose.position.z) == \
            (x0 + f32(s["ball_x"]), f32(s["ball_y"]), 0.0)
        assert ball.pose.position.y == f32(height), "a served ball starts at the opponent's line"
        paddle = by_key[("paddle", 4 * i + 1)]
        assert paddle.type == Marker.CUBE and paddle.pose.position.x == x0 + f32(s["paddle_x"])
        opponent = by_key[("opponent", 4 * i + 2)]
        assert opponent.type == Marker.CUBE and opponent.pose.position.x == x0 + f32(s["opponent_x"])
        field = by_key[("field", 4 * i)]
        assert field.type == Marker.LINE_STRIP and len(field.points) == 5 and field.scale.x > 0
    # The fields after pose decode too: every marker is a plain visible shape with a lifetime.
    for m in markers:
        assert m.header.frame_id == shown["frame_id"] == "map"
        assert abs(m.header.stamp.sec - time.time()) < 120
        assert m.pose.orientation.w == 1.0 and m.color.a == 1.0
        assert (m.lifetime.sec, m.lifetime.nanosec) == (1, 0)
        assert not m.frame_locked and not m.mesh_use_embedded_materials
        assert (m.texture_resource, m.texture.format, m.text, m.mesh_resource, m.mesh_file.filename) == ("",) * 5
        assert len(m.colors) == 0 and len(m.uv_coordinates) == 0 and len(m.texture.data) == 0
