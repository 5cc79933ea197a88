"""The .msg files are the single source of truth: the official ROS 2 parser
(rosidl_adapter, from the PyPI ROS 2 wheels) reads every msgs/msg/*.msg, and the Rust types of
the pong_msgs crate (as `fmrl interfaces --json` describes them) must match it field for field,
in order, and constant for constant."""
import json

from rosidl_adapter.parser import parse_message_string

from conftest import ROOT, fmrl


def ros_type(t):
    assert t.pkg_name in (None, "pong_msgs"), t.pkg_name
    assert not t.is_upper_bound and (not t.is_array or t.array_size is None), "only unbounded arrays are used"
    return t.type + ("[]" if t.is_array else "")


def test_every_msg_file_matches_the_rust_types():
    rust = {m["name"]: m for m in json.loads(fmrl("interfaces", "--json"))}
    files = sorted(p.stem for p in (ROOT / "msgs" / "msg").glob("*.msg"))
    assert files == sorted(rust), "every .msg needs a Rust type and back"
    for name in files:
        spec = parse_message_string("pong_msgs", name, (ROOT / "msgs" / "msg" / f"{name}.msg").read_text())
        parsed_fields = [(f.name, ros_type(f.type)) for f in spec.fields]
        rust_fields = [(f["name"], f["ros_type"]) for f in rust[name]["fields"]]
        assert parsed_fields == rust_fields, name
        parsed_consts = [(c.name, c.type, str(c.value)) for c in spec.constants]
        rust_consts = [(c["name"], c["ros_type"], c["value"]) for c in rust[name]["constants"]]
        assert parsed_consts == rust_consts, name
