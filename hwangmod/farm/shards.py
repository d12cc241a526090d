"""Shards: which of a job's scenes one farm task renders.

Scene k of a job belongs to shard ``k mod N`` (round robin), so every shard gets an even mix of the job and
adding scenes to a job never moves existing ones between shards of the same N. A scene's content depends
only on the job seed and k, never on I or N: 1 shard or 64 give the same dataset, byte for byte.

The index and count come from ``--shard I/N``, or with ``--shard auto`` from the environment:

=============================  ===================================  ==============================
scheduler                      index                                count
=============================  ===================================  ==============================
Slurm job array                SLURM_ARRAY_TASK_ID - SLURM_ARRAY_TASK_MIN   SLURM_ARRAY_TASK_COUNT
Kubernetes Indexed Job         JOB_COMPLETION_INDEX                 --shard-count (= .spec.completions)
AWS Batch array job            AWS_BATCH_JOB_ARRAY_INDEX            --shard-count (= array size)
=============================  ===================================  ==============================
"""

from __future__ import annotations

import os
import re

from hwangmod.core.errors import HwangmodError

_SHARD_RE = re.compile(r"^\s*(\d+)\s*/\s*(\d+)\s*$")


def parse_shard(text: str) -> tuple[int, int]:
    """``"I/N"`` -> (I, N) with 0 <= I < N; anything else is a one-line HwangmodError."""
    m = _SHARD_RE.match(str(text))
    if not m:
        raise HwangmodError(f"--shard must be I/N (e.g. 3/64) or 'auto', got {text!r}")
    i, n = int(m.group(1)), int(m.group(2))
    return check_shard(i, n, "--shard")


def check_shard(i: int, n: int, source: str) -> tuple[int, int]:
    if n < 1:
        raise HwangmodError(f"{source}: shard count must be at least 1, got {n}")
    if not 0 <= i < n:
        raise HwangmodError(f"{source}: shard index {i} is outside 0..{n - 1} (indices start at 0)")
    return i, n


def _int_env(env, name) -> int:
    try:
        return int(env[name])
    except ValueError:
        raise HwangmodError(f"environment variable {name}={env[name]!r} is not an integer") from None


def shard_from_env(env=None, count: int | None = None) -> tuple[int, int]:
    """(index, count) from Slurm, Kubernetes Indexed Job or AWS Batch variables; ``count`` is needed for
    the latter two (and overrides Slurm's)."""
    env = os.environ if env is None else env
    if "SLURM_ARRAY_TASK_ID" in env:
        i = _int_env(env, "SLURM_ARRAY_TASK_ID") - (_int_env(env, "SLURM_ARRAY_TASK_MIN") if "SLURM_ARRAY_TASK_MIN" in env else 0)
        n = count if count is not None else (_int_env(env, "SLURM_ARRAY_TASK_COUNT") if "SLURM_ARRAY_TASK_COUNT" in env else None)
        if n is None:
            raise HwangmodError("SLURM_ARRAY_TASK_COUNT is not set: pass --shard-count")
        return check_shard(i, n, "SLURM_ARRAY_TASK_ID")
    for var, what in (("JOB_COMPLETION_INDEX", "the Job's .spec.completions"), ("AWS_BATCH_JOB_ARRAY_INDEX", "the array size")):
        if var in env:
            if count is None:
                raise HwangmodError(f"{var} is set but the shard count is not: pass --shard-count ({what})")
            return check_shard(_int_env(env, var), count, var)
    raise HwangmodError("--shard auto: none of SLURM_ARRAY_TASK_ID, JOB_COMPLETION_INDEX, AWS_BATCH_JOB_ARRAY_INDEX is set")


def resolve_shard(text: str | None, count: int | None = None, env=None) -> tuple[int, int] | None:
    """The CLI's rule: None -> all scenes; 'auto' -> environment; 'I/N' -> explicit."""
    if text is None:
        if count is not None:
            raise HwangmodError("--shard-count needs --shard auto")
        return None
    if str(text).strip() == "auto":
        return shard_from_env(env, count)
    if count is not None:
        raise HwangmodError("--shard-count is only used with --shard auto")
    return parse_shard(text)


def shard_scenes(n_scenes: int, shard: tuple[int, int] | None) -> list[int]:
    """The job scene indices of one shard (all scenes for None)."""
    if shard is None:
        return list(range(n_scenes))
    i, n = shard
    return list(range(i, n_scenes, n))
