"""``hwangmod merge OUT DIR...``: merge BOP datasets rendered into separate folders into one.

Scene folders are renumbered consecutively per split, in the order the sources are given (then by scene
id); the camera file and every model file must be byte-identical across sources (else the merge refuses,
:func:`hwangmod.bop.dataset.require_same_models`); the split summaries and test targets are rebuilt; the
merge manifest (:attr:`DatasetLayout.merge_manifest`) records where each scene came from. Each scene is
copied (or hard-linked with ``link=True``) into a temporary folder and renamed into place, so an
interrupted merge leaves no half scene. OUT must not exist yet (or be empty).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from hwangmod.bop import jsonio, layout
from hwangmod.bop.dataset import dataset_classes, read_min_visib_fract, require_same_models, shared_files
from hwangmod.bop.writer import write_split_files
from hwangmod.core.atomic import copy_atomic, temp_path
from hwangmod.core.errors import HwangmodError
from hwangmod.farm.bookkeeping import scene_made_with, versions_differ


def _require_dataset(root: Path) -> None:
    """A source must have the camera file and models' models_info (what a merged dataset is built from)."""
    dl = layout.DatasetLayout(root)
    if not dl.camera.exists() or not dl.models_info().exists():
        need = f"{dl.camera.name} and {dl.models_info().relative_to(root)}"
        raise HwangmodError(f"not a BOP dataset (needs {need})", root)


def _copy_scene(src: Path, dst: Path, link: bool) -> None:
    """Copy (or hard-link) one scene folder to ``dst`` through a temporary folder renamed into place."""
    tmp = temp_path(dst)
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        shutil.copytree(src, tmp, copy_function=os.link if link else shutil.copy2)
        os.replace(tmp, dst)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _min_visib_fract(dl: layout.DatasetLayout, split: str, seen: dict[str, float]) -> None:
    """Record a source split's min_visib_fract in ``seen``; refuse one that differs from earlier sources'."""
    v = read_min_visib_fract(dl, split)
    if v is not None and seen.setdefault(split, v) != v:
        raise HwangmodError(f"min_visib_fract {v} differs from the other sources' {seen[split]}",
                            dl.valid_poses_summary(split))


def merge(out, sources, link: bool = False) -> dict:
    out = Path(out)
    sources = [Path(s) for s in sources]
    if not sources:
        raise HwangmodError("merge needs at least one source dataset")
    for s in sources:
        if not s.is_dir():
            raise HwangmodError("source dataset not found", s)
    if out.exists() and any(out.iterdir()):
        raise HwangmodError("output folder exists and is not empty (merge writes a new dataset)", out)
    if any(out.resolve() == s.resolve() for s in sources):
        raise HwangmodError("output folder is one of the sources", out)
    for s in sources:
        _require_dataset(s)
    require_same_models(sources, camera=True)
    out.mkdir(parents=True, exist_ok=True)
    for rel, src in shared_files(sources[0], camera=True).items():
        copy_atomic(src, out / rel)
    manifest, counts, made = {}, {}, []
    min_vf: dict[str, float] = {}
    for s in sources:
        dl = layout.DatasetLayout(s)
        for split in dl.splits():
            _min_visib_fract(dl, split, min_vf)
            (out / split).mkdir(exist_ok=True)
            for sid in dl.scene_ids(split):
                new = counts.get(split, 0)
                counts[split] = new + 1
                _copy_scene(dl.scene(split, sid).dir, out / split / layout.scene_name(new), link)
                made.append(scene_made_with(dl.scene(split, sid).dir, split))
                manifest.setdefault(split, {})[new] = {"source": str(s.resolve()), "scene_id": sid}
    merged = layout.DatasetLayout(out)
    obj_ids = dataset_classes(merged.root)  # a ClassMap: valid poses per class
    for split in counts:
        write_split_files(out, split, obj_ids, min_vf.get(split, 0.0))
    jsonio.save_json(merged.merge_manifest, manifest)
    return {"output": str(out), "scenes": counts, "sources": len(sources),
            "versions_differ": versions_differ(m for m in made if m)}
