"""``hwangmod mix`` and ``hwangmod split``: build training splits from several sources, deterministically.

mix: ``--source DIR:SPLIT:WEIGHT`` ... ``--total N`` picks N images, round(N · w / Σw) per source (largest
remainder; at most what a source has, without repetition), at random with the seed, and writes them as a
new split: images renumbered in scene folders of at most 1000, every file copied (re-encoded when the rgb
extension of the target split differs), JSON rebuilt, COCO and valid poses regenerated, and
``mix_manifest.json`` listing each new (scene, image) with its source. Images of different source scenes
share an output scene, so the world poses (cam_R_w2c, cam_t_w2c) are dropped — they would not agree.

split: divides a split's *scenes* (never the images of one scene, whose views are correlated) into named
parts by percentage, e.g. ``--into train:80 val:20``, seeded; scene folders copied (or hard-linked) and
renumbered, with a manifest.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from hwangmod.bop import images, jsonio, layout
from hwangmod.bop.dataset import dataset_classes, require_same_models
from hwangmod.bop.writer import dataset_name, rebuild_scene_files, write_split_files
from hwangmod.core.atomic import copy_atomic
from hwangmod.core.errors import HwangmodError

SCENE_MAX = 1000


def parse_source(text: str) -> tuple[Path, str, float]:
    parts = str(text).rsplit(":", 2)
    try:
        d, split, w = parts[0], parts[1], float(parts[2])
    except (IndexError, ValueError):
        raise HwangmodError(f"--source must be DIR:SPLIT:WEIGHT, got {text!r}") from None
    if w < 0:
        raise HwangmodError(f"--source weight must be >= 0, got {w}")
    return Path(d), split, w


def _apportion(total: int, weights, caps) -> list[int]:
    w = np.asarray(weights, float)
    raw = total * w / w.sum()
    n = np.floor(raw).astype(int)
    for k in np.argsort(-(raw - n), kind="stable")[: total - n.sum()]:
        n[k] += 1
    for k, (x, c) in enumerate(zip(n, caps)):
        if x > c:
            raise HwangmodError(f"source {k + 1} has {c} images but the mix needs {x}")
    return n.tolist()


def mix(out, sources, total: int, split: str = "train", seed: int = 0) -> dict:
    out = Path(out)
    if total < 1:
        raise HwangmodError(f"--total must be at least 1, got {total}")
    parsed = [parse_source(s) if isinstance(s, str) else s for s in sources]
    if not parsed or sum(w for _, _, w in parsed) <= 0:
        raise HwangmodError("mix needs at least one --source with a positive weight")
    pools = []
    for d, sp, _ in parsed:
        dl = layout.DatasetLayout(d)
        dl.require_split(sp)
        pool = []
        for sid in dl.scene_ids(sp):
            for im in sorted(jsonio.load_scene_gt(dl.scene(sp, sid).scene_gt)):
                pool.append((sid, im))
        pools.append(pool)
    # real and synthetic keep their own cameras, and a labelled real set may lack models_eval/
    require_same_models([d for d, _, _ in parsed], camera=False, kinds=(layout.MODELS,))
    counts = _apportion(total, [w for _, _, w in parsed], [len(p) for p in pools])
    rng = np.random.default_rng(seed)
    chosen = []
    for k, (pool, n) in enumerate(zip(pools, counts)):
        pick = rng.choice(len(pool), size=n, replace=False) if n else []
        chosen += [(k, *pool[i]) for i in sorted(pick)]
    order = rng.permutation(len(chosen))
    chosen = [chosen[i] for i in order]
    if (out / split).exists() and any((out / split).iterdir()):
        raise HwangmodError(f"split {split} exists in the output and is not empty", out / split)
    _copy_root_files(parsed[0][0], out)
    dl_out = layout.DatasetLayout(out)
    manifest, obj_ids = {}, dataset_classes(parsed[0][0])  # the sources' ClassMap (out is empty yet)
    cam = jsonio.load_camera(dl_out.camera)
    for start in range(0, len(chosen), SCENE_MAX):
        new_sid = start // SCENE_MAX
        dst = dl_out.scene(split, new_sid)
        cams, sgt, sinfo = {}, {}, {}
        for new_im, (k, sid, im) in enumerate(chosen[start:start + SCENE_MAX]):
            d, sp, _ = parsed[k]
            src = layout.DatasetLayout(d).scene(sp, sid)
            c = jsonio.load_scene_camera(src.scene_camera)[im]
            cams[new_im] = {"cam_K": c["cam_K"], "depth_scale": c["depth_scale"]}
            sgt[new_im] = jsonio.load_scene_gt(src.scene_gt)[im]
            sinfo[new_im] = jsonio.load_scene_gt_info(src.scene_gt_info)[im]
            _copy_image(src, im, dst, new_im, len(sgt[new_im]))
            manifest.setdefault(str(new_sid), {})[str(new_im)] = {"source": str(Path(d).resolve()), "split": sp,
                                                                 "scene_id": sid, "im_id": im}
        jsonio.save_scene_camera(dst.scene_camera, cams)
        jsonio.save_scene_gt(dst.scene_gt, sgt)
        jsonio.save_scene_gt_info(dst.scene_gt_info, sinfo)
        rebuild_scene_files(dst, dataset_name(out, "mix"), obj_ids, cam["width"], cam["height"])
    write_split_files(out, split, obj_ids)
    jsonio.save_json(dl_out.split_dir(split) / layout.MIX_MANIFEST, manifest)
    return {"images": len(chosen), "per_source": counts, "scenes": (len(chosen) + SCENE_MAX - 1) // SCENE_MAX}


def _copy_root_files(src: Path, out: Path) -> None:
    """camera.json, classes.json and the model folders of ``src`` into ``out``, where ``out`` lacks them."""
    s, d = layout.DatasetLayout(src), layout.DatasetLayout(out)
    out.mkdir(parents=True, exist_ok=True)
    if not d.camera.exists():
        copy_atomic(s.camera, d.camera)
    if s.classes.exists() and not d.classes.exists():
        copy_atomic(s.classes, d.classes)
    for kind in layout.MODEL_KINDS:
        if s.models_dir(kind).is_dir() and not d.models_dir(kind).exists():
            shutil.copytree(s.models_dir(kind), d.models_dir(kind))


def _copy_image(src: layout.SceneLayout, im: int, dst: layout.SceneLayout, new_im: int, n_gt: int) -> None:
    s_rgb, d_rgb = src.find_rgb(im), dst.rgb(new_im)
    d_rgb.parent.mkdir(parents=True, exist_ok=True)
    if s_rgb.suffix == d_rgb.suffix:
        shutil.copyfile(s_rgb, d_rgb)
    else:
        images.save_rgb(d_rgb, images.load_rgb(s_rgb))
    for a, b in [(src.depth(im), dst.depth(new_im))] + [(f(im, g), h(new_im, g)) for g in range(n_gt)
                                                         for f, h in ((src.mask, dst.mask), (src.mask_visib, dst.mask_visib))]:
        b.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(a, b)


def split_dataset(root, split: str, parts: dict[str, float], out=None, seed: int = 0, link: bool = False) -> dict:
    """Divide ``split``'s scenes into ``parts`` (name -> percent) inside ``out`` (default: the same dataset)."""
    root = Path(root)
    out = Path(out) if out else root
    dl = layout.DatasetLayout(root)
    dl.require_split(split)
    if not parts or any(v <= 0 for v in parts.values()):
        raise HwangmodError("--into needs NAME:PERCENT parts with positive percentages")
    for name in parts:
        if (out / name).exists() and any((out / name).iterdir()):
            raise HwangmodError(f"split {name} exists and is not empty", out / name)
    sids = dl.scene_ids(split)
    counts = _apportion(len(sids), list(parts.values()), [len(sids)] * len(parts))
    perm = np.random.default_rng(seed).permutation(len(sids))
    if out != root:
        _copy_root_files(root, out)
    copy = os.link if link else shutil.copy2
    manifest, k = {}, 0
    dl_out = layout.DatasetLayout(out)
    obj_ids = dataset_classes(root)  # the source's class map: out may hold no stamped split yet
    for (name, _), n in zip(parts.items(), counts):
        mine = sorted(sids[i] for i in perm[k:k + n])
        k += n
        dl_out.split_dir(name).mkdir(parents=True, exist_ok=True)
        for new, sid in enumerate(mine):
            shutil.copytree(dl.scene(split, sid).dir, dl_out.scene(name, new).dir, copy_function=copy)
            manifest.setdefault(name, {})[str(new)] = {"source_split": split, "scene_id": sid}
        write_split_files(out, name, obj_ids)
        jsonio.save_json(dl_out.split_dir(name) / layout.SPLIT_MANIFEST, manifest[name] if name in manifest else {})
    return {name: n for name, n in zip(parts, counts)}
