"""Policies in and out: fmrl's `.fmrlpol` files, ONNX models (fmrl's own export, or a ReLU
network trained elsewhere, e.g. by PPO in PyTorch), and the held-out evaluation `fmrl eval`
runs, with an fmrl policy, an ONNX file or any Python callable as the controller."""

from __future__ import annotations

import json
import os
from typing import Any, Callable, Mapping

import numpy as np

from . import _checks, _fmrl

Policy = _fmrl.Policy


def observation_normalizer(config: Mapping[str, Any] | None = None) -> tuple[list[float], list[float]]:
    """`(offset, scale)` of the input normalisation `(obs - offset) * scale` that fmrl's
    policies apply first (in float32, two roundings)."""
    return _fmrl.observation_normalizer(_checks.config_json(config))


def load_policy(path: str | os.PathLike) -> Policy:
    """Reads a `.fmrlpol` file; an `OSError` names the file and what is wrong with it."""
    return Policy.load(os.fspath(path))


def save_policy(policy: Policy, path: str | os.PathLike) -> None:
    """Writes `policy` as a `.fmrlpol` file, which every fmrl command and node reads."""
    policy.save(os.fspath(path))


def export_onnx(policy: Policy, path: str | os.PathLike, fixed_batch: bool = False) -> None:
    """Writes `policy` as ONNX (opset 13), computing what fmrl's forward pass computes."""
    policy.to_onnx(os.fspath(path), fixed_batch)


def _constant(model, name: str) -> np.ndarray | None:
    from onnx import numpy_helper

    for t in model.graph.initializer:
        if t.name == name:
            return numpy_helper.to_array(t)
    for node in model.graph.node:
        if node.op_type == "Constant" and node.output[0] == name:
            return numpy_helper.to_array(node.attribute[0].t)
    return None


