"""``hwangmod calibrate``, ``annotate add|check``, ``mix`` and ``split`` (thin: parse -> library -> print).

calibrate: checkerboard images -> K, distortion (pixels; ``--square`` in mm). annotate: real images with
solvePnP poses (mm, OpenCV camera frame). mix / split: :mod:`hwangmod.compose`. OpenCV and numpy load in
the run functions, so ``hwangmod --help`` stays fast.
"""

from __future__ import annotations

import sys

from hwangmod.bop.layout import CAMERA_CALIBRATION, CAMERA_JSON, MODEL_KINDS
from hwangmod.core.errors import HwangmodError

_METHOD = "solvePnP method: sqpnp (all points) or ransac (outlier points dropped)"


def add_parser(sub) -> None:
    """Register calibrate, annotate, mix and split (in this order) on the top-level subparsers ``sub``."""
    p = sub.add_parser("calibrate", help="camera intrinsics and distortion from checkerboard images")
    p.set_defaults(func=run_calibrate)
    p.add_argument("images", nargs="+", help="board photos (a quoted pattern such as 'shots/*.png' works too)")
    p.add_argument("--board", required=True, help="inner corners COLSxROWS (ChArUco: squares)")
    p.add_argument("--square", type=float, required=True, help="square side in mm")
    p.add_argument("--charuco", action="store_true", help="a ChArUco board (DICT_5X5_100)")
    p.add_argument("--depth-scale", type=float, default=1.0, help=f"depth_scale written to {CAMERA_JSON}")
    p.add_argument("--out", default=CAMERA_JSON, help=f"where to write {CAMERA_JSON} ({CAMERA_CALIBRATION} goes beside it)")
    a = sub.add_parser("annotate", help="label real images with solvePnP poses")
    a.set_defaults(func=run_annotate)
    asub = a.add_subparsers(dest="annotate_cmd", metavar="{add,check,ui}", required=True)
    q = asub.add_parser("add", help="add one image with its 2D-3D point pairs to a split")
    q.add_argument("dataset", help="BOP dataset to add the image to (created if missing)")
    q.add_argument("--split", default="train_real", help="split to add to (default train_real)")
    q.add_argument("--image", required=True, help="the photo")
    q.add_argument("--camera", required=True, help=f"{CAMERA_JSON} ({CAMERA_CALIBRATION} beside it adds distortion)")
    q.add_argument("--points", required=True, help="POINTS.json")
    q.add_argument("--scene", type=int, default=0, help="scene id to add the image to (default 0)")
    q.add_argument("--models", help=f"models folder (default: the dataset's {MODEL_KINDS[0]}/)")
    q.add_argument("--depth", help=f"sensor depth PNG (units of {CAMERA_JSON} depth_scale)")
    q.add_argument("--method", choices=["sqpnp", "ransac"], default="sqpnp", help=_METHOD)
    c = asub.add_parser("check", help="overlays of the posed models to review labels")
    c.add_argument("dataset", help="BOP dataset with labelled images")
    c.add_argument("--split", default="train_real", help="split to review (default train_real)")
    c.add_argument("--out", required=True, help="folder for the overlay images")
    u = asub.add_parser("ui", help="label photos in the browser: click points, solve, see the overlay, save")
    u.add_argument("dataset", help="BOP dataset to label into (created if missing)")
    u.add_argument("--split", default="train_real", help="split to label into (default train_real)")
    u.add_argument("--images", required=True, help="folder of the photos to label")
    u.add_argument("--camera", required=True, help=f"{CAMERA_JSON} of the photos' camera")
    u.add_argument("--calibration", help=f"distortion ({CAMERA_CALIBRATION}; default: the one beside --camera, if any)")
    u.add_argument("--models", help=f"models folder (default: the dataset's {MODEL_KINDS[0]}/)")
    u.add_argument("--method", choices=["sqpnp", "ransac"], default="sqpnp", help=_METHOD)
    u.add_argument("--host", default="127.0.0.1", help="address to listen on (default: this machine only)")
    u.add_argument("--port", type=int, default=8765, help="port to listen on (default 8765)")
    m = sub.add_parser("mix", help="a split mixed from several sources by ratio (e.g. virtual 7 : real 3)")
    m.set_defaults(func=run_mix)
    m.add_argument("out", help="output dataset")
    m.add_argument("--source", action="append", required=True, metavar="DIR:SPLIT:WEIGHT",
                   help="a source split and its weight (repeat: e.g. out/demo:train_pbr:7 real:train_real:3)")
    m.add_argument("--total", type=int, required=True, help="images in the mixed split")
    m.add_argument("--split", default="train", help="name of the mixed split (default train)")
    m.add_argument("--seed", type=int, default=0, help="seed of the draw")
    sp = sub.add_parser("split", help="divide a split's scenes into parts (e.g. train:80 val:20)")
    sp.set_defaults(func=run_split)
    sp.add_argument("dataset", help="BOP dataset")
    sp.add_argument("--split", required=True, help="the split to divide")
    sp.add_argument("--into", nargs="+", required=True, metavar="NAME:PERCENT", help="the parts, e.g. train:80 val:20")
    sp.add_argument("--out", help="output dataset (default: the same one)")
    sp.add_argument("--seed", type=int, default=0, help="seed of the scene assignment")
    sp.add_argument("--link", action="store_true", help="hard-link files instead of copying")


