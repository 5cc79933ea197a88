"""rclpy from the PyPI ROS 2 wheels (Fast DDS) sees fmrl's nodes as ordinary ROS 2 nodes: it
lists them with their namespaces, lists their topics with the pong_msgs types, and gets and sets
a parameter on each through the rcl_interfaces parameter services; a value of the wrong type is
refused and the node keeps its old value and keeps running."""
import os
import pathlib
import subprocess
import time

import pytest

from conftest import fmrl_bin


@pytest.fixture
def nodes(trained):
    domain = 200 + os.getpid() % 30
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    binaries = pathlib.Path(fmrl_bin()).parent
    env = dict(os.environ)
    procs = [
        # No actor answers on this namespace's actions topic, so the simulator waits: it stays up.
        subprocess.Popen([str(binaries / "pong_sim"), "--ros-args", "-r", "__ns:=/ros", "-p", "serves:=10"],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
        subprocess.Popen([str(binaries / "policy_actor"), "--ros-args", "-r", "__ns:=/ros", "-r", "states:=/nowhere/states",
                          "-p", f"policy_file:={trained / 'reinforce.fmrlpol'}"],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
    ]
    yield
    for p in procs:
        p.terminate()
        assert p.wait(timeout=10) == 0, "a node must exit cleanly on SIGTERM"


def test_rclpy_lists_nodes_topics_and_reaches_parameters(nodes):
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters

    rclpy.init()
    try:
        probe = rclpy.create_node("fmrl_interop_probe")
        wanted = {("pong_sim", "/ros"), ("policy_actor", "/ros")}
        deadline = time.time() + 20
        while time.time() < deadline and not wanted <= set(probe.get_node_names_and_namespaces()):
            rclpy.spin_once(probe, timeout_sec=0.2)
        assert wanted <= set(probe.get_node_names_and_namespaces())
        expected_topics = {
            "/ros/states": "pong_msgs/msg/StateBatch",
            "/ros/actions": "pong_msgs/msg/ActionBatch",
            "/ros/trajectories": "pong_msgs/msg/Trajectory",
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

        for node, param, new_value in [("/ros/pong_sim", "action_timeout_ms", 12345),
                                       ("/ros/policy_actor", "policy_file", "/tmp/other.fmrlpol")]:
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
        # A value of the wrong type is refused, and the node answers on.
        wrong = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="many")
        refused = call(SetParameters, "/ros/pong_sim/set_parameters",
                       SetParameters.Request(parameters=[Parameter(name="envs", value=wrong)]))
        assert not refused.results[0].successful and "type" in refused.results[0].reason.lower(), refused
        still = call(GetParameters, "/ros/pong_sim/get_parameters", GetParameters.Request(names=["envs"])).values[0]
        assert still.type == ParameterType.PARAMETER_INTEGER and still.integer_value == 64
        probe.destroy_node()
    finally:
        rclpy.shutdown()
