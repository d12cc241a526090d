"""Scene lights: the ``[lights]`` preset section and its seeded sampler (sun, sky, point lights).

Angles in degrees, positions in mm (world frame, Z up), colour temperatures in kelvin, colours linear
RGB 0..1, times in hours of local solar time, exposure in EV (stops: the image scales by 2**ev). The
sun's azimuth is measured from world +X towards +Y; compass azimuths (solar position) from north,
clockwise seen from above. ``sky`` picks the world per scene: "uniform" (a flat sky colour, the default),
"physical" (Blender's multiple-scattering sky, sun from a time of day, day of year and latitude),
"overcast" (a CIE overcast sky with a weak, wide sun) or "hdri" (an environment map from ``hdri_dir``).
The sun and sky draws of the default "uniform" sky come from the scene's main generator as always; every
other sky draw comes from the scene's own ``sky`` stream, so the default presets' scenes are unchanged.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hwangmod.core import exact
from hwangmod.core.config import Field as F
from hwangmod.core.config import non_negative, positive
from hwangmod.core.errors import SpecError
from hwangmod.scene.draws import count, count_check, pick, uniform

POINT_LIGHT_DIST_MM = (400, 900)  # point lights: distance from the centroid
POINT_LIGHT_TEMP_K = (3000, 6500)  # point lights: colour temperature
SKY_MODELS = ("uniform", "physical", "overcast", "hdri")
HDRI_SUFFIXES = (".hdr", ".exr")
SUN_TRIES = 100  # physical / overcast: redraws of the time of day until the sun is high enough
LOW_SUN_TEMP_K = 2500.0  # physical sky: the sun's colour temperature at the horizon
LOW_SUN_BELOW_DEG = 30.0  # ... reddening below this elevation


def _models(v):
    bad = [m for m in v if m not in SKY_MODELS]
    if bad:
        return f"unknown sky model {bad[0]!r} (known: {', '.join(SKY_MODELS)})"
    return None if v else "needs at least one sky model"


def _hours(v):
    return None if 0 <= v[0] and v[1] <= 24 else "must be within 0..24 h"


def _latitude(v):
    return None if -90 <= v[0] and v[1] <= 90 else "must be within -90..90 degrees"


def _doy(v):
    return None if 1 <= v[0] and v[1] <= 366 else "must be within 1..366"


SCHEMA = {
    "sun_elevation_deg": F("range", [15.0, 80.0]),
    "sun_strength": F("range", [2.0, 5.0], non_negative),
    "sun_temperature_k": F("range", [4500.0, 6500.0], positive),
    "sky_strength": F("range", [0.4, 1.2], non_negative),
    "point_lights": F("range", [0, 2], count_check),
    "point_strength_w": F("range", [5.0, 40.0], non_negative),
    # the sky model per scene and its options (issue 14)
    "sky": F("list", ["uniform"], _models),
    "sky_weights": F("floats", [1.0], non_negative),  # resized to len(sky), like fruit.class_weights
    "time_of_day_h": F("range", [7.0, 18.0], _hours),  # local solar time (12 h = the sun due south/north)
    "latitude_deg": F("range", [20.0, 40.0], _latitude),
    "day_of_year": F("range", [1, 365], _doy),
    "min_sun_elevation_deg": F(float, 5.0),  # physical/overcast: the time of day is redrawn below this
    "aerosol_density": F("range", [1.0, 1.0], non_negative),  # physical sky haze (Blender's aerosol density)
    "hdri_dir": F(str, ""),  # folder of .hdr/.exr equirectangular maps, relative to the preset file
    "hdri_strength": F("range", [0.6, 1.4], non_negative),  # hdri: the map's background strength
    "exposure_ev": F("range", [0.0, 0.0]),  # every model: film exposure in stops
    "overcast_sun_strength": F("range", [0.2, 0.8], non_negative),
    "overcast_sun_angle_deg": F("range", [30.0, 60.0], non_negative),  # the sun's angular diameter
    "overcast_sky_strength": F("range", [1.2, 2.4], non_negative),  # replaces sky_strength when overcast
}


def resolve(lights: dict, preset_path) -> None:
    """Resolve ``hdri_dir`` relative to the preset file (in place) and read every map's header (FormatError
    naming the file when one does not read); "hdri" in ``sky`` without ``hdri_dir`` is a SpecError. The
    renderer decodes the chosen map fully before Blender loads it."""
    path = Path(preset_path)
    if "hdri" not in lights["sky"] and not lights["hdri_dir"]:
        return
    if not lights["hdri_dir"]:
        raise SpecError('sky "hdri" needs hdri_dir (a folder of .hdr/.exr maps)', path, "lights.hdri_dir")
    d = (path.parent / lights["hdri_dir"]).resolve()
    if not d.is_dir():
        raise SpecError(f"HDRI folder {d} does not exist", path, "lights.hdri_dir")
    maps = hdri_files(d)
    if not maps:
        raise SpecError(f"HDRI folder {d} holds no .hdr or .exr file", path, "lights.hdri_dir")
    for m in maps:
        check_hdri(m)
    lights["hdri_dir"] = str(d)


def hdri_files(folder) -> list[Path]:
    """The environment maps of a folder, sorted by name (the order the per-scene pick indexes)."""
    return sorted(p for p in Path(folder).iterdir() if p.is_file() and p.suffix.lower() in HDRI_SUFFIXES)


def check_hdri(path) -> tuple[int, int]:
    """Read an environment map's header -> (width, height); FormatError naming the file when unreadable."""
    from hwangmod.core.errors import FormatError

    path = Path(path)
    try:
        if path.suffix.lower() == ".exr":
            import OpenEXR

            with OpenEXR.File(str(path), header_only=True) as f:
                box = f.header()["dataWindow"]
            w, h = int(box[1][0] - box[0][0] + 1), int(box[1][1] - box[0][1] + 1)
        else:
            w, h = _hdr_size(path.read_bytes()[:4096])
    except FormatError:
        raise
    except Exception as exc:  # OpenEXR raises RuntimeError/OSError; a truncated header anything
        raise FormatError(f"not a readable environment map ({exc})", path) from None
    if w < 2 or h < 1:
        raise FormatError(f"environment map of {w} x {h} pixels", path)
    return w, h


