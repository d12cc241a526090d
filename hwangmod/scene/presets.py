"""Scene presets (scenes/*.toml): what a scene looks like. All lengths in mm, angles in degrees.

``layout``: "volume" (fruit uniformly in a cube, uniform SO(3) rotations), "canopy" (clusters of
fruit hanging stem-up from branches among leaves), "single" (one fruit), "orchard" (a procedural citrus
tree with fruit on its twigs, neighbour trees, ground and sky: the ``[tree]`` and ``[orchard]`` sections,
see :mod:`hwangmod.scene.orchard`).
"""

from __future__ import annotations

from pathlib import Path

from hwangmod.core.config import Field as F
from hwangmod.core.config import load_toml, non_negative, positive, unit_interval, validate
from hwangmod.core.errors import SpecError
from hwangmod.scene import fruit, lights, orchard
from hwangmod.scene.draws import count_check
from hwangmod.scene.render_settings import RENDER_QUALITY

# "render": a preset's own default RGB quality, the cheapest setting bench/quality.py measured to reach
# 35 dB PSNR on fruit pixels at 640x480 (docs/rendering.md, "Sample budgets"); a job's [render] key wins.
SCHEMA = {
    "scene": {
        "name": F(str, "scene"),
        "description": F(str, ""),
        "layout": F("choice", "volume", choices=("volume", "canopy", "single", "orchard")),
    },
    "fruit": fruit.SCHEMA,
    "clusters": {
        "count": F("range", [2, 4], count_check),
        "fruit_per_cluster": F("range", [2, 5], count_check),
        "spread_mm": F(float, 160.0, positive),
        "region_mm": F(float, 500.0, positive),
    },
    "leaves": {
        "count": F("range", [8, 20], count_check),
        "scale": F("range", [0.8, 1.25], positive),
        "between_fraction": F(float, 0.3, unit_interval),
        "region_mm": F(float, 450.0, positive),
    },
    "branches": {
        "count": F("range", [0, 2], count_check),
        "scale": F("range", [0.8, 1.3], positive),
    },
    "tree": orchard.TREE_SCHEMA,
    "orchard": orchard.ORCHARD_SCHEMA,
    "lights": lights.SCHEMA,
    "background": {
        "kinds": F("list", ["foliage", "soil", "sky"]),
        "distance_mm": F("range", [900.0, 1600.0], positive),
        "image_dir": F(str, ""),
    },
    "camera": {
        "distance_mm": F("range", [180.0, 700.0], positive),
        "elevation_deg": F("range", [-25.0, 60.0]),
        "look_at_jitter_mm": F(float, 30.0, non_negative),
        "roll_deg": F(float, 15.0, non_negative),
        "min_visible_px": F(int, 40, non_negative),
        "max_tries": F(int, 50, positive),
    },
    "render": RENDER_QUALITY,
}


def load_preset(path) -> dict:
    path = Path(path)
    p = validate(load_toml(path), SCHEMA, path)
    if p["fruit"]["count"][1] < 1:
        raise SpecError("a scene needs at least one fruit", path, "fruit.count")
    if len(p["fruit"]["classes"]) == 0:
        raise SpecError("no fruit classes", path, "fruit.classes")
    orchard.check_preset(p, path)
    p["scene"]["file"] = str(path)
    lights.resolve(p["lights"], path)
    fruit.check(p["fruit"], path)
    img = p["background"]["image_dir"]
    if img:
        d = (path.parent / img).resolve()
        if not d.is_dir():
            raise SpecError(f"background image folder {d} does not exist", path, "background.image_dir")
        p["background"]["image_dir"] = str(d)
    return p
