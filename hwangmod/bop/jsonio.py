"""BOP JSON: byte-compatible with bop_toolkit's ``inout.save_json``, plus typed loaders and savers.

On disk: a dict is ``{\\n``, one ``  "key": json.dumps(value, sort_keys=True)`` line per item in key order
(int keys numerically), ``}`` with no trailing newline; a list likewise with ``[``/``]``. Values are plain
Python floats and ints (numpy scalars and arrays are converted, never rejected). In memory, loaders give
int keys and float64 numpy arrays: ``cam_K`` 3x3, ``cam_R_*`` 3x3, ``cam_t_*`` (3,), all mm.
"""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import numpy as np

from hwangmod.core.atomic import write_text_atomic
from hwangmod.core.errors import FormatError
from hwangmod.core.geometry import is_rotation


def to_plain(obj):
    """Recursively convert numpy arrays/scalars (float32, int64, bool_) to plain Python values."""
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_plain(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    return obj


def _sort_key(k):
    # Numeric-looking string keys sort numerically (the toolkit sorts int keys numerically).
    if isinstance(k, (int, np.integer)):
        return (0, int(k), "")
    if isinstance(k, str) and k.lstrip("-").isdigit():
        return (0, int(k), "")
    return (1, 0, str(k))


def dumps(content) -> str:
    """The exact text ``bop_toolkit_lib.inout.save_json`` writes (with int-like keys in numeric order)."""
    content = to_plain(content)
    if isinstance(content, dict):
        items = sorted(content.items(), key=lambda kv: _sort_key(kv[0]))
        lines = [f"  {json.dumps(str(k))}: {json.dumps(v, sort_keys=True)}" for k, v in items]
        return "{\n" + ",\n".join(lines) + ("\n" if lines else "") + "}"
    if isinstance(content, list):
        lines = [f"  {json.dumps(v, sort_keys=True)}" for v in content]
        return "[\n" + ",\n".join(lines) + ("\n" if lines else "") + "]"
    return json.dumps(content, sort_keys=True)


def save_json(path, content) -> None:
    """Write atomically (a temporary file renamed into place): readers and concurrent writers of the same
    content never see a half-written file."""
    write_text_atomic(path, dumps(content), encoding="ascii")


def _keys_to_int(d):
    return {(int(k) if isinstance(k, str) and k.lstrip("-").isdigit() else k): v for k, v in d.items()}


def load_json(path, keys_to_int: bool = False):
    """Load .json or .json.gz; a missing, unreadable or malformed file raises FormatError naming it."""
    path = Path(path)
    try:
        raw = gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_bytes()
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise FormatError("file not found", path) from None
    except (OSError, UnicodeDecodeError, EOFError) as exc:
        raise FormatError(f"cannot read: {exc}", path) from None
    try:
        return json.loads(text, object_hook=_keys_to_int if keys_to_int else None)
    except json.JSONDecodeError as exc:
        raise FormatError(f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})", path) from None


# ---------------------------------------------------------------- typed field readers


def _field(d, key, path, where):
    if not isinstance(d, dict):
        raise FormatError(f"expected an object, got {type(d).__name__}", path, where)
    if key not in d:
        raise FormatError(f"missing key '{key}'", path, where)
    return d[key]


def _floats(v, n, path, where):
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise FormatError(f"expected {n} numbers", path, where) from None
    if a.dtype == object or a.size != n or a.ndim != 1:
        raise FormatError(f"expected a list of {n} numbers, got {np.shape(v)}", path, where)
    if not np.all(np.isfinite(a)):
        raise FormatError("contains NaN or infinity", path, where)
    return a