def _hdr_size(head: bytes) -> tuple[int, int]:
    """The size in a Radiance .hdr header (``#?RADIANCE`` ... blank line ... ``-Y h +X w``)."""
    from hwangmod.core.errors import HwangmodError

    if not (head.startswith(b"#?RADIANCE") or head.startswith(b"#?RGBE")):
        raise HwangmodError("no Radiance header (#?RADIANCE)")
    lines = head.split(b"\n")
    try:
        k = lines.index(b"", 1)
        tok = lines[k + 1].split()
        return int(tok[3]), int(tok[1])
    except (ValueError, IndexError):
        raise HwangmodError("no resolution line in the Radiance header") from None


def kelvin_rgb(k: float) -> list[float]:
    """Approximate sRGB colour of a black body at k kelvin (Tanner Helland's fit), 0..1."""
    t = k / 100.0
    r = 255.0 if t <= 66 else 329.698727446 * exact.power(t - 60, -0.1332047592)
    g = 99.4708025861 * exact.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * exact.power(t - 60, -0.0755148492)
    b = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.5177312231 * exact.log(t - 10) - 305.0447927307)
    return [float(np.clip(c, 0, 255) / 255.0) for c in (r, g, b)]


def solar_position(time_h: float, day_of_year: float, latitude_deg: float) -> tuple[float, float]:
    """Sun (elevation above the horizon, compass azimuth from north clockwise) in degrees at local solar
    time ``time_h`` (so no equation of time or longitude), with NOAA's declination series (Spencer 1971)
    and the hour angle 15 deg/h from solar noon."""
    g = 2 * np.pi / 365.0 * (day_of_year - 1 + (time_h - 12) / 24.0)
    decl = (0.006918 - 0.399912 * exact.cos(g) + 0.070257 * exact.sin(g) - 0.006758 * exact.cos(2 * g)
            + 0.000907 * exact.sin(2 * g) - 0.002697 * exact.cos(3 * g) + 0.00148 * exact.sin(3 * g))
    ha, lat = exact.radians(15.0 * (time_h - 12.0)), exact.radians(latitude_deg)
    east = -exact.cos(decl) * exact.sin(ha)
    north = exact.sin(decl) * exact.cos(lat) - exact.cos(decl) * exact.sin(lat) * exact.cos(ha)
    up = exact.sin(decl) * exact.sin(lat) + exact.cos(decl) * exact.cos(lat) * exact.cos(ha)
    return float(exact.degrees(exact.arcsin(np.clip(up, -1, 1)))), float(exact.degrees(exact.arctan2(east, north)) % 360.0)


def relative_sun_irradiance(elevation_deg: float) -> float:
    """Direct sun irradiance at ``elevation_deg`` relative to the sun at the zenith: Meinel's clear-sky
    transmittance 0.7**(AM**0.678) with Kasten & Young's air mass."""
    e = max(float(elevation_deg), 0.0)
    am = 1.0 / (exact.sin(exact.radians(e)) + 0.50572 * exact.power(e + 6.07995, -1.6364))
    return float(exact.power(0.7, exact.power(am, 0.678)) / 0.7)


def _sky_weights(L: dict) -> np.ndarray:
    w = np.resize(np.asarray(L["sky_weights"], float), len(L["sky"]))
    return w / w.sum() if w.sum() > 0 else np.full(len(L["sky"]), 1 / len(L["sky"]))


def is_default_sky(L: dict) -> bool:
    """True when the section asks for today's world (uniform sky, no exposure change): no ``lights.sky``."""
    return list(L["sky"]) == ["uniform"] and L["exposure_ev"] == [0.0, 0.0]


