"""Scene lights: the ``[lights]`` preset section and its seeded sampler (sun, sky, point lights).

Angles in degrees, positions in mm (world frame, Z up), colour temperatures in kelvin, colours linear
RGB 0..1. The sun's azimuth is measured from world +X towards +Y.
"""

from __future__ import annotations

import numpy as np

from hwangmod.config import Field as F
from hwangmod.config import non_negative, positive
from hwangmod.scene.draws import count, count_check, uniform

POINT_LIGHT_DIST_MM = (400, 900)  # point lights: distance from the centroid
POINT_LIGHT_TEMP_K = (3000, 6500)  # point lights: colour temperature

SCHEMA = {
    "sun_elevation_deg": F("range", [15.0, 80.0]),
    "sun_strength": F("range", [2.0, 5.0], non_negative),
    "sun_temperature_k": F("range", [4500.0, 6500.0], positive),
    "sky_strength": F("range", [0.4, 1.2], non_negative),
    "point_lights": F("range", [0, 2], count_check),
    "point_strength_w": F("range", [5.0, 40.0], non_negative),
}


def resolve(lights: dict, preset_path) -> None:
    """Resolve the section's paths relative to the preset file (in place); check what must exist."""


def kelvin_rgb(k: float) -> list[float]:
    """Approximate sRGB colour of a black body at k kelvin (Tanner Helland's fit), 0..1."""
    t = k / 100.0
    r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    g = 99.4708025861 * np.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * (t - 60) ** -0.0755148492
    b = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.5177312231 * np.log(t - 10) - 305.0447927307)
    return [float(np.clip(c, 0, 255) / 255.0) for c in (r, g, b)]


def sample_lights(rng, L: dict, centroid, sky_rng=None) -> dict:
    """Sun (elevation, azimuth, strength, temperature), sky strength and point lights around the centroid,
    from the scene's main generator ``rng``; ``sky_rng`` is the scene's own ``sky`` stream for new draws."""
    temp = uniform(rng, L["sun_temperature_k"])
    points = []
    for _ in range(count(rng, L["point_lights"])):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        points.append({"t": centroid + d * rng.uniform(*POINT_LIGHT_DIST_MM), "strength_w": uniform(rng, L["point_strength_w"]),
                       "color": kelvin_rgb(rng.uniform(*POINT_LIGHT_TEMP_K))})
    return {
        "sun": {"elevation_deg": uniform(rng, L["sun_elevation_deg"]), "azimuth_deg": float(rng.uniform(0, 360)),
                "strength": uniform(rng, L["sun_strength"]), "temperature_k": temp, "color": kelvin_rgb(temp)},
        "sky_strength": uniform(rng, L["sky_strength"]),
        "points": points,
    }
