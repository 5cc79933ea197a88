"""fmrl from Python: its Pong game as Gymnasium environments (`PongEnv`, `make_vector_env`),
its policies in and out (`.fmrlpol` and ONNX), the held-out evaluation `fmrl eval` runs
(`evaluate`) and its closed-loop certificate (`certify`, `check_certificate`), all over fmrl's
Rust core."""

import gymnasium as _gym

from . import _fmrl
from .certify import certify, check_certificate
from .env import PongEnv, PongVectorEnv, make_vector_env, observation_space
from .policies import Policy, evaluate, export_onnx, load_onnx, load_policy, observation_normalizer, save_policy

HELD_OUT_SEED = _fmrl.HELD_OUT_SEED
OBS_NAMES = tuple(_fmrl.OBS_NAMES)
ACTION_NAMES = tuple(_fmrl.ACTION_NAMES)

if "fmrl/Pong-v0" not in _gym.registry:
    _gym.register(id="fmrl/Pong-v0", entry_point="fmrl.env:PongEnv", vector_entry_point="fmrl.env:PongVectorEnv")

__all__ = [
    "ACTION_NAMES", "HELD_OUT_SEED", "certify", "check_certificate", "OBS_NAMES", "Policy", "PongEnv", "PongVectorEnv",
    "evaluate", "export_onnx", "load_onnx", "load_policy", "make_vector_env", "observation_normalizer", "observation_space", "save_policy",
]
