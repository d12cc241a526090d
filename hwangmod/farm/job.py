"""Job specs (jobs/*.toml): how much to render, where, with which seed and settings.

Paths in a job are relative to the job file. Camera intrinsics default to an Intel RealSense D435i
colour stream at 640x480 (fx = fy = 615, principal point at the image centre, OpenCV convention).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

from hwangmod.bop import jsonio, layout
from hwangmod.bop.dataset import load_classes
from hwangmod.bop.layout import eval_models_beside
from hwangmod.core.classes import ClassMap
from hwangmod.core.config import Field as F
from hwangmod.core.config import load_toml, non_negative, positive, unit_interval, validate
from hwangmod.core.errors import SpecError
from hwangmod.render import ENGINES
from hwangmod.render.device import DEVICES as RENDER_DEVICES
from hwangmod.scene.presets import load_preset
from hwangmod.scene.render_settings import RENDER_QUALITY
from hwangmod.scene.spec import SamplingInputs
from hwangmod.sensor import effects

D435_FX = 615.0  # colour stream at 640x480
# the RGB quality when neither the job nor its scene preset's [render] sets a key (see load_job)
QUALITY_DEFAULTS = {"samples": 32, "adaptive_threshold": 0.02, "denoiser": "none", "light_bounces": 4}

SCHEMA = {
    "job": {
        "name": F(str, "job"),
        "dataset": F(str, "hwangmod"),
        "split": F(str, "train_pbr"),
        "scenes": F(int, 10, positive),
        "views": F(int, 2, positive),
        "seed": F(int, 0, non_negative),
        "scene": F(str, required=True),
        "output": F(str, "out/dataset"),
        "models": F(str, "meshes/models"),
        "models_eval": F(str, ""),
        "occluders": F(str, "meshes/occluders"),
    },
    "render": {
        "engine": F("choice", "cycles", choices=ENGINES),
        "width": F(int, 640, positive),
        "height": F(int, 480, positive),
        **{k: replace(f, default=QUALITY_DEFAULTS[k]) for k, f in RENDER_QUALITY.items()},  # samples .. bounces
        "threads": F(int, 0, non_negative),
        "device": F("choice", "auto", choices=RENDER_DEVICES),  # Cycles: auto (OptiX, CUDA, else CPU), cpu, cuda, optix
        "filter_width": F(float, 1.5, positive),  # RGB pixel filter width (px); labels: see render/blender.py
        "pixel_filter": F("choice", "blackman_harris", choices=("blackman_harris", "gaussian", "box")),
        "depth_scale": F(float, 0.1, positive),
        "jpeg_quality": F(int, 95, lambda q: None if 1 <= q <= 100 else "must be within 1..100"),  # rgb/ JPEGs
    },
    "camera": {
        "fx": F(float, None, positive),
        "fy": F(float, None, positive),
        "cx": F(float, None),
        "cy": F(float, None),
    },
    "annotate": {
        "visibility": F("choice", "instance", choices=("instance", "depth_test")),
        "delta_mm": F(float, 15.0, positive),
        "min_visib_fract": F(float, 0.0, unit_interval),
    },
    "depth_noise": {
        "enabled": F(bool, False),
        "subpixel": F(float, 0.08, non_negative),
        "baseline_mm": F(float, 50.0, positive),
        "edge_threshold_mm": F(float, 40.0, positive),
        "dropout": F(float, 0.01, unit_interval),
        "min_mm": F(float, 105.0, non_negative),
        "max_mm": F(float, 10000.0, positive),
    },
    # consecutive frames along a camera trajectory, fruit fixed in the world (tracking ground truth)
    "sequence": {
        "enabled": F(bool, False),
        "trajectory": F("choice", "approach", choices=("approach", "row")),
        "start_mm": F(float, 900.0, positive),  # approach: start distance; row: distance to the row
        "end_mm": F(float, 150.0, positive),  # approach: end distance
        "length_mm": F(float, 600.0, positive),  # row: distance driven
        "elevation_deg": F(float, 10.0),
    },
    # camera effects on the RGB only (sensor noise, exposure, white balance, vignetting, DoF, motion blur,
    # JPEG quality), every one off by default: see hwangmod/sensor/effects.py
    "effects": effects.SCHEMA,
}


@dataclass
class JobSpec:
    path: Path
    job: dict
    render: dict
    camera: dict
    annotate: dict
    depth_noise: dict
    preset: dict
    sequence: dict = None
    effects: dict = None

    @property
    def out(self) -> Path:
        return Path(self.job["output"])

    def K(self):
        from hwangmod.core.geometry import intrinsics

        c = self.camera
        return intrinsics(c["fx"], c["fy"], c["cx"], c["cy"])

    def classes(self) -> ClassMap:
        """The job's class map: ``<models>/classes.json`` checked against its models (absent: obj 1 ripe,
        obj 2 unripe), limited to the preset's ``[fruit] classes``; it iterates like the sorted obj_ids the
        job renders. A map naming a model that does not exist, or an unknown class, is a FormatError
        naming the file (exit 2); a class without a model a SpecError on ``fruit.classes``."""
        models = Path(self.job["models"])
        info = models / layout.MODELS_INFO
        obj_ids = sorted(jsonio.load_models_info(info)) if info.exists() else None
        cm = load_classes(models, obj_ids)
        wanted = set(self.preset["fruit"]["classes"])
        keep = [o for o in cm if cm[o] in wanted]
        missing = sorted(wanted - {cm[o] for o in keep})
        if missing:
            raise SpecError(f"class {missing[0]!r} has no model in {models}", self.path, "fruit.classes")
        return cm.restrict(keep)

    def assets(self, classes: ClassMap | None = None):
        """The meshes the job's scenes are built from (:class:`hwangmod.scene.assets.SceneAssets`): the
        models of ``classes`` (default :meth:`classes`), their eval models and the occluder meshes."""
        from hwangmod.scene.assets import load_assets

        j = self.job
        return load_assets(j["models"], j["occluders"], self.classes() if classes is None else classes,
                           j["models_eval"], self.path)

    def sampling(self) -> SamplingInputs:
        """What the scene sampler takes from this job: seed, views per scene, image size, K and the
        ``[sequence]`` settings (None unless sequences are enabled)."""
        seq = self.sequence if self.sequence and self.sequence.get("enabled") else None
        return SamplingInputs(seed=int(self.job["seed"]), views=int(self.job["views"]), width=int(self.render["width"]),
                              height=int(self.render["height"]), K=self.K(), sequence=dict(seq) if seq else None)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, (str, Path)):
        return json.dumps(str(v))  # a JSON string is a TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__}: {v!r}")


def job_toml(**sections) -> str:
    """A job spec's TOML text: one keyword per section of :data:`SCHEMA` (``job``, ``render``, ``camera``,
    ``annotate``, ``depth_noise``, ``sequence``, ``effects``), each a {key: value} dict of plain values
    (str or Path, int, float, bool, lists of them); sections and keys in the order given, None values left
    out. An unknown section or key is a ValueError (a typo in a test or benchmark, not a user's job).
    Paths are written as given: relative ones resolve against the folder the job file is saved in.

    >>> job_toml(job={"scene": "scenes/volume.toml", "scenes": 2}, render={"engine": "raster"})
    '[job]\\nscene = "scenes/volume.toml"\\nscenes = 2\\n\\n[render]\\nengine = "raster"\\n'
    """
    parts = []
    for name, keys in sections.items():
        if name not in SCHEMA:
            raise ValueError(f"unknown job section [{name}] (known: {', '.join(SCHEMA)})")
        bad = [k for k in keys if k not in SCHEMA[name]]
        if bad:
            raise ValueError(f"unknown key {bad[0]!r} in [{name}]")
        parts.append(f"[{name}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in keys.items() if v is not None))
    return "\n".join(parts)


def _resolve(base: Path, p: str) -> str:
    q = Path(p)
    return str(q if q.is_absolute() else (base / q).resolve())


def load_job(path, out=None, scenes=None, seed=None, threads=None) -> JobSpec:
    """Read and check a job spec. The RGB quality keys (samples, adaptive_threshold, denoiser,
    light_bounces) come from the job's [render], else its scene preset's [render], else QUALITY_DEFAULTS;
    ``JobSpec.render["quality_from"]`` says which, key by key."""
    path = Path(path)
    raw = load_toml(path)
    d = validate(raw, SCHEMA, path)
    set_by_job = set(raw.get("render", {}))
    base = path.parent
    j = d["job"]
    for k in ("scene", "output", "models", "occluders"):
        j[k] = _resolve(base, j[k])
    j["models_eval"] = _resolve(base, j["models_eval"]) if j["models_eval"] else str(eval_models_beside(j["models"]))
    if out is not None:
        j["output"] = str(Path(out).resolve())
    if scenes is not None:
        if scenes < 1:
            raise SpecError(f"--scenes must be at least 1, got {scenes}")
        j["scenes"] = scenes
    if seed is not None:
        j["seed"] = seed
    if not isinstance(j["seed"], int) or j["seed"] < 0:
        raise SpecError(f"the seed must be a whole number 0 or more, got {j['seed']}"
                        + (" (--seed)" if seed is not None else ""), path, None if seed is not None else "job.seed")
    if threads is not None:
        if threads < 0:
            raise SpecError(f"--threads must be 0 (all cores) or more, got {threads}")
        d["render"]["threads"] = threads
    if j["views"] > 1000:
        raise SpecError("a scene folder holds at most 1000 images", path, "job.views")
    if "_" in j["dataset"] or "-" in j["dataset"]:
        raise SpecError("BOP dataset names contain neither '_' nor '-'", path, "job.dataset")
    r, c = d["render"], d["camera"]
    c["fx"] = c["fx"] or D435_FX * r["width"] / 640.0
    c["fy"] = c["fy"] or c["fx"]
    c["cx"] = (r["width"] - 1) / 2.0 if c["cx"] is None else c["cx"]
    c["cy"] = (r["height"] - 1) / 2.0 if c["cy"] is None else c["cy"]
    for k in ("models", "occluders"):
        if not Path(j[k]).is_dir():
            raise SpecError(f"folder {j[k]} does not exist", path, f"job.{k}")
    if not Path(j["scene"]).is_file():
        raise SpecError(f"scene preset {j['scene']} does not exist", path, "job.scene")
    effects.check_config(d["effects"], path)
    preset = load_preset(j["scene"])
    r["quality_from"] = {}
    for k in RENDER_QUALITY:
        if k not in set_by_job and preset["render"][k] is not None:
            r[k] = preset["render"][k]
        r["quality_from"][k] = "job" if k in set_by_job else "preset" if preset["render"][k] is not None else "default"
    return JobSpec(path, j, r, c, d["annotate"], d["depth_noise"], preset, d["sequence"], d["effects"])
