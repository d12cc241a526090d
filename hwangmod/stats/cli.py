"""``hwangmod stats``: the command. ``hwangmod stats DATASET`` prints the class / occlusion / distance table
(:mod:`hwangmod.stats.table`); ``--against REAL --out DIR`` writes the domain-gap report against a folder
of real photos instead (:mod:`hwangmod.stats.gap`) and prints its table."""

from __future__ import annotations

import json
import sys
import time

from hwangmod.core.errors import HwangmodError

DEFAULT_WORK_SIZE = 640  # = measure.DEFAULT_WORK_SIZE (not imported here: cv2 loads only when used)
DEFAULT_MAX_IMAGES = 1000  # = gap.DEFAULT_MAX_IMAGES


def add_parser(sub) -> None:
    """Register the ``stats`` subcommand on an argparse subparsers object."""
    p = sub.add_parser("stats", help="class, occlusion, distance and box statistics of a BOP dataset")
    p.add_argument("dataset", help="BOP dataset folder")
    p.add_argument("--split", action="append", help="split to summarise (repeat for several; default: all)")
    p.add_argument("--json", action="store_true", help="print the statistics as JSON")
    p.add_argument("--plots", metavar="OUT_DIR", help="write PNG plots (classes, occlusion, distance, boxes) there")
    g = p.add_argument_group("domain gap against real photos (docs/stats.md)")
    g.add_argument("--against", metavar="REAL",
                   help="folder of real photos with COCO json or YOLO txt boxes: write the domain-gap report to --out")
    g.add_argument("--out", metavar="OUT_DIR", help="with --against: where domain_gap.json and domain_gap.png go")
    g.add_argument("--fruit-pixels", choices=("masks", "boxes"), default="masks",
                   help="fruit colour from visible masks where a side has them (masks, default) or from box-centre "
                        "patches on both sides (boxes)")
    g.add_argument("--work-size", type=int, default=DEFAULT_WORK_SIZE, metavar="PX",
                   help=f"scale images down to this long side before measuring (default {DEFAULT_WORK_SIZE}; 0 = as they are)")
    g.add_argument("--max-images", type=int, default=DEFAULT_MAX_IMAGES, metavar="N",
                   help=f"measure at most N images per side, evenly spaced (default {DEFAULT_MAX_IMAGES}; 0 = all)")
    p.set_defaults(func=run)


def run(args) -> int:
    """``hwangmod stats``: print the table (or ``--json``); ``--plots DIR`` also writes PNG figures;
    ``--against REAL --out DIR`` the domain-gap report instead."""
    if getattr(args, "against", None) or getattr(args, "out", None):
        return run_against(args)
    from hwangmod.stats.table import dataset_stats, format_table, write_plots

    stats = dataset_stats(args.dataset, args.split)
    if args.plots:
        for p in write_plots(stats, args.plots):
            print(f"wrote {p}", file=sys.stderr)
    clean = {s: {k: v for k, v in st.items() if k != "_raw"} for s, st in stats.items()}
    print(json.dumps(clean, indent=1) if args.json else format_table(clean))
    return 0


def run_against(args) -> int:
    if not args.against:
        raise HwangmodError("--out is for the domain-gap report: give --against REAL too")
    if not args.out:
        raise HwangmodError("--against needs --out DIR (where domain_gap.json and domain_gap.png go)")
    if args.plots:
        raise HwangmodError("--plots draws the dataset's own figures; with --against the figure goes to --out")
    from hwangmod.stats.gap import domain_gap, format_gap_table, write_report

    last = [0.0]

    def progress(side, done, total):
        now = time.monotonic()
        if done == total or now - last[0] > 2.0:
            last[0] = now
            print(f"stats --against: {side} {done}/{total} images", file=sys.stderr)

    report = domain_gap(args.dataset, args.against, args.split, args.fruit_pixels, args.work_size, args.max_images,
                        progress)
    for p in write_report(report, args.out):
        print(f"wrote {p}", file=sys.stderr)
    if args.json:
        print(json.dumps({k: v for k, v in report.items()}, indent=1))
    else:
        print(format_gap_table(report))
    return 0
