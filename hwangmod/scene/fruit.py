"""Fruit kinds: the ``[fruit]`` preset section, which model (class and size) each fruit is, and its peel.

Lengths in mm, angles in degrees; hue shifts are fractions of the hue circle; ripeness is an index in 0..1
(0 green, 1 orange).

A fruit's class is drawn from the preset's ``classes`` / ``class_weights`` on the scene's main generator
(one draw, as before sizes existed); its model among that class's models (the job's models folder and its
``classes.json``, e.g. meshes/sizes/models with three sizes per class) and every new appearance key
(ripeness, peel detail) on the scene's own ``fruit_variety`` stream, so a preset with the default
two-model folder keeps its poses and masks.

Ripeness: a ripe fruit draws r uniformly in ``ripeness_ripe``, an unripe one in ``ripeness_unripe``; the
class is the one r implies, ``r >= ripeness_threshold`` -> ripe (:func:`hwangmod.core.classes.ripeness_class`),
so the ranges must lie on their side of the threshold.

Preset keys (``[fruit]``), besides placement:

=====================  ==============  ==========================================================
key                    default         meaning
=====================  ==============  ==========================================================
ripeness_threshold     0.5             r >= threshold is "ripe"
ripeness_ripe          [0.55, 1.0]     r range of ripe fruit (>= threshold)
ripeness_unripe        [0.0, 0.45]     r range of unripe fruit (< threshold)
gland_mm               [0.8, 1.4]      oil-gland spacing of the peel's micro-relief (bump only)
blemish                [0.0, 0.35]     spot / blemish coverage 0..1 (darker, brownish patches)
wind_scar_prob         0.2             share of fruit with a wind scar (a pale russet streak)
sooty_mould_prob       0.15            share of fruit with a sooty-mould smudge
calyx_mm               [3.5, 5.5]      radius of the dark-green star-shaped calyx at the +Z pole
cultivar               "any"           "orange" (65-90 mm), "mandarin" (50-70 mm) or "any": the size
                                       range (:data:`CULTIVAR_SIZES_MM`) a fruit's model is drawn from
size_mm                (unset)         [min, max] fruit diameter in mm: overrides the cultivar's range
=====================  ==============  ==========================================================

Fruit size (``cultivar`` / ``size_mm``): a fruit's diameter is its model's equatorial diameter, the larger
of its x and y extents (mm; the stem axis is +Z), :func:`fruit_diameter_mm`. A BOP pose is a rotation and a
translation, with no scale, so sizes come from the job's size-variant models (e.g. meshes/sizes/models:
three per class, 50-74 mm): each class draws among its models whose diameter lies in the range, and a
class with none there is a SpecError naming the key. ``"any"`` without ``size_mm`` keeps every model
(and the scenes of presets that do not set these keys).
"""

from __future__ import annotations

import numpy as np

from hwangmod.bop.dataset import load_classes
from hwangmod.core import exact
from hwangmod.core.classes import CLASS_ORDER, DEFAULT_CLASSES
from hwangmod.core.config import Field as F
from hwangmod.core.config import non_negative, positive, unit_interval
from hwangmod.core.errors import SpecError
from hwangmod.core.geometry import rot_about
from hwangmod.scene.draws import count_check, stream_rng, uniform

BUMP_STRENGTH = (0.05, 0.3)  # peel bump strength range
CULTIVAR_SIZES_MM = {"any": None, "orange": (65.0, 90.0), "mandarin": (50.0, 70.0)}  # fruit diameter ranges


def _classes(v):
    bad = [c for c in v if c not in CLASS_ORDER]
    return f"unknown class {bad[0]!r} (known: {', '.join(CLASS_ORDER)})" if bad else None


SCHEMA = {
    "classes": F("list", ["ripe", "unripe"], _classes),
    "class_weights": F("floats", [1.0, 1.0], non_negative),
    "count": F("range", [4, 10], count_check),
    "volume_mm": F(float, 300.0, positive),
    "orientation": F("choice", "uniform", choices=("uniform", "stem_up")),
    "tilt_deg": F(float, 25.0, non_negative),
    "clearance_mm": F(float, 0.5, non_negative),
    "hue_jitter": F(float, 0.03, unit_interval),
    "value_jitter": F(float, 0.12, unit_interval),
    "roughness": F("range", [0.3, 0.55], unit_interval),
    "ripeness_threshold": F(float, 0.5, unit_interval),
    "ripeness_ripe": F("range", [0.55, 1.0], unit_interval),
    "ripeness_unripe": F("range", [0.0, 0.45], unit_interval),
    "gland_mm": F("range", [0.8, 1.4], positive),
    "blemish": F("range", [0.0, 0.35], unit_interval),
    "wind_scar_prob": F(float, 0.2, unit_interval),
    "sooty_mould_prob": F(float, 0.15, unit_interval),
    "calyx_mm": F("range", [3.5, 5.5], positive),
    "cultivar": F("choice", "any", choices=tuple(CULTIVAR_SIZES_MM)),
    "size_mm": F("range", None, positive),
}


def fruit_diameter_mm(mesh) -> float:
    """A fruit model's equatorial diameter (mm): the larger of its x and y extents (the stem is +Z)."""
    v = np.asarray(mesh.vertices, float)
    ext = v.max(0) - v.min(0)
    return float(max(ext[0], ext[1]))


def size_range(fr: dict):
    """The [fruit] size range (min, max) in mm, or None for every model."""
    if fr.get("size_mm") is not None:
        return tuple(fr["size_mm"])
    return CULTIVAR_SIZES_MM[fr.get("cultivar", "any")]