def run_calibrate(args) -> int:
    """Calibrate from the images, print per-image and total RMS, write the camera files."""
    import numpy as np

    from hwangmod.annotate.calibrate import calibrate, quality_warning, write_calibration

    res = calibrate(args.images, args.board, args.square, args.charuco)
    for r in res["rejected"]:
        print(f"rejected {r['image']}: {r['reason']}")
    for r in res["images"]:
        print(f"used     {r['image']}: {r['rms_px']:.3f} px")
    K = res["K"]
    paths = write_calibration(res, args.out, args.depth_scale)
    print(f"RMS {res['rms_px']:.3f} px over {len(res['images'])} images; fx {K[0, 0]:.2f} fy {K[1, 1]:.2f} "
          f"cx {K[0, 2]:.2f} cy {K[1, 2]:.2f}; dist {np.round(res['dist'], 4).tolist()} -> {', '.join(map(str, paths))}")
    warning = quality_warning(res)
    if warning:
        print(f"hwangmod: warning: {warning}", file=sys.stderr)
    return 0


def run_annotate(args) -> int:
    """``annotate add``: pose one image's instances and add it to the split; ``check``: draw overlays."""
    from hwangmod.annotate import label

    if args.annotate_cmd == "ui":
        return run_ui(args)
    if args.annotate_cmd == "check":
        paths = label.check_overlays(args.dataset, args.split, args.out)
        print(f"wrote {len(paths)} overlays -> {args.out}")
        return 0
    r = label.add_image(args.dataset, args.split, args.image, args.camera, args.points, args.scene, args.models,
                        args.depth, args.method)
    for k, e in enumerate(r["instances"]):
        print(f"instance {k} (obj {e['obj_id']}): {e['points']} points, reprojection RMS {e['rms_px']:.2f} px, "
              f"max {e['max_px']:.2f} px")
    print(f"added {args.split}/{r['scene_id']:06d} image {r['im_id']}" + (" (undistorted)" if r["undistorted"] else ""))
    return 0


def run_ui(args) -> int:
    """Serve the labelling page until Ctrl-C; prints the URL, opens nothing."""
    from hwangmod.annotate.session import LabelSession
    from hwangmod.annotate.ui import UIServer

    if not 0 <= args.port <= 65535:
        raise HwangmodError(f"--port must be 0..65535, got {args.port}")
    session = LabelSession(args.dataset, args.split, args.images, args.camera, args.models, args.calibration,
                           args.method)
    server = UIServer(session, args.host, args.port)
    n = len(session.image_names())
    print(f"labelling {n} images of {args.images} into {args.dataset}/{args.split}: open {server.url} "
          "(Ctrl-C stops)", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0


def run_mix(args) -> int:
    """A split of ``--total`` images drawn from the sources by weight."""
    from hwangmod import compose

    r = compose.mix(args.out, args.source, args.total, args.split, args.seed)
    print(f"mixed {r['images']} images ({' + '.join(map(str, r['per_source']))}) into {args.out}/{args.split}")
    return 0


def parse_parts(tokens) -> dict[str, float]:
    """``["train:80", "val:20"]`` -> ``{"train": 80.0, "val": 20.0}``; a bad token is a HwangmodError."""
    parts = {}
    for tok in tokens:
        name, _, pct = tok.partition(":")
        try:
            parts[name] = float(pct)
        except ValueError:
            raise HwangmodError(f"--into parts are NAME:PERCENT, got {tok!r}") from None
    return parts


def run_split(args) -> int:
    """Divide a split's scenes into the ``--into`` parts."""
    from hwangmod import compose

    r = compose.split_dataset(args.dataset, args.split, parse_parts(args.into), args.out, args.seed, args.link)
    print("split into " + ", ".join(f"{k} {v} scenes" for k, v in r.items()))
    return 0
