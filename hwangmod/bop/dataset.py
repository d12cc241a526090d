"""Loaders over whole scenes and datasets: what most callers want in one call.

* :func:`load_scene` — scene_camera + scene_gt (+ scene_gt_info) of one scene folder;
* :func:`load_models` — models_info and the model PLYs of a models folder;
* :func:`load_min_visib_fract` — the visibility threshold a split's valid poses were made with;
* :func:`save_scene_tracks` / :func:`load_scene_tracks` — hwangmod's tracking ground truth;
* :func:`require_same_models` — the check that datasets being merged or mixed share their models;
* :func:`load_classes` / :func:`dataset_classes` — the class map (classes.json), the one reader of it.

Units as in the files: mm, OpenCV camera frame.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from hwangmod.bop import jsonio
from hwangmod.bop.layout import (
    CLASSES_JSON,
    MODEL_KINDS,
    MODELS,
    MODELS_EVAL,
    MODELS_INFO,
    DatasetLayout,
    SceneLayout,
    model_name,
)
from hwangmod.core.classes import ClassMap, as_class_map, parse_classes
from hwangmod.core.errors import FormatError, HwangmodError


@dataclass
class SceneData:
    """One scene's JSON files, keyed by im_id: camera {cam_K, depth_scale, ...}, gt [...], gt_info [...]."""

    layout: SceneLayout
    camera: dict[int, dict]
    gt: dict[int, list[dict]]
    gt_info: dict[int, list[dict]] | None

    @property
    def im_ids(self) -> list[int]:
        return sorted(self.gt)

    def rotation_fixes(self) -> tuple[int, float]:
        """(how many cam_R_m2c were replaced by their nearest rotation on loading, the largest deviation
        among them); (0, 0.0) unless loaded with ``rotations="nearest"`` (:mod:`hwangmod.bop.rotations`)."""
        devs = [g["rotation_deviation"] for lst in self.gt.values() for g in lst if "rotation_deviation" in g]
        return len(devs), max(devs, default=0.0)


def load_scene(sl: SceneLayout, gt_info: bool = True, check_rotation: bool = True,
               rotations: str | None = None) -> SceneData:
    """scene_camera.json + scene_gt.json (+ scene_gt_info.json when ``gt_info``) of one scene;
    ``rotations``: the cam_R_m2c rule of :func:`hwangmod.bop.jsonio.load_scene_gt` (``"nearest"``:
    near-rotations of other tools' files projected onto SO(3))."""
    camera = jsonio.load_scene_camera(sl.scene_camera)  # this order: the first bad file is the one reported
    gt = jsonio.load_scene_gt(sl.scene_gt, check_rotation=check_rotation, rotations=rotations)
    info = jsonio.load_scene_gt_info(sl.scene_gt_info) if gt_info else None
    return SceneData(sl, camera, gt, info)


def load_models(models_dir, obj_ids=None, toolkit_types: bool = False) -> tuple[dict[int, dict], dict]:
    """-> (models_info {obj_id: record}, {obj_id: MeshData}) of a models folder (``models/`` or
    ``models_eval/``). ``obj_ids`` defaults to every obj_id of models_info.json. Raises FormatError
    naming the file for a missing models_info.json, an obj_id it lacks, or a missing/bad PLY."""
    from hwangmod.bop.ply import read_ply_strict

    d = Path(models_dir)
    info_path = d / MODELS_INFO
    if not info_path.exists():
        raise FormatError(f"{MODELS_INFO} is missing (run hwangmod mesh prepare)", d)
    info = jsonio.load_models_info(info_path)
    meshes = {}
    for o in sorted(info) if obj_ids is None else obj_ids:
        if o not in info:
            raise FormatError(f"obj_id {o} is not in {MODELS_INFO}", info_path)
        p = d / model_name(o)
        if not p.exists():
            raise FormatError(f"model {model_name(o)} is missing", d)
        meshes[o] = read_ply_strict(p, toolkit_types=toolkit_types)
    return info, meshes


def eval_models_dir(dl: DatasetLayout) -> Path:
    """models_eval/ when it has a models_info.json, else models/ (the evaluators' models)."""
    return dl.models_dir(MODELS_EVAL) if dl.models_info(MODELS_EVAL).exists() else dl.models_dir(MODELS)


