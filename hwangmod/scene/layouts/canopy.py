"""The ``canopy`` layout: clusters of fruit hanging stem up below a roughly horizontal branch each, among
loose leaves (:mod:`hwangmod.scene.layouts.clutter`). mm, world frame Z up.

Cluster centres lie in a box of ``[clusters] region_mm`` squashed vertically by :data:`CLUSTER_Z_SQUASH`;
a cluster's fruit scatter around it (normal, sd ``spread_mm / 4``) :data:`CLUSTER_FRUIT_BELOW_MM` below it.
"""

from __future__ import annotations

import numpy as np

from hwangmod.core import exact
from hwangmod.core.config import Field as F
from hwangmod.core.config import positive
from hwangmod.core.geometry import rot_about
from hwangmod.scene.draws import count, count_check, pick, uniform
from hwangmod.scene.fruit import stem_up
from hwangmod.scene.layouts.base import Layout
from hwangmod.scene.layouts.clutter import SECTIONS, occluder, sample_clutter

CLUSTER_Z_SQUASH = 0.4  # cluster centres: vertical extent of the region relative to the horizontal
CLUSTER_FRUIT_Z_SQUASH = 0.6  # fruit offsets in a cluster: vertical spread relative to the horizontal
CLUSTER_BRANCH_ABOVE_MM = 55.0  # the cluster's branch passes this far above the cluster centre
CLUSTER_FRUIT_BELOW_MM = 30.0  # fruit hang this far below the cluster centre (on average)
CLUSTER_BRANCH_TILT_DEG = (60, 110)  # branch axis from vertical: roughly horizontal

CLUSTERS = {
    "count": F("range", [2, 4], count_check),
    "fruit_per_cluster": F("range", [2, 5], count_check),
    "spread_mm": F(float, 160.0, positive),
    "region_mm": F(float, 500.0, positive),
}


def place_fruit(rng, preset: dict, assets, placer) -> list:
    """Clusters of fruit -> their branches (placed without a collision test)."""
    fr, cl = preset["fruit"], preset["clusters"]
    count(rng, fr["count"])  # drawn and unused: the draw order of every canopy dataset depends on it
    branches = []
    for _ in range(max(1, count(rng, cl["count"]))):
        c = rng.uniform(-cl["region_mm"] / 2, cl["region_mm"] / 2, 3) * [1, 1, CLUSTER_Z_SQUASH]
        if assets.branches:
            branches.append(_cluster_branch(rng, preset["branches"], assets, placer.placed, c))
        for _ in range(max(1, count(rng, cl["fruit_per_cluster"]))):
            o = placer.kinds.draw_obj_id(rng)
            sp = cl["spread_mm"]
            placer.put(o, lambda: (stem_up(rng, fr["tilt_deg"]),  # noqa: B023 (called at once)
                                   c + rng.normal(0, sp / 4, 3) * [1, 1, CLUSTER_FRUIT_Z_SQUASH]  # noqa: B023
                                   - [0, 0, CLUSTER_FRUIT_BELOW_MM]))
    return branches


def _cluster_branch(rng, br: dict, assets, placed, c) -> dict:
    """A roughly horizontal branch passing just above cluster centre ``c`` (placed without a collision test)."""
    b = pick(rng, assets.branches)
    Rb = exact.mm(rot_about([0, 0, 1], rng.uniform(0, 2 * np.pi)),
                  rot_about([1, 0, 0], exact.radians(rng.uniform(*CLUSTER_BRANCH_TILT_DEG))))
    sb = uniform(rng, br["scale"])
    tb = c + [0, 0, CLUSTER_BRANCH_ABOVE_MM] - exact.mm(Rb, [0, 0, b.mesh.vertices[:, 2].max() * sb / 2])
    placed.add(b, Rb, tb, sb)
    return occluder("branch", b, Rb, tb, sb)


def sample(preset: dict, inputs, assets, scene_index: int):
    return sample_clutter(preset, inputs, assets, scene_index, place_fruit, extra_branches=False)


LAYOUT = Layout("canopy", "clusters of fruit hanging stem up below branches, among leaves", sample,
                {"clusters": CLUSTERS, **SECTIONS})