def check(fr: dict, path=None) -> None:
    """Cross-key rules of ``[fruit]``: each ripeness range on its side of the threshold (SpecError)."""
    t = fr["ripeness_threshold"]
    if fr["ripeness_ripe"][0] < t:
        raise SpecError(f"ripeness_ripe {fr['ripeness_ripe']} must lie at or above ripeness_threshold {t}",
                        path, "fruit.ripeness_ripe")
    if fr["ripeness_unripe"][1] >= t:
        raise SpecError(f"ripeness_unripe {fr['ripeness_unripe']} must lie below ripeness_threshold {t}",
                        path, "fruit.ripeness_unripe")


def _defaults(fr: dict) -> dict:
    """``fr`` with the defaults of keys a hand-made section lacks (tests, older callers)."""
    return {**{k: f.default for k, f in SCHEMA.items()}, **fr}


def _class_map(assets):
    """The class map of the assets' models folder (its classes.json), limited to the loaded models."""
    d = getattr(assets, "models_dir", "")
    if d:  # the folder's map (checked against its models by the job), limited to the models loaded
        return load_classes(d).restrict(assets.models)
    return DEFAULT_CLASSES.restrict(assets.models)


def mean_value(colors) -> float | None:
    """Mean HSV value (max of R, G, B, 0..1) of a model's vertex colours; None without colours."""
    if colors is None or len(colors) == 0:
        return None
    return round(float(np.asarray(colors, float).max(axis=1).mean() / 255.0), 6)


def stem_up(rng, tilt_deg: float) -> np.ndarray:
    """A hanging fruit's rotation (model -> world): stem (+Z of the model) up, tilted by up to ``tilt_deg``
    degrees towards a random horizontal axis, random yaw. Three draws from ``rng``: yaw, axis, tilt."""
    yaw = rot_about([0, 0, 1], rng.uniform(0, 2 * np.pi))
    axis = np.array([exact.cos(a := rng.uniform(0, 2 * np.pi)), exact.sin(a), 0.0])
    return exact.mm(rot_about(axis, exact.radians(rng.uniform(0, tilt_deg))), yaw)


class FruitKinds:
    """The preset's fruit classes and their weights: :meth:`draw_obj_id` picks a fruit's class (main
    generator) and model (``fruit_variety`` stream), then :meth:`appearance` its peel (main generator for
    the original four keys, the stream for ripeness and peel detail)."""

    def __init__(self, fr: dict, assets, job_seed: int = 0, scene_index: int = 0):
        self.fr = fr = _defaults(fr)
        check(fr)
        self.classes = _class_map(assets)
        self.names = list(fr["classes"])
        self.models = {c: [o for o in self.classes.obj_ids_of(c) if o in assets.models] for c in self.names}
        empty = [c for c, m in self.models.items() if not m]
        if empty:
            raise SpecError(f"class {empty[0]!r} has no model in the job's models folder", None, "fruit.classes")
        self._sized(assets, size_range(fr), "fruit.size_mm" if fr.get("size_mm") is not None else "fruit.cultivar")
        w = np.resize(np.asarray(fr["class_weights"], float), len(self.names))
        self.weights = w / w.sum() if w.sum() > 0 else np.full(len(self.names), 1 / len(self.names))
        self.var = stream_rng(job_seed, scene_index, "fruit_variety")
        self.model_value = {o: mean_value(getattr(s.mesh, "colors", None)) for o, s in assets.models.items()}

    def _sized(self, assets, rng_mm, key) -> None:
        """Keep each class's models whose diameter lies in ``rng_mm`` (mm; None keeps all)."""
        if rng_mm is None:
            return
        lo, hi = rng_mm
        d = {o: fruit_diameter_mm(s.mesh) for o, s in assets.models.items()}
        for c, models in self.models.items():
            kept = [o for o in models if lo <= d[o] <= hi]
            if not kept:
                have = ", ".join(f"{d[o]:.1f}" for o in models)
                raise SpecError(f"class {c!r} has no model of {lo:g}-{hi:g} mm in the job's models folder "
                                f"(its models measure {have} mm)", None, key)
            self.models[c] = kept

    def draw_obj_id(self, rng) -> int:
        """The next fruit's obj_id: its class by one draw from ``rng``, its size model from the stream."""
        models = self.models[self.names[int(rng.choice(len(self.names), p=self.weights))]]
        return int(models[0] if len(models) == 1 else models[int(self.var.integers(len(models)))])

    def appearance(self, rng, obj_id: int) -> dict:
        """The fruit's peel appearance (see :class:`hwangmod.scene.spec.Appearance`)."""
        fr, v = self.fr, self.var
        app = {
            "hue_shift": float(rng.uniform(-fr["hue_jitter"], fr["hue_jitter"])),
            "value_scale": float(1.0 + rng.uniform(-fr["value_jitter"], fr["value_jitter"])),
            "roughness": uniform(rng, fr["roughness"]),
            "bump": float(rng.uniform(*BUMP_STRENGTH)),
        }
        cls = self.classes.name(obj_id)
        r = uniform(v, fr["ripeness_ripe"] if cls == "ripe" else fr["ripeness_unripe"])
        app.update({
            "ripeness": r,
            "peel_seed": float(v.uniform(0.0, 1000.0)),
            "gland_mm": uniform(v, fr["gland_mm"]),
            "blemish": uniform(v, fr["blemish"]),
            "wind_scar": float(v.uniform(0.3, 1.0)) if v.random() < fr["wind_scar_prob"] else 0.0,
            "sooty_mould": float(v.uniform(0.2, 0.8)) if v.random() < fr["sooty_mould_prob"] else 0.0,
            "calyx_mm": uniform(v, fr["calyx_mm"]),
        })
        if self.model_value.get(obj_id) is not None:
            app["model_value"] = self.model_value[obj_id]
        return app
