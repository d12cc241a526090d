"""Shared fixtures: repo paths, a tiny job writer, and the optional-bpy skip marker."""

import importlib.util
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
HAS_BPY = importlib.util.find_spec("bpy") is not None
if HAS_BPY:
    # bpy must be imported before pymeshlab in one process: both bundle Embree, and pymeshlab's copy
    # shadows symbols bpy needs (ImportError: undefined symbol rtcGetSceneTraversable).
    import bpy  # noqa: F401

needs_bpy = pytest.mark.skipif(not HAS_BPY, reason="needs bpy (pip install hwangmod[render])")


def write_job(tmp_path, name="job", scenes=2, views=2, width=128, height=96, samples=4, scene="volume", extra=""):
    """A tiny job spec using the repo's default meshes and presets; no denoiser unless ``extra`` names one
    (a preset's own default denoiser would cost ~0.4 s an image even at test sizes). ``extra``: TOML lines
    appended after the [render] keys (more render keys, then any further sections)."""
    from hwangmod.farm.job import job_toml

    p = Path(tmp_path) / f"{name}.toml"
    if "denoiser" not in extra:
        extra = 'denoiser = "none"\n' + extra
    p.write_text(job_toml(
        job={"name": name, "scenes": scenes, "views": views, "seed": 7, "scene": REPO / "scenes" / f"{scene}.toml",
             "output": Path(tmp_path) / f"out-{name}", "models": REPO / "meshes" / "models",
             "occluders": REPO / "meshes" / "occluders"},
        render={"width": width, "height": height, "samples": samples, "adaptive_threshold": 0.0}) + extra)
    return p


def label_bytes(p):
    """A label file's bytes; scene_spec.json without its made_with record (the job's settings: a job that
    only changes the RGB, e.g. its samples or pixel filter, records so there by design)."""
    if p.name == "scene_spec.json":
        import json

        d = json.loads(p.read_text())
        d.pop("made_with", None)
        return json.dumps(d, sort_keys=True).encode()
    return p.read_bytes()