def sample_lights(rng, L: dict, centroid, sky_rng=None) -> dict:
    """Sun (elevation, azimuth, strength, temperature), sky strength and point lights around the centroid,
    from the scene's main generator ``rng`` (always the same draws, whichever sky); ``sky_rng`` is the
    scene's own ``sky`` stream: the sky model and everything it needs (see :func:`sample_sky`)."""
    temp = uniform(rng, L["sun_temperature_k"])
    points = []
    for _ in range(count(rng, L["point_lights"])):
        d = rng.normal(size=3)
        d /= exact.norm(d)
        points.append({"t": centroid + d * rng.uniform(*POINT_LIGHT_DIST_MM), "strength_w": uniform(rng, L["point_strength_w"]),
                       "color": kelvin_rgb(rng.uniform(*POINT_LIGHT_TEMP_K))})
    out = {
        "sun": {"elevation_deg": uniform(rng, L["sun_elevation_deg"]), "azimuth_deg": float(rng.uniform(0, 360)),
                "strength": uniform(rng, L["sun_strength"]), "temperature_k": temp, "color": kelvin_rgb(temp)},
        "sky_strength": uniform(rng, L["sky_strength"]),
        "points": points,
    }
    if not is_default_sky(L):
        sample_sky(sky_rng if sky_rng is not None else np.random.default_rng(0), L, out)
    return out


def _sun_from_time(sky_rng, L: dict, sky: dict) -> tuple[float, float]:
    """Draw time of day, day of year, latitude (redrawn while the sun is below min_sun_elevation_deg) and
    the world azimuth of north -> the sun's (elevation, world azimuth) in degrees; fills ``sky``."""
    for _ in range(SUN_TRIES):
        t, doy, lat = uniform(sky_rng, L["time_of_day_h"]), count(sky_rng, L["day_of_year"]), uniform(sky_rng, L["latitude_deg"])
        el, compass = solar_position(t, doy, lat)
        if el >= L["min_sun_elevation_deg"]:
            break
    el = max(el, L["min_sun_elevation_deg"])  # no time in the ranges puts the sun high enough: clamp
    north = float(sky_rng.uniform(0, 360))
    sky.update(time_of_day_h=t, day_of_year=doy, latitude_deg=lat, north_azimuth_deg=north,
               sun_compass_azimuth_deg=compass)
    return el, (north - compass) % 360.0


def sample_sky(sky_rng, L: dict, out: dict) -> None:
    """Add ``out["sky"]`` (see :class:`hwangmod.scene.spec.Sky`) and, for the physical and overcast skies,
    move ``out["sun"]`` to the sampled time of day; every draw from ``sky_rng``."""
    model = str(L["sky"][int(sky_rng.choice(len(L["sky"]), p=_sky_weights(L)))])
    sky = {"model": model}
    sun = out["sun"]
    if model in ("physical", "overcast"):
        sun["elevation_deg"], sun["azimuth_deg"] = _sun_from_time(sky_rng, L, sky)
    if model == "physical":
        sky["aerosol_density"] = uniform(sky_rng, L["aerosol_density"])
        sun["strength"] *= relative_sun_irradiance(sun["elevation_deg"])
        f = float(np.sqrt(min(sun["elevation_deg"] / LOW_SUN_BELOW_DEG, 1.0)))
        sun["temperature_k"] = LOW_SUN_TEMP_K + (sun["temperature_k"] - LOW_SUN_TEMP_K) * f
        sun["color"] = kelvin_rgb(sun["temperature_k"])
    elif model == "overcast":
        sun["strength"] = uniform(sky_rng, L["overcast_sun_strength"])
        sky["sun_angle_deg"] = uniform(sky_rng, L["overcast_sun_angle_deg"])
        out["sky_strength"] = uniform(sky_rng, L["overcast_sky_strength"])
    elif model == "hdri":
        sky["hdri"] = str(pick(sky_rng, hdri_files(L["hdri_dir"])))
        sky["rotation_deg"] = float(sky_rng.uniform(0, 360))
        out["sky_strength"] = uniform(sky_rng, L["hdri_strength"])
        sun["strength"] = 0.0  # the map carries its own sun: no sun lamp
    sky["exposure_ev"] = uniform(sky_rng, L["exposure_ev"])
    out["sky"] = sky


def hdri_direction(u: float, v: float) -> np.ndarray:
    """World direction (unrotated) that Cycles' equirectangular environment texture shows at image
    coordinates (u, v) in 0..1, u along the width from the left, v from the bottom row: u = 0.5 is world
    +X, u = 0.25 world +Y, v = 1 the zenith (Cycles' ``direction_to_equirectangular``)."""
    az, el = (0.5 - u) * 2 * np.pi, (v - 0.5) * np.pi
    return np.array([exact.cos(el) * exact.cos(az), exact.cos(el) * exact.sin(az), exact.sin(el)])
