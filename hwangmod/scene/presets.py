"""Scene presets (scenes/*.toml): what a scene looks like. All lengths in mm, angles in degrees.

``layout``: a layout of :mod:`hwangmod.scene.layouts` (registered by name): "volume" (fruit uniformly in a
cube, uniform SO(3) rotations), "canopy" (clusters of fruit hanging stem-up from branches among leaves),
"single" (one fruit), "orchard" (a procedural citrus tree with fruit on its twigs, neighbour trees, ground
and sky). Each layout declares the sections it reads (``[clusters]``, ``[leaves]``, ``[branches]``,
``[tree]``, ``[orchard]``); every preset carries every section, with defaults.
"""

from __future__ import annotations

from pathlib import Path

from hwangmod.core.config import Field as F
from hwangmod.core.config import load_toml, non_negative, positive, validate
from hwangmod.core.errors import SpecError
from hwangmod.scene import fruit, layouts, lights
from hwangmod.scene.render_settings import RENDER_QUALITY

# "render": a preset's own default RGB quality, the cheapest setting bench/quality.py measured to reach
# 35 dB PSNR on fruit pixels at 640x480 (docs/rendering.md, "Sample budgets"); a job's [render] key wins.
SCHEMA = {
    "scene": {
        "name": F(str, "scene"),
        "description": F(str, ""),
        "layout": F("choice", "volume", choices=tuple(layouts.LAYOUTS)),
    },
    "fruit": fruit.SCHEMA,
    **layouts.sections(),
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
    layouts.check(p, path)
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
