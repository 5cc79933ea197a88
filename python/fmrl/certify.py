"""Closed-loop certification from Python: does a policy return every serve? The prover and
the independent checker of `fmrl certify` (see docs/CERTIFICATION.md for what a certificate
proves, about the f32 program that runs)."""

from __future__ import annotations

import json
import os
from typing import Any, Mapping

from . import _checks, _fmrl
from .policies import Policy, _as_policy


def certify(policy: Policy | str | os.PathLike, time_limit: float | None = None, threads: int | None = None,
            out: str | os.PathLike | None = None, config: Mapping[str, Any] | None = None) -> dict:
    """Partitions the serve space into boxes certified (every serve returned), failing (a
    concrete missed serve) or open (undecided within `time_limit` seconds); the summary
    `fmrl certify --json` prints (`certified_fraction`, `failing`, `open_fraction`,
    `failing_serves`, ...). `out` receives the certificate (JSON Lines) for
    `check_certificate` or `fmrl certify check`."""
    policy = _as_policy(policy)
    if not isinstance(policy, Policy):
        raise TypeError(f"policy must be an fmrl.Policy or a policy file, got {type(policy).__name__}")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ValueError(f"threads must be a positive integer, got {threads!r}")
    game = _checks.config_json(config)
    path = None if out is None else os.fspath(out)
    limit = None if time_limit is None else float(time_limit)
    return json.loads(_fmrl.certify(policy, game, limit, threads, path))


def check_certificate(path: str | os.PathLike, policy: Policy | str | os.PathLike) -> dict:
    """Re-checks a certificate with the independent checker: its report, or a `ValueError`
    that names the flaw (a widened box, a flipped status, another policy)."""
    policy = _as_policy(policy)
    return json.loads(_fmrl.check_certificate(os.fspath(path), policy))