def _number(v, path, where, integer=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
        raise FormatError(f"expected {'an integer' if integer else 'a number'}, got {v!r}", path, where)
    if not math.isfinite(v):
        raise FormatError("not finite", path, where)
    return v


def _image_dict(content, path):
    if not isinstance(content, dict):
        raise FormatError("expected an object keyed by image id", path)
    for k in content:
        if not isinstance(k, int):
            raise FormatError(f"image id {k!r} is not an integer", path)
    return content


# ---------------------------------------------------------------- camera.json


def load_camera(path) -> dict:
    """camera.json -> {width, height, K (3x3), depth_scale}."""
    d = load_json(path)
    vals = {k: _number(_field(d, k, path, k), path, k) for k in ("width", "height", "fx", "fy", "cx", "cy")}
    if int(vals["width"]) <= 0 or int(vals["height"]) <= 0:
        raise FormatError("width and height must be positive", path)
    K = np.array([[vals["fx"], 0, vals["cx"]], [0, vals["fy"], vals["cy"]], [0, 0, 1]], float)
    return {
        "width": int(vals["width"]),
        "height": int(vals["height"]),
        "K": K,
        "depth_scale": float(_number(d.get("depth_scale", 1.0), path, "depth_scale")),
    }


def save_camera(path, width: int, height: int, K, depth_scale: float) -> None:
    K = np.asarray(K, float)
    save_json(
        path,
        {
            "cx": float(K[0, 2]),
            "cy": float(K[1, 2]),
            "depth_scale": float(depth_scale),
            "fx": float(K[0, 0]),
            "fy": float(K[1, 1]),
            "height": int(height),
            "width": int(width),
        },
    )


# ---------------------------------------------------------------- scene_camera.json


def load_scene_camera(path) -> dict[int, dict]:
    """{im_id: {cam_K 3x3, depth_scale, [cam_R_w2c 3x3, cam_t_w2c (3,)], ...}} (mm)."""
    content = _image_dict(load_json(path, keys_to_int=True), path)
    out = {}
    for im_id, e in content.items():
        w = f"{im_id}"
        rec = dict(e) if isinstance(e, dict) else _field(e, "cam_K", path, w)
        rec["cam_K"] = _floats(_field(e, "cam_K", path, w), 9, path, f"{w}.cam_K").reshape(3, 3)
        rec["depth_scale"] = float(_number(_field(e, "depth_scale", path, w), path, f"{w}.depth_scale"))
        if "cam_R_w2c" in e or "cam_t_w2c" in e:
            rec["cam_R_w2c"] = _floats(_field(e, "cam_R_w2c", path, w), 9, path, f"{w}.cam_R_w2c").reshape(3, 3)
            rec["cam_t_w2c"] = _floats(_field(e, "cam_t_w2c", path, w), 3, path, f"{w}.cam_t_w2c")
        out[im_id] = rec
    return out


def save_scene_camera(path, scene_camera: dict) -> None:
    out = {}
    for im_id, e in scene_camera.items():
        rec = {"cam_K": np.asarray(e["cam_K"], float).reshape(9), "depth_scale": float(e["depth_scale"])}
        if e.get("cam_R_w2c") is not None:
            rec["cam_R_w2c"] = np.asarray(e["cam_R_w2c"], float).reshape(9)
            rec["cam_t_w2c"] = np.asarray(e["cam_t_w2c"], float).reshape(3)
        for k, v in e.items():
            if v is not None:  # an image without a world frame has no cam_R_w2c / cam_t_w2c keys at all
                rec.setdefault(k, v)
        out[int(im_id)] = rec
    save_json(path, out)


# ---------------------------------------------------------------- scene_gt.json


def _per_instance(path, parse) -> dict[int, list[dict]]:
    """A per-image file ({im_id: [instance, ...]}) parsed with ``parse(entry, where)`` per instance."""
    content = _image_dict(load_json(path, keys_to_int=True), path)
    out = {}
    for im_id, lst in content.items():
        if not isinstance(lst, list):
            raise FormatError("expected a list of instances", path, str(im_id))
        out[im_id] = [parse(e, f"{im_id}[{gt_id}]") for gt_id, e in enumerate(lst)]
    return out


ROTATION_RULES = ("strict", "nearest", "any")


def load_scene_gt(path, check_rotation: bool = True, rotations: str | None = None) -> dict[int, list[dict]]:
    """{im_id: [{obj_id, cam_R_m2c 3x3, cam_t_m2c (3,) mm}, ...]}. ``rotations`` (default ``"strict"``,
    ``"any"`` when ``check_rotation`` is False): ``strict`` raises FormatError for a cam_R_m2c that is not
    a rotation to 1e-4; ``nearest`` replaces a near-rotation (:mod:`hwangmod.bop.rotations`) by the
    nearest rotation and records its deviation in the entry's ``"rotation_deviation"``, and raises beyond
    ``NEAR_TOL``; ``any`` keeps every matrix as it is."""
    from hwangmod.bop import rotations as rot

    rule = rotations or ("strict" if check_rotation else "any")
    if rule not in ROTATION_RULES:
        raise ValueError(f"rotations must be one of {ROTATION_RULES}, got {rule!r}")

    def parse(e, w):
        R = _floats(_field(e, "cam_R_m2c", path, w), 9, path, f"{w}.cam_R_m2c").reshape(3, 3)
        dev = None
        if rule == "strict" and not is_rotation(R, tol=rot.STRICT_TOL):
            raise FormatError("cam_R_m2c is not a rotation (orthonormal, det +1)", path, w)
        if rule == "nearest":
            fixed = rot.orthonormalise(R)
            if fixed is None:
                raise FormatError(f"cam_R_m2c is not a rotation (deviation {rot.deviation(R):.3g} > "
                                  f"{rot.NEAR_TOL:g}, or det <= 0)", path, w)
            R, dev = fixed[0], (fixed[1] if fixed[1] > rot.EXACT_TOL else None)
        t = _floats(_field(e, "cam_t_m2c", path, w), 3, path, f"{w}.cam_t_m2c")
        obj_id = _number(_field(e, "obj_id", path, w), path, f"{w}.obj_id", integer=True)
        rec = dict(e)
        rec.update(obj_id=int(obj_id), cam_R_m2c=R, cam_t_m2c=t)
        if dev is not None:
            rec["rotation_deviation"] = dev
        return rec

    return _per_instance(path, parse)


def save_scene_gt(path, scene_gt: dict) -> None:
    out = {}
    for im_id, lst in scene_gt.items():
        recs = []
        for e in lst:
            rec = {
                "cam_R_m2c": np.asarray(e["cam_R_m2c"], float).reshape(9),
                "cam_t_m2c": np.asarray(e["cam_t_m2c"], float).reshape(3),
                "obj_id": int(e["obj_id"]),
            }
            if e.get("ripeness") is not None:  # hwangmod's extra key, ignored by the toolkit's load_scene_gt
                rec["ripeness"] = round(float(e["ripeness"]), 6)
            recs.append(rec)
        out[int(im_id)] = recs
    save_json(path, out)


# ---------------------------------------------------------------- scene_gt_info.json



def load_scene_gt_info(path) -> dict[int, list[dict]]:
    """{im_id: [{bbox_obj, bbox_visib, px_count_all, px_count_valid, px_count_visib, visib_fract}, ...]}."""

    def parse(e, w):
        rec = {}
        for k in ("bbox_obj", "bbox_visib"):
            v = _field(e, k, path, w)
            if not (isinstance(v, list) and len(v) == 4 and all(isinstance(x, int) for x in v)):
                raise FormatError(f"{k} must be 4 integers, got {v!r}", path, w)
            rec[k] = list(v)
        for k in ("px_count_all", "px_count_valid", "px_count_visib"):
            rec[k] = int(_number(_field(e, k, path, w), path, f"{w}.{k}", integer=True))
        rec["visib_fract"] = float(_number(_field(e, "visib_fract", path, w), path, f"{w}.visib_fract"))
        return rec

    return _per_instance(path, parse)


def save_scene_gt_info(path, gt_info: dict) -> None:
    save_json(path, {int(k): v for k, v in gt_info.items()})


# ---------------------------------------------------------------- models_info.json


def load_models_info(path) -> dict[int, dict]:
    """{obj_id: {diameter, min_x.., size_x.., [symmetries_discrete: [4x4], symmetries_continuous]}} (mm)."""
    content = load_json(path, keys_to_int=True)
    if not isinstance(content, dict):
        raise FormatError("expected an object keyed by obj_id", path)
    out = {}
    for obj_id, e in content.items():
        if not isinstance(obj_id, int):
            raise FormatError(f"obj_id {obj_id!r} is not an integer", path)
        w = str(obj_id)
        rec = dict(e) if isinstance(e, dict) else {}
        for k in ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z"):
            rec[k] = float(_number(_field(e, k, path, w), path, f"{w}.{k}"))
        if "symmetries_discrete" in e:
            rec["symmetries_discrete"] = [
                _floats(s, 16, path, f"{w}.symmetries_discrete").reshape(4, 4) for s in e["symmetries_discrete"]
            ]
        if "symmetries_continuous" in e:
            syms = []
            for s in e["symmetries_continuous"]:
                syms.append(
                    {
                        "axis": _floats(_field(s, "axis", path, w), 3, path, f"{w}.axis"),
                        "offset": _floats(_field(s, "offset", path, w), 3, path, f"{w}.offset"),
                    }
                )
            rec["symmetries_continuous"] = syms
        out[obj_id] = rec
    return out


def save_models_info(path, models_info: dict) -> None:
    out = {}
    for obj_id, e in models_info.items():
        rec = {k: float(v) for k, v in e.items() if k not in ("symmetries_discrete", "symmetries_continuous")}
        if e.get("symmetries_discrete"):
            rec["symmetries_discrete"] = [np.asarray(s, float).reshape(16) for s in e["symmetries_discrete"]]
        if e.get("symmetries_continuous"):
            rec["symmetries_continuous"] = [
                {"axis": np.asarray(s["axis"], float), "offset": np.asarray(s["offset"], float)}
                for s in e["symmetries_continuous"]
            ]
        out[int(obj_id)] = rec
    save_json(path, out)


# ---------------------------------------------------------------- test targets


def load_targets(path, version: str = "bop19") -> list[dict]:
    content = load_json(path)
    if not isinstance(content, list):
        raise FormatError("expected a list of targets", path)
    keys = ("im_id", "inst_count", "obj_id", "scene_id") if version == "bop19" else ("im_id", "scene_id")
    for i, e in enumerate(content):
        for k in keys:
            _number(_field(e, k, path, f"[{i}]"), path, f"[{i}].{k}", integer=True)
    return content
