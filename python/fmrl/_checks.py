"""Argument checks shared by the environments and the evaluation: clear Python errors before
anything reaches the game."""

from __future__ import annotations

import json
from typing import Any, Mapping

import numpy as np

from . import _fmrl

ACTIONS = ("left", "stay", "right")


def config_json(config: Mapping[str, Any] | None) -> str:
    """The game configuration as the native half reads it: the default game with the keys of
    `config` replaced, checked (a `ValueError` names an unknown key or a bad value)."""
    base = json.loads(_fmrl.default_config())
    if config is not None:
        unknown = sorted(set(config) - set(base))
        if unknown:
            raise ValueError(f"unknown game parameters {unknown}: the game has {sorted(base)}")
        base.update(config)
    return _fmrl.check_config(json.dumps(base))


def action(a: Any) -> int:
    """One action as an int 0 (left), 1 (stay) or 2 (right)."""
    value = np.asarray(a)
    if value.size != 1:
        raise ValueError(f"one action expected, got an array of shape {value.shape}")
    value = value.reshape(())
    if value.dtype.kind not in "iu":
        raise ValueError(f"action {value!r} is not an integer: give 0 (left), 1 (stay) or 2 (right)")
    if not 0 <= int(value) < len(ACTIONS):
        raise ValueError(f"action {int(value)} is not 0 (left), 1 (stay) or 2 (right)")
    return int(value)


def actions(a: Any, n: int) -> np.ndarray:
    """`n` actions as a C-contiguous int64 array, each 0, 1 or 2."""
    value = np.asarray(a)
    if value.shape != (n,):
        raise ValueError(f"actions of shape {value.shape} for {n} games: give one per game, shape ({n},)")
    if value.dtype.kind not in "iu":
        bad = value[np.isnan(value)] if value.dtype.kind == "f" else value
        raise ValueError(
            f"actions of dtype {value.dtype} (e.g. {bad.flat[0]!r}) are not integers: give 0 (left), 1 (stay) or 2 (right)"
        )
    out = np.ascontiguousarray(value, dtype=np.int64)
    wrong = (out < 0) | (out >= len(ACTIONS))
    if wrong.any():
        i = int(np.flatnonzero(wrong)[0])
        raise ValueError(f"action {int(out[i])} of game {i} is not 0 (left), 1 (stay) or 2 (right)")
    return out


def observations(obs: Any) -> np.ndarray:
    """Observations as a C-contiguous float32 array of shape `(n, 5)` (one row is accepted)."""
    value = np.asarray(obs, dtype=np.float32)
    if value.ndim == 1:
        value = value[None, :]
    if value.ndim != 2 or value.shape[1] != len(_fmrl.OBS_NAMES):
        raise ValueError(f"observations of shape {np.shape(obs)}: give (n, 5) rows of {list(_fmrl.OBS_NAMES)}")
    return np.ascontiguousarray(value)