def load_onnx(path: str | os.PathLike) -> Policy:
    """Reads an ONNX model of a ReLU network into an fmrl policy, so that fmrl can evaluate,
    verify and certify it. The graph must be a chain from its one input `[batch, 5]` to its one
    output `[batch, 3]` (the logits): optional input normalisation (`Sub` or `Add` of a constant,
    then `Mul` by a constant, or a `Gemm` by a diagonal matrix as fmrl's batch-1 export writes
    it), then affine layers (`Gemm`, or `MatMul` and `Add`) with one `Relu` between each two and
    none after the last; `Identity` and `Flatten` pass through. Anything else is refused with a
    `ValueError` that names the node."""
    import onnx

    model = onnx.load(os.fspath(path))
    graph = model.graph
    constants = {t.name for t in graph.initializer}
    inputs = [i for i in graph.input if i.name not in constants]
    if len(inputs) != 1 or len(graph.output) != 1:
        raise ValueError(f"{path}: the graph must have one input and one output, it has {len(inputs)} and {len(graph.output)}")
    current = inputs[0].name
    offset, scale = np.zeros(5, np.float32), np.ones(5, np.float32)
    layers: list[list[np.ndarray]] = []  # [weights (out, in), bias]
    after_relu = True  # the next affine op starts a layer
    consumers = {}
    for node in graph.node:
        if node.op_type == "Constant":
            continue
        for name in node.input:
            consumers.setdefault(name, []).append(node)

    def refuse(node, why):
        raise ValueError(f"{path}: node {node.name or node.op_type} ({node.op_type}): {why}")

    def other_input(node):
        names = [n for n in node.input if n != current]
        if len(names) != 1:
            refuse(node, "expected one constant operand")
        value = _constant(model, names[0])
        if value is None:
            refuse(node, f"operand {names[0]} is not a constant")
        return value.astype(np.float32)

    def attr(node, name, default):
        for a in node.attribute:
            if a.name == name:
                return onnx.helper.get_attribute_value(a)
        return default

    while current != graph.output[0].name:
        nexts = consumers.get(current, [])
        if len(nexts) != 1:
            raise ValueError(f"{path}: value {current} feeds {len(nexts)} nodes: the graph must be a chain")
        node = nexts[0]
        op = node.op_type
        if op in ("Identity", "Flatten"):
            pass
        elif op in ("Sub", "Add") and not layers:
            c = other_input(node).reshape(-1)
            if op == "Sub" and node.input[0] != current:
                refuse(node, "subtracts the input from a constant")
            if not np.all(scale == 1) or not np.all(offset == 0):
                refuse(node, "a second normalisation step")
            offset = np.broadcast_to(c if op == "Sub" else -c, (5,)).astype(np.float32)
        elif op == "Mul" and not layers:
            if not np.all(scale == 1):
                refuse(node, "a second scaling")
            scale = np.broadcast_to(other_input(node).reshape(-1), (5,)).astype(np.float32)
        elif op in ("Gemm", "MatMul"):
            w = other_input(node) if op == "MatMul" else _constant(model, node.input[1])
            if w is None:
                refuse(node, "weights are not a constant")
            w = w.astype(np.float32)
            if op == "Gemm":
                if node.input[0] != current or attr(node, "transA", 0):
                    refuse(node, "the input must be the first, untransposed operand")
                if attr(node, "alpha", 1.0) != 1.0 or attr(node, "beta", 1.0) != 1.0:
                    refuse(node, "alpha and beta must be 1")
                w = w if attr(node, "transB", 0) else w.T
                bias = _constant(model, node.input[2]) if len(node.input) > 2 and node.input[2] else None
                bias = np.zeros(w.shape[0], np.float32) if bias is None else bias.astype(np.float32).reshape(-1)
            else:
                if node.input[0] != current:
                    refuse(node, "the input must be the first operand")
                w, bias = w.T, None
            if not layers and w.shape == (5, 5) and np.count_nonzero(w - np.diag(np.diag(w))) == 0 \
                    and bias is not None and not bias.any() and np.all(scale == 1):
                # fmrl's batch-1 export scales by a diagonal Gemm before the first layer.
                scale = np.diag(w).astype(np.float32)
            else:
                if not after_relu:
                    refuse(node, "two affine layers without a Relu between them")
                layers.append([np.ascontiguousarray(w), bias if bias is not None else np.zeros(w.shape[0], np.float32)])
                after_relu = False
        elif op == "Add" and layers and not after_relu:
            b = other_input(node).reshape(-1)
            layers[-1][1] = (layers[-1][1] + b).astype(np.float32) if layers[-1][1].any() else b
        elif op == "Relu":
            if after_relu:
                refuse(node, "a Relu that does not follow an affine layer")
            after_relu = True
        else:
            refuse(node, "not an operation of a ReLU network fmrl can run")
        current = node.output[0]
    if after_relu:
        raise ValueError(f"{path}: the output must be the last affine layer's, not a Relu's")
    return Policy.from_layers([w for w, _ in layers], [np.ascontiguousarray(b, np.float32) for _, b in layers],
                              [float(v) for v in offset], [float(v) for v in scale])


def _as_policy(policy: Any):
    if isinstance(policy, (str, os.PathLike)):
        path = os.fspath(policy)
        return load_onnx(path) if path.endswith(".onnx") else load_policy(path)
    return policy


def evaluate(policy: Policy | str | os.PathLike | Callable[[np.ndarray], Any], serves: int = 10_000,
             seed: int = _fmrl.HELD_OUT_SEED, config: Mapping[str, Any] | None = None) -> dict:
    """Plays serves `0..serves` of the held-out evaluation stream of user seed `seed` (the
    serves `fmrl eval` plays) and counts misses: the report `fmrl eval --json` prints. `policy`
    is an fmrl policy, a `.fmrlpol` or `.onnx` path, or a callable taking observations `(n, 5)`
    float32 and returning `n` actions (0 left, 1 stay, 2 right)."""
    if isinstance(serves, bool) or not isinstance(serves, (int, np.integer)) or serves < 0:
        raise ValueError(f"serves must be a non-negative integer, got {serves!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    game = _checks.config_json(config)
    policy = _as_policy(policy)
    if isinstance(policy, Policy):
        return json.loads(_fmrl.evaluate_policy(policy, int(serves), int(seed), game))
    if not callable(policy):
        raise TypeError(f"policy must be an fmrl.Policy, a policy file or a callable, got {type(policy).__name__}")
    name = getattr(policy, "__name__", type(policy).__name__)

    def checked(obs):
        return _checks.actions(policy(obs), len(obs))

    return json.loads(_fmrl.evaluate_callable(checked, f"python {name}", int(serves), int(seed), game))
