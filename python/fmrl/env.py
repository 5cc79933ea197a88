"""fmrl's Pong as Gymnasium environments: `PongEnv` plays one serve per episode, `PongVectorEnv`
steps `n` games in one native call. Both run `fmrl_core::pong`, the physics every part of fmrl
uses, so a trajectory here is the trajectory the Rust simulator plays, bit for bit."""

from __future__ import annotations

import json
from typing import Any, Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _checks, _fmrl

def observation_space(config: Mapping[str, Any]) -> spaces.Box:
    """Ball x, y, vx, vy and paddle x: the field, the serve speeds (y ends at most one tick's
    fall below the agent's line) and the paddle's range."""
    lo_p = config["paddle_half_width"]
    hi_p = np.float32(config["width"]) - np.float32(lo_p)
    low = [0.0, -config["ball_speed_y_max"], -config["ball_speed_x_max"], -config["ball_speed_y_max"], lo_p]
    high = [config["width"], config["height"], config["ball_speed_x_max"], -config["ball_speed_y_min"], hi_p]
    return spaces.Box(np.array(low, dtype=np.float32), np.array(high, dtype=np.float32), dtype=np.float32)


def _stream_seed(rng: np.random.Generator) -> int:
    return int(rng.integers(0, 2**63))


class PongEnv(gym.Env):
    """One serve per episode. `reset(seed=s)` starts serve 0 of fmrl's training stream of user
    seed `s`; each later `reset()` the next serve of that stream. Reward +1 for a return, -1 for
    a miss, 0 otherwise; terminated when the ball reaches the agent's line, truncated at the
    game's `max_steps`. `info["outcome"]` says how the serve ended."""

    metadata = {"render_modes": []}

    def __init__(self, config: Mapping[str, Any] | None = None):
        self._config = _checks.config_json(config)
        self.config = json.loads(self._config)
        self._game = _fmrl.Game(self._config)
        self.observation_space = observation_space(self.config)
        self.action_space = spaces.Discrete(3)
        self._stream: int | None = None
        self._next = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """The next serve of the training stream, or with `options={"serve": [x0, vx, vy, p0]}`
        that serve (a certificate's failing serve, say): the ball at `x0` on the opponent's
        line with velocity `(vx, vy)`, the paddle at `p0`."""
        super().reset(seed=seed)
        if options and "serve" in options:
            x0, vx, vy, p0 = (float(v) for v in options["serve"])
            state = {"ball_x": x0, "ball_y": self.config["height"], "ball_vx": vx, "ball_vy": vy,
                     "paddle_x": p0, "opponent_x": x0, "step": 0}
            return self._game.reset_to(state), {}
        if seed is not None:
            self._stream, self._next = int(seed), 0
        elif self._stream is None:
            self._stream, self._next = _stream_seed(self.np_random), 0
        serve = _fmrl.serve_seed(self._stream, self._next, "training")
        self._next += 1
        return self._game.reset(serve), {"serve_seed": serve}

    def step(self, action):
        obs, reward, terminated, truncated, outcome = self._game.step(_checks.action(action))
        return obs, float(reward), terminated, truncated, ({"outcome": outcome} if outcome else {})

    def state(self) -> dict:
        """The complete state: ball, both paddles and the tick."""
        return self._game.state()

    def close(self):
        self._game.close()


class PongVectorEnv(VectorEnv):
    """`num_envs` games stepped in one native call, with Gymnasium's next-step autoreset: a game
    whose serve ended starts the next serve of the training stream on its next step. `reset(seed=s)`
    gives game `i` serve `i` of the stream of user seed `s`; later serves go to the games in the
    order they finish (lowest index first within a step). A serve ends returned (reward +1,
    terminated), missed (reward -1, terminated) or cut off at `max_steps` (truncated)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, config: Mapping[str, Any] | None = None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self._config = _checks.config_json(config)
        self.config = json.loads(self._config)
        self.num_envs = int(num_envs)
        self._games = _fmrl.VectorGame(self.num_envs, self._config)
        self.single_observation_space = observation_space(self.config)
        self.single_action_space = spaces.Discrete(3)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._np_random, _ = seeding.np_random()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed must be one integer (the training stream's user seed), got {seed!r}")
        if seed is not None:
            self._np_random, _ = seeding.np_random(int(seed))
            stream = int(seed)
        else:
            stream = _stream_seed(self._np_random)
        return self._games.reset(stream), {}

    def step(self, actions):
        if not (type(actions) is np.ndarray and actions.dtype == np.int64 and actions.ndim == 1
                and actions.flags.c_contiguous):
            actions = _checks.actions(actions, self.num_envs)  # the native step checks shape and range
        obs, rewards, terminated, truncated = self._games.step(actions)
        return obs, rewards, terminated, truncated, {}

    def state(self, i: int) -> dict:
        """The complete state of game `i`."""
        return self._games.state(i)

    def close_extras(self, **kwargs):
        self._games.close()


def make_vector_env(num_envs: int, config: Mapping[str, Any] | None = None) -> PongVectorEnv:
    """`num_envs` games stepped in Rust in one call per step."""
    return PongVectorEnv(num_envs, config)
