"""fmrl's exports read by independent tools: onnxruntime runs the exported policy (the batched
model and the batch-1 model VNN-COMP tools read) and must agree with fmrl's own forward pass;
every VNN-LIB property and VNN-COMP verdict fmrl writes is re-checked with onnxruntime (sat
witnesses must satisfy the property; unsat boxes must hold no violation among random samples);
and Marabou (maraboupy from PyPI) reads policy.onnx and the .vnnlib files as they are and
reaches fmrl's verdicts."""
import re

import numpy as np
import onnx
import onnxruntime as ort

from conftest import fmrl, forward


def state_samples(rng, n):
    # Inside the game's state domain: ball x, y, vx, vy, paddle x.
    lo = np.array([0.0, 0.0, -0.03, -0.02, 0.05])
    hi = np.array([1.0, 1.0, 0.03, -0.0125, 0.95])
    return (lo + (hi - lo) * rng.random((n, 5))).astype(np.float32)


def test_onnxruntime_matches_fmrl_forward(trained, tmp_path):
    for name in ["reinforce", "dagger"]:
        model = tmp_path / f"{name}.onnx"
        fmrl("export", "onnx", "--policy", str(trained / f"{name}.fmrlpol"), "--out", str(model))
        onnx.checker.check_model(onnx.load(str(model)), full_check=True)
        ops = [n.op_type for n in onnx.load(str(model)).graph.node]
        assert set(ops) == {"Sub", "Mul", "Gemm", "Relu"}, ops
        x = state_samples(np.random.default_rng(7), 1000)
        ours = np.array(forward(trained / f"{name}.fmrlpol", x, tmp_path), dtype=np.float32)
        theirs = ort.InferenceSession(str(model)).run(None, {"obs": x})[0]
        assert theirs.shape == (1000, 3)
        diff = np.abs(ours - theirs).max()
        print(f"{name}: max |fmrl - onnxruntime| = {diff:.2e} over 1000 inputs")
        assert diff <= 1e-5, diff
        assert (ours.argmax(axis=1) == theirs.argmax(axis=1)).all()
        # The batch-1 model: fixed shapes, no broadcasting, the same logits bit for bit.
        one = tmp_path / f"{name}_1.onnx"
        fmrl("export", "onnx", "--policy", str(trained / f"{name}.fmrlpol"), "--out", str(one), "--batch", "1")
        graph = onnx.load(str(one)).graph
        onnx.checker.check_model(onnx.load(str(one)), full_check=True)
        assert {n.op_type for n in graph.node} == {"Add", "Gemm", "Relu"}, [n.op_type for n in graph.node]
        dims = [d.dim_value for d in graph.input[0].type.tensor_type.shape.dim]
        assert dims == [1, 5], dims
        session = ort.InferenceSession(str(one))
        rows = np.concatenate([session.run(None, {"obs": x[i:i + 1]})[0] for i in range(200)])
        assert np.array_equal(rows, theirs[:200]), np.abs(rows - theirs[:200]).max()


def parse_vnnlib(text):
    bounds = {}
    for op, var, value in re.findall(r"\(assert \((>=|<=) X_(\d+) ([-0-9.eE+]+)\)\)", text):
        lo, hi = bounds.get(int(var), (None, None))
        if op == ">=":
            lo = float(value)
        else:
            hi = float(value)
        bounds[int(var)] = (lo, hi)
    rivals = [(int(a), int(b)) for a, b in re.findall(r"\(>= Y_(\d+) Y_(\d+)\)", text)]
    lo = np.array([bounds[d][0] for d in range(5)])
    hi = np.array([bounds[d][1] for d in range(5)])
    return lo, hi, rivals


def test_vnnlib_verdicts_hold_under_onnxruntime(trained, tmp_path):
    out = tmp_path / "vnn"
    fmrl("export", "vnnlib", "--policy", str(trained / "dagger.fmrlpol"), "--dataset", str(trained / "d.jsonl"),
         "--out-dir", str(out), "--results")
    session = ort.InferenceSession(str(out / "policy_batch.onnx"))
    instances = (out / "instances.csv").read_text().splitlines()
    assert instances, "no instances"
    rng = np.random.default_rng(11)
    counts = {"sat": 0, "unsat": 0}
    for line in instances:
        model, prop, timeout = line.split(",")
        assert model == "policy.onnx" and float(timeout) > 0
        lo, hi, rivals = parse_vnnlib((out / prop).read_text())
        assert (lo <= hi).all() and len(rivals) == 2
        verdict = (out / prop.replace(".vnnlib", ".result")).read_text().split("\n", 1)
        counts[verdict[0]] = counts.get(verdict[0], 0) + 1
        if verdict[0] == "sat":
            x = np.array([float(v) for v in re.findall(r"\(X_\d+ ([-0-9.eE+]+)\)", verdict[1])], dtype=np.float32)
            assert (lo <= x).all() and (x <= hi).all(), "witness outside the box"
            y = session.run(None, {"obs": x[None, :]})[0][0]
            # A float artifact violates only in exact arithmetic: allow f32 rounding.
            slack = 1e-5 * (1 + np.abs(y).max())
            assert any(y[a] >= y[b] - slack for a, b in rivals), f"{prop}: witness {x} does not violate: {y}"
        elif verdict[0] == "unsat":
            x = (lo + (hi - lo) * rng.random((2000, 5))).astype(np.float32)
            y = session.run(None, {"obs": x})[0]
            for a, b in rivals:
                assert (y[:, a] < y[:, b]).all(), f"{prop}: a sample violates an unsat verdict"
        else:
            raise AssertionError(f"{prop}: verdict {verdict[0]}")
    print(f"{len(instances)} instances: {counts}")
    assert counts["unsat"] > 0


# Marabou decides most of these queries in milliseconds; a few unsat ones take it many seconds,
# so the test gives each query a time limit, and asks every sat instance and every tenth unsat.
MARABOU_TIMEOUT_S = 5
UNSAT_STRIDE = 10


def test_marabou_reaches_fmrls_verdicts_on_the_export(trained, tmp_path):
    from maraboupy import Marabou

    out = tmp_path / "vnn"
    fmrl("export", "vnnlib", "--policy", str(trained / "dagger.fmrlpol"), "--dataset", str(trained / "d.jsonl"),
         "--out-dir", str(out), "--results")
    props = [line.split(",")[1] for line in (out / "instances.csv").read_text().splitlines()]
    ours = {p: (out / p.replace(".vnnlib", ".result")).read_text().split("\n", 1)[0] for p in props}
    chosen = [p for i, p in enumerate(props) if ours[p] == "sat" or i % UNSAT_STRIDE == 0]
    options = Marabou.createOptions(verbosity=0, timeoutInSeconds=MARABOU_TIMEOUT_S)
    decided = {"sat": 0, "unsat": 0}
    undecided = []
    for prop in chosen:
        # As VNN-COMP users run it: the model and the property file as written.
        network = Marabou.read_onnx(str(out / "policy.onnx"))
        verdict, _, _ = network.solve(propertyFilename=str(out / prop), options=options, verbose=False)
        if verdict in decided:
            assert verdict == ours[prop], f"{prop}: Marabou says {verdict}, fmrl {ours[prop]}"
            decided[verdict] += 1
        else:
            undecided.append((prop, verdict))
    print(f"Marabou on {len(chosen)} of {len(props)} instances: {decided} as fmrl, undecided {undecided}")
    assert decided["unsat"] > 0 and decided["sat"] > 0, (decided, undecided)
    assert len(undecided) <= len(chosen) // 10, undecided