def model_obj_ids(dl: DatasetLayout) -> list[int]:
    """The obj_ids of a dataset's models/models_info.json."""
    return sorted(jsonio.load_models_info(dl.models_info()))


def load_classes(folder, obj_ids=None) -> ClassMap:
    """The class map of ``folder`` (a dataset root or a job's models folder) from its classes.json.

    Absent: the default (obj 1 ripe, obj 2 unripe; restricted to ``obj_ids`` when given). The classes may
    have any names (:func:`hwangmod.core.classes.valid_class_name`). ``obj_ids``: the models that exist; a
    map naming an obj_id outside them, or leaving one of them without a class, raises FormatError naming
    the file, as does a file that is not JSON or whose class name is not a name (empty, white space, ...)."""
    p = Path(folder) / CLASSES_JSON
    if not p.exists():
        return as_class_map(obj_ids) if obj_ids is not None else as_class_map([1, 2])
    try:
        cm = parse_classes(jsonio.load_json(p))
    except ValueError as exc:
        raise FormatError(str(exc), p) from None
    if obj_ids is not None:
        have = {int(o) for o in obj_ids}
        missing = [o for o in cm if o not in have]
        if missing:
            raise FormatError(f"obj_id {missing[0]} ({cm[missing[0]]}) names a model that does not exist "
                              f"({model_name(missing[0])} is not among the models)", p)
        unmapped = sorted(have - set(cm))
        if unmapped:
            raise FormatError(f"model {model_name(unmapped[0])} has no class in {CLASSES_JSON}", p)
    return cm


def dataset_classes(root) -> ClassMap:
    """The class map of a dataset (:func:`classes_for` with its models/models_info.json obj_ids, when the
    dataset has one, and its generator, :mod:`hwangmod.bop.provenance`)."""
    from hwangmod.bop.provenance import dataset_by_hwangmod

    dl = DatasetLayout(root)
    obj_ids = model_obj_ids(dl) if dl.models_info().exists() else None
    return classes_for(dl.root, obj_ids, dataset_by_hwangmod(dl.root))


def classes_for(root, obj_ids, by_hwangmod: bool) -> ClassMap:
    """The class map of a dataset. hwangmod's datasets: :func:`load_classes` (classes.json, else the
    citrus default; an obj_id without a class is an error). Other tools' datasets are citrus only where
    classes.json says so: every obj_id that it does not map (all of them without the file) is a class of
    its own, named ``obj_XXXXXX`` (:meth:`ClassMap.name`). In both, classes.json may name any classes
    ("lemon", "leaf_marker"); one naming a missing model or holding a bad name raises FormatError."""
    if by_hwangmod:
        return load_classes(root, obj_ids)
    p = Path(root) / CLASSES_JSON
    cm = load_classes(root, None) if p.exists() else ClassMap({})
    if obj_ids is not None and p.exists():
        missing = [o for o in cm if o not in {int(x) for x in obj_ids}]
        if missing:
            raise FormatError(f"obj_id {missing[0]} ({cm[missing[0]]}) names a model that does not exist "
                              f"({model_name(missing[0])} is not among the models)", p)
    own = {int(o): cm.name(o) for o in (obj_ids if obj_ids is not None else cm)}
    return ClassMap(own)


def unmapped_obj_ids(root, obj_ids) -> list[int]:
    """The obj_ids that the dataset's classes.json leaves without a class ([] without the file)."""
    p = Path(root) / CLASSES_JSON
    if not p.exists():
        return []
    cm = load_classes(root, None)
    return sorted(int(o) for o in obj_ids if int(o) not in cm)


def read_min_visib_fract(dl: DatasetLayout, split: str) -> float | None:
    """The ``min_visib_fract`` a split was made with, from its valid_poses_summary.json; None when the
    file is absent (0.0 when it lacks the key); FormatError naming the file when it is not a summary."""
    p = dl.valid_poses_summary(split)
    if not p.exists():
        return None
    d = jsonio.load_json(p)
    try:
        return float(d.get("min_visib_fract", 0.0))
    except (AttributeError, TypeError, ValueError):
        raise FormatError("expected an object with a numeric 'min_visib_fract'", p) from None


