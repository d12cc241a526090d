"""Harvest order and harvest / navigation mode, the paper's decision logic, as a small state machine.

Per frame, from the fruit the robot sees (class obj_id, translation t in the camera frame, mm):

* no fruit                                   -> mode "no fruit"
* fruit, none ripe                           -> mode "green class"
* nearest ripe fruit within ``threshold_mm``  -> mode "harvest": ripe fruit numbered 1, 2, ... by Euclidean
  distance from the tool point (default the camera origin)
* otherwise                                  -> mode "navigation" (the robot drives; tracking IDs are shown)

Hysteresis (``hysteresis_mm`` = h, default 0): once in harvest mode the robot stays there until the nearest
ripe fruit is farther than threshold + h, and enters it only at <= threshold, so noise at the boundary
does not make the mode flicker. Distances are measured from ``tool_point_mm`` (camera frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hwangmod.core.classes import HARVEST_RANGE_MM, RIPE

NO_FRUIT, GREEN, HARVEST, NAVIGATION = "no fruit", "green class", "harvest", "navigation"


@dataclass
class Plan:
    mode: str
    order: list[int] = field(default_factory=list)  # indices of the ripe fruit, nearest first (harvest mode)
    nearest_ripe_mm: float | None = None


def plan_frame(classes, t_mm, threshold_mm: float = HARVEST_RANGE_MM, tool_point_mm=(0.0, 0.0, 0.0),
               in_harvest: bool = False, hysteresis_mm: float = 0.0, ripe_ids=(RIPE,)) -> Plan:
    """One frame's decision (stateless; pass ``in_harvest`` for hysteresis). ``classes``: each fruit's
    obj_id; ``ripe_ids``: the obj_ids of class "ripe" (the dataset's classes.json; default obj 1)."""
    classes = np.asarray(classes, int).reshape(-1)
    if classes.size == 0:
        return Plan(NO_FRUIT)
    ripe = np.flatnonzero(np.isin(classes, np.asarray(list(ripe_ids), int)))
    if ripe.size == 0:
        return Plan(GREEN)
    d = np.linalg.norm(np.asarray(t_mm, float).reshape(-1, 3)[ripe] - np.asarray(tool_point_mm, float), axis=1)
    order = ripe[np.argsort(d, kind="stable")]
    nearest = float(d.min())
    limit = threshold_mm + (hysteresis_mm if in_harvest else 0.0)
    if nearest <= limit:
        return Plan(HARVEST, order.tolist(), nearest)
    return Plan(NAVIGATION, [], nearest)


class HarvestPlanner:
    """Stateful wrapper of :func:`plan_frame` that remembers the mode for hysteresis."""

    def __init__(self, threshold_mm: float = HARVEST_RANGE_MM, hysteresis_mm: float = 0.0, tool_point_mm=(0.0, 0.0, 0.0),
                 ripe_ids=(RIPE,)):
        if threshold_mm <= 0 or hysteresis_mm < 0:
            raise ValueError("threshold_mm must be > 0 and hysteresis_mm >= 0")
        self.threshold_mm, self.hysteresis_mm, self.tool = threshold_mm, hysteresis_mm, tool_point_mm
        self.ripe_ids = tuple(ripe_ids)
        self.mode = NO_FRUIT

    def step(self, classes, t_mm) -> Plan:
        p = plan_frame(classes, t_mm, self.threshold_mm, self.tool, self.mode == HARVEST, self.hysteresis_mm,
                       self.ripe_ids)
        self.mode = p.mode
        return p
