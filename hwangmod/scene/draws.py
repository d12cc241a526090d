"""Seeded random draws shared by the scene samplers.

A scene's main generator is ``SeedSequence(job_seed, spawn_key=(scene_index,))``; a feature that draws
independently of that main sequence (so adding it changes no other draw) takes its own stream,
``spawn_key=(scene_index, stream_id)``, from :func:`stream_rng`. Stream ids are fixed small integers
(:data:`STREAMS`); never renumber one, or every dataset using it changes.
"""

from __future__ import annotations

import numpy as np

STREAMS = {"tree": 1, "fruit_variety": 2, "sky": 3, "camera_effects": 4}
SEED_MAX = 2**31 - 1  # seeds drawn for Cycles (an int32) and for generators: integers in [0, SEED_MAX)


def scene_rng(job_seed: int, scene_index: int) -> np.random.Generator:
    """The scene's main generator."""
    return np.random.default_rng(np.random.SeedSequence(int(job_seed), spawn_key=(int(scene_index),)))


def stream_rng(job_seed: int, scene_index: int, stream: str) -> np.random.Generator:
    """An independent generator for one feature of a scene (``stream`` a key of :data:`STREAMS`)."""
    return np.random.default_rng(np.random.SeedSequence(int(job_seed), spawn_key=(int(scene_index), STREAMS[stream])))


def count(rng, pair) -> int:
    """A whole number uniformly in [pair[0], pair[1]] (both included)."""
    return int(rng.integers(int(pair[0]), int(pair[1]) + 1))


def uniform(rng, pair) -> float:
    """A float uniformly in [pair[0], pair[1]]; no draw at all when the range is a single value."""
    return float(rng.uniform(pair[0], pair[1])) if pair[1] > pair[0] else float(pair[0])


def pick(rng, items: list):
    """One item, uniformly."""
    return items[int(rng.integers(len(items)))]


def count_check(v):
    """A preset Field check: a [lo, hi] range of whole numbers >= 0."""
    return None if v[0] >= 0 and float(v[0]).is_integer() and float(v[1]).is_integer() else "must be whole numbers >= 0"