def load_min_visib_fract(dl: DatasetLayout, split: str) -> float:
    """:func:`read_min_visib_fract`, lenient: 0.0 (the default rule, visible = visib_fract > 0) when the
    file is absent or unreadable (validate reports a bad file)."""
    try:
        v = read_min_visib_fract(dl, split)
    except FormatError:
        return 0.0
    return 0.0 if v is None else v


# ---------------------------------------------------------------- scene_tracks.json


def track_id(gt_id: int) -> int:
    """The track id of fruit ``gt_id`` in a sequence scene (MOT ids start at 1)."""
    return int(gt_id) + 1


def scene_track_ids(sl: SceneLayout) -> dict[int, int]:
    """{gt_id: track id} from a scene's scene_tracks.json ({} for a scene without one: use
    :func:`track_id`, since every fruit keeps its gt_id in every image of a hwangmod scene)."""
    t = load_scene_tracks(sl)
    return t["tracks"] if t else {}


def save_scene_tracks(sl: SceneLayout, trajectory: str, frames, obj_ids) -> None:
    """scene_tracks.json of a sequence scene: fruit ``g`` (gt_id) keeps its gt_id in every image and has
    track id g + 1; ``frames`` are the image ids in time order; ``obj_ids[g]`` its class."""
    jsonio.save_json(sl.scene_tracks, {
        "trajectory": trajectory,
        "frames": sorted(int(k) for k in frames),
        "tracks": {str(g): track_id(g) for g in range(len(obj_ids))},
        "obj_ids": {str(g): int(o) for g, o in enumerate(obj_ids)},
    })


def load_scene_tracks(sl: SceneLayout) -> dict | None:
    """-> {"trajectory", "frames" [im_id...], "tracks" {gt_id: track_id}, "obj_ids" {gt_id: obj_id}}, or
    None when the scene has no scene_tracks.json (not a sequence)."""
    p = sl.scene_tracks
    if not p.exists():
        return None
    d = jsonio.load_json(p)
    if not isinstance(d, dict) or not isinstance(d.get("frames"), list) or not isinstance(d.get("tracks"), dict):
        raise FormatError("expected an object with 'frames' (list) and 'tracks' (object)", p)
    return {"trajectory": d.get("trajectory", ""), "frames": [int(f) for f in d["frames"]],
            "tracks": {int(k): int(v) for k, v in d["tracks"].items()},
            "obj_ids": {int(k): int(v) for k, v in d.get("obj_ids", {}).items()}}


# ---------------------------------------------------------------- same models?


def shared_files(root, camera: bool = True, kinds=MODEL_KINDS) -> dict[str, Path]:
    """{relative path: path} of the files datasets must share to be merged: every file of the model folders
    ``kinds`` (models/ and models_eval/), classes.json when present, and camera.json when ``camera``
    (listed even when missing)."""
    dl = DatasetLayout(root)
    files = {}
    if camera:
        files[dl.camera.name] = dl.camera
    if dl.classes.exists():  # datasets merged or mixed must share their class map too
        files[dl.classes.name] = dl.classes
    for kind in kinds:
        d = dl.models_dir(kind)
        if d.is_dir():
            for p in sorted(d.iterdir()):
                if p.is_file():
                    files[f"{kind}/{p.name}"] = p
    return files


def root_digests(root, camera: bool = True, kinds=MODEL_KINDS) -> dict[str, str]:
    """{relative path: sha256} of :func:`shared_files` ("" for a missing file)."""
    files = shared_files(root, camera, kinds)
    return {k: hashlib.sha256(p.read_bytes()).hexdigest() if p.exists() else "" for k, p in files.items()}


def require_same_models(roots, camera: bool = True, kinds=MODEL_KINDS) -> None:
    """Raise a HwangmodError naming the first file that differs between ``roots[0]`` and another root
    (the model folders ``kinds``, and camera.json when ``camera``)."""
    roots = [Path(r) for r in roots]
    ref = root_digests(roots[0], camera, kinds)
    what = "camera and models" if camera else "models"
    for r in roots[1:]:
        other = root_digests(r, camera, kinds)
        for k in sorted(set(ref) | set(other)):
            if ref.get(k) != other.get(k):
                raise HwangmodError(f"{k} differs from {roots[0] / k} (datasets must share {what})", r / k)
