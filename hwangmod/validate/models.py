"""Model checks: models/ (required) and models_eval/ (optional) PLYs load as triangle meshes and agree
with their models_info (mm); returns, per models/ model, the subsampled points the image checks project
and the whole mesh (vertices mm, triangle faces) that :mod:`hwangmod.validate.amodal` re-rasterises.

models_info is compared with the toolkit's own computation (``calc_model_info.py``: bbox and exact
diameter over the vertices) within ``max(0.01 mm, 1e-4 x diameter)`` (its rounding). The BOP
benchmark ships a models_eval/ models_info equal to models/' (LM-O), while models_eval/ holds
resampled meshes whose vertices lie up to the sampling distance off the originals: in datasets hwangmod
did not write, a models_eval/ entry within :data:`EVAL_INFO_TOL` of the diameter is tallied
(``models_eval_info``, one warning per run with the worst deviation), beyond it an error."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hwangmod.bop import jsonio, layout
from hwangmod.core.errors import FormatError, MeshError
from hwangmod.validate.context import ModelData
from hwangmod.validate.report import Sink
from hwangmod.validate.spans import orientation

PROJ_POINTS = 300  # model points projected per instance
EVAL_INFO_TOL = 0.05  # x diameter: another tool's models_eval/ info may differ this much from its meshes
INFO_KEYS = ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z")


def _subsample(n: int, k: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, k)).astype(int))


def check_models(root: Path, sink: Sink, exact: bool = True) -> tuple[dict[int, dict], dict[int, ModelData]]:
    """-> (models/ models_info {obj_id: record}, {obj_id: ModelData}); every problem goes to ``sink``
    (``exact``: hwangmod's dataset, whose models_eval/ models_info is computed from models_eval/)."""
    from hwangmod.bop.ply import read_ply_strict
    from hwangmod.mesh.info import model_info

    dl = layout.DatasetLayout(root)
    infos, data = {}, {}
    for kind in layout.MODEL_KINDS:
        required = kind == layout.MODEL_KINDS[0]
        d = dl.models_dir(kind)
        if not d.is_dir():
            if required:
                sink.error(d, f"{d.name}/ folder is missing")
            continue
        try:
            info = jsonio.load_models_info(dl.models_info(kind))
        except FormatError as exc:
            sink.format_error(exc)
            continue
        if required:
            infos = info
        listed = {layout.model_name(o) for o in info}
        for p in sorted(d.glob("*.ply")):
            if p.name not in listed:
                sink.warning(p, f"model not listed in {layout.MODELS_INFO}")
        for o, rec in sorted(info.items()):
            p = dl.model(o, kind)
            try:
                m = read_ply_strict(p, toolkit_types=True)
            except MeshError as exc:
                sink.error(p, exc.message)
                continue
            if len(m.faces) == 0:
                sink.error(p, "model has no faces")
                continue
            ref = model_info(m.vertices)
            resampled = not required and not exact  # another tool's models_eval/: see the module docstring
            for k in INFO_KEYS:
                off = abs(ref[k] - rec[k])
                if off <= max(0.01, 1e-4 * ref["diameter"]):
                    continue
                if resampled and off <= EVAL_INFO_TOL * ref["diameter"]:
                    sink.tally("models_eval_info", 1, off / ref["diameter"], f"obj {o} {k}")
                    continue
                sink.error(dl.models_info(kind), f"obj {o}: {k} is {rec[k]:.4f} but the model gives {ref[k]:.4f} mm")
            if required:
                v, f = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)
                n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
                data[o] = ModelData(v[_subsample(len(v), PROJ_POINTS)], v, f, orientation(v, f), n,
                                    np.einsum("ij,ij->i", n, v[f[:, 0]]), ref["diameter"])
    return infos, data
