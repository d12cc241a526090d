"""``hwangmod export yolo|coco|linemod|webdataset DATASET OUT``: argument parsing and one summary line per
part; the writers live in the package's modules. Imports them inside the run functions.

Exit codes: 0 written, 2 the command could not run (unknown split, no masks, an output folder that is not
empty without ``--force``: a HwangmodError, one line)."""

from __future__ import annotations

import sys
import warnings


def _common(p, holdout: str | None = None, link: bool = True) -> None:
    p.add_argument("dataset", help="BOP dataset folder")
    p.add_argument("out", help="output folder (must be empty or absent unless --force)")
    p.add_argument("--split", action="append", help="split(s) to export (default: all)")
    p.add_argument("--force", action="store_true", help="overwrite what this exporter writes in a non-empty OUT")
    if holdout:
        p.add_argument(f"--{holdout}", type=float, default=0.2,
                       help=f"fraction of the scenes held out as {holdout} (whole scenes; default 0.2)")
        p.add_argument("--seed", type=int, default=0, help="seed of the scene assignment (default 0)")
    if link:
        p.add_argument("--link", action="store_true", help="hard-link the images (symlink across file systems) instead of copying")


def add_parser(sub) -> None:
    """Register ``export`` and its four targets on an argparse subparsers object."""
    p = sub.add_parser("export", help="a BOP dataset as YOLO, COCO, Linemod or WebDataset shards")
    tsub = p.add_subparsers(dest="target", required=True)

    y = tsub.add_parser("yolo", help="Ultralytics layout: images/, labels/, data.yaml (split by scene)")
    _common(y, "val")
    y.add_argument("--task", choices=("detect", "segment"), default="detect",
                   help="detect: visible boxes; segment: visible-mask polygons")
    y.add_argument("--min-visib", type=float, default=0.1, help="leave out instances below this visib_fract (default 0.1)")
    y.set_defaults(func=run_yolo)

    c = tsub.add_parser("coco", help="one instances_SPLIT.json per split (Detectron2, MMDetection)")
    _common(c)
    c.add_argument("--seg", choices=("polygon", "rle"), default="polygon",
                   help="visible-mask segmentation as pixel-edge polygons (default) or compressed RLE")
    c.add_argument("--ignore", choices=("crowd", "flag", "drop"), default="crowd",
                   help="instances with visib_fract < 0.1: iscrowd=1 (default), an 'ignore' key, or left out")
    c.add_argument("--min-visib", type=float, default=0.0, help="leave out instances below this visib_fract")
    c.add_argument("--amodal", action="store_true", help="add segmentation_amodal (RLE) and bbox_amodal")
    c.add_argument("--pose", action="store_true", help="add cam_R_m2c, cam_t_m2c (mm) per annotation, cam_K per image")
    c.set_defaults(func=run_coco)

    m = tsub.add_parser("linemod", help="Linemod_preprocessed layout (EfficientPose, DenseFusion)")
    _common(m, "test")
    m.add_argument("--min-visib", type=float, default=0.1, help="leave out instances below this visib_fract (default 0.1)")
    m.set_defaults(func=run_linemod)

    w = tsub.add_parser("webdataset", help="tar shards (rgb, depth, masks, labels JSON per image)")
    _common(w, link=False)
    w.add_argument("--shard-size", type=int, default=1000, help="samples (images) per shard (default 1000)")
    w.set_defaults(func=run_webdataset)


def _visib(v: float) -> float:
    from hwangmod.core.errors import HwangmodError

    if not 0.0 <= v <= 1.0:
        raise HwangmodError(f"--min-visib must be in [0, 1], got {v}")
    return v


def _print(what: str, out: str, counts: dict) -> None:
    for part, c in counts.items():
        print(f"{what} {part}: " + ", ".join(f"{v} {k}" for k, v in c.items()))
    print(f"wrote {out}", file=sys.stderr)


def _warned(fn, *args, **kw):
    """``fn(*args, **kw)``, printing each warning it raised as one ``hwangmod: warning:`` line on stderr."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = fn(*args, **kw)
    for w in caught:
        print(f"hwangmod: warning: {w.message}", file=sys.stderr)
    return out


def run_yolo(args) -> int:
    from hwangmod.export.yolo import export_yolo

    counts = _warned(export_yolo, args.dataset, args.out, args.split, task=args.task,
                     min_visib=_visib(args.min_visib), val=args.val, seed=args.seed, link=args.link, force=args.force)
    _print("yolo", args.out, counts)
    return 0


def run_coco(args) -> int:
    from hwangmod.export.coco import export_coco

    counts = _warned(export_coco, args.dataset, args.out, args.split, seg=args.seg, ignore=args.ignore,
                     min_visib=_visib(args.min_visib), amodal=args.amodal, pose=args.pose, link=args.link,
                     force=args.force)
    _print("coco", args.out, counts)
    return 0


def run_linemod(args) -> int:
    from hwangmod.export.linemod import export_linemod

    counts = _warned(export_linemod, args.dataset, args.out, args.split, min_visib=_visib(args.min_visib),
                     test=args.test, seed=args.seed, link=args.link, force=args.force)
    _print("linemod data/", args.out, {k: {"train examples": v["train"], "test examples": v["test"],
                                           "with several instances of the object (first used)": v["multi"]}
                                       for k, v in counts.items()})
    return 0


def run_webdataset(args) -> int:
    from hwangmod.export.webdataset import export_webdataset

    counts = _warned(export_webdataset, args.dataset, args.out, args.split, shard_size=args.shard_size, force=args.force)
    _print("webdataset", args.out, {s: {"samples": n} for s, n in counts.items()})
    return 0
