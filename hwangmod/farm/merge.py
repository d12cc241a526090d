"""``hwangmod merge OUT DIR...``: merge BOP datasets rendered into separate folders into one.

A source is a finalised dataset (camera file, models/ with models_info) or a folder that ``hwangmod
render`` wrote and never finalised — a shard rendered with its own ``--out`` — whose job record
(:func:`hwangmod.farm.bookkeeping.read_job_record`: image size, K, depth scale, models folders,
classes) says how; its shared files are then built from that record into a staging folder first, as
``render --finalize`` would, so every source is compared the same way.

Scene ids: when every scene of every source was made with the same job (equal ``made_with``) and no
scene id occurs twice in a split (shards of one job), scenes keep their job ids, so the merge of a job's
shards is the dataset one process would have rendered; otherwise scene folders are renumbered
consecutively per split, in the order the sources are given (then by scene id). The camera file and
every model file must be byte-identical across sources (else the merge refuses,
:func:`hwangmod.bop.dataset.require_same_models`); the split summaries and test targets are rebuilt;
the merge manifest (:attr:`DatasetLayout.merge_manifest`) records where each scene came from. Each scene
is copied (or hard-linked with ``link=True``) into a temporary folder and renamed into place, so an
interrupted merge leaves no half scene. OUT must not exist yet (or be empty).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from hwangmod.bop import jsonio, layout
from hwangmod.bop.dataset import dataset_classes, read_min_visib_fract, require_same_models, shared_files
from hwangmod.bop.writer import finalize_split, write_split_files
from hwangmod.core.atomic import copy_atomic, temp_path
from hwangmod.core.errors import HwangmodError
from hwangmod.farm.bookkeeping import read_job_record, scene_made_with, versions_differ


def _finalised(root: Path) -> bool:
    dl = layout.DatasetLayout(root)
    return dl.camera.exists() and dl.models_info().exists()


def _records(root: Path) -> dict[str, dict]:
    """{split: job record} of a render folder's splits that have one."""
    dl = layout.DatasetLayout(root)
    return {sp: r for sp in dl.splits() if (r := read_job_record(root, sp)) is not None}


def _stage_shared(root: Path, records: dict[str, dict], staging: Path) -> Path:
    """Build an un-finalised render folder's shared files (camera file, models, classes) from its
    job record into ``staging`` (as ``render --finalize`` would) -> ``staging``; one line naming
    the folder and what to run where the record is missing or its models folder is gone."""
    dl = layout.DatasetLayout(root)
    need = f"{dl.camera.name} and {dl.models_info().relative_to(root)}"
    if not records:
        raise HwangmodError(f"not a BOP dataset (needs {need}) and no render record to finalise it from: run "
                            f"hwangmod render JOB --out {root} --finalize with the job that rendered it", root)
    split, rec = next(iter(records.items()))
    models = Path(rec["models_dirs"][layout.MODELS])
    if not (models / layout.MODELS_INFO).is_file():
        raise HwangmodError(f"not finalised, and the models folder its render used ({models}) is gone: run "
                            f"hwangmod render {rec.get('job', 'JOB')} --out {root} --finalize where it exists", root)
    args = {k: v for k, v in rec.items() if k != "job"}
    finalize_split(staging, split, **args)  # no scenes in staging: only its shared files matter
    return staging


def _shared_roots(sources: list[Path], tmp: Path) -> dict[Path, Path]:
    """{source: the folder holding its shared files}: itself when finalised, else a staging folder."""
    out = {}
    for i, s in enumerate(sources):
        out[s] = s if _finalised(s) else _stage_shared(s, _records(s), tmp / f"source-{i}")
    return out


def _keep_ids(sources: list[Path]) -> bool:
    """Whether the sources are parts of one job: equal made_with in every scene, no scene id twice a split."""
    seen: dict[str, set] = {}
    made = set()
    for s in sources:
        dl = layout.DatasetLayout(s)
        for split in dl.splits():
            ids = set(dl.scene_ids(split))
            if ids & seen.setdefault(split, set()):
                return False
            seen[split] |= ids
            for sid in ids:
                m = scene_made_with(dl.scene(split, sid))
                if m is None:
                    return False
                made.add(json.dumps(m, sort_keys=True))
                if len(made) > 1:
                    return False
    return True


def _copy_scene(src: Path, dst: Path, link: bool) -> None:
    """Copy (or hard-link) one scene folder to ``dst`` through a temporary folder renamed into place."""
    tmp = temp_path(dst)
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        shutil.copytree(src, tmp, copy_function=os.link if link else shutil.copy2)
        os.replace(tmp, dst)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _min_visib_fract(dl: layout.DatasetLayout, split: str, seen: dict[str, float], record: dict | None) -> None:
    """Record a source split's min_visib_fract in ``seen`` (from its summary, else its job record);
    refuse one that differs from earlier sources'."""
    v = read_min_visib_fract(dl, split)
    if v is None and record is not None:
        v = float(record["min_visib_fract"])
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
    with tempfile.TemporaryDirectory(prefix="hwangmod-merge-") as tmp:
        shared = _shared_roots(sources, Path(tmp))
        require_same_models([shared[s] for s in sources], camera=True)
        out.mkdir(parents=True, exist_ok=True)
        for rel, src in shared_files(shared[sources[0]], camera=True).items():
            copy_atomic(src, out / rel)
    keep = _keep_ids(sources)
    manifest, counts, made = {}, {}, []
    min_vf: dict[str, float] = {}
    for s in sources:
        dl = layout.DatasetLayout(s)
        for split in dl.splits():
            _min_visib_fract(dl, split, min_vf, None if _finalised(s) else read_job_record(s, split))
            (out / split).mkdir(exist_ok=True)
            for sid in dl.scene_ids(split):
                new = sid if keep else counts.get(split, 0)
                counts[split] = counts.get(split, 0) + 1
                _copy_scene(dl.scene(split, sid).dir, out / split / layout.scene_name(new), link)
                made.append(scene_made_with(dl.scene(split, sid)))
                manifest.setdefault(split, {})[new] = {"source": str(s.resolve()), "scene_id": sid}
    merged = layout.DatasetLayout(out)
    obj_ids = dataset_classes(merged.root)  # a ClassMap: valid poses per class
    for split in counts:
        write_split_files(out, split, obj_ids, min_vf.get(split, 0.0))
    jsonio.save_json(merged.merge_manifest, manifest)
    return {"output": str(out), "scenes": counts, "sources": len(sources), "kept_ids": keep,
            "versions_differ": versions_differ(m for m in made if m)}
