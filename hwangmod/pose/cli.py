"""The ``hwangmod train``, ``predict`` and ``e2e`` commands (the bundled EfficientPose; need hwangmod[train]).

``e2e`` runs the model-agnostic harness :func:`hwangmod.e2e.run_e2e` with this package's Trainer and
predict_split (pose imports e2e; e2e never imports pose).

Thin: parse, call :mod:`hwangmod.pose` / :mod:`hwangmod.e2e`, print, return the exit code. This module
imports no torch at import time (building the parser must stay cheap): the run functions check the extra
with :func:`hwangmod.core.errors.require` and import the torch modules inside.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hwangmod.core.errors import HwangmodError, require


def add_parser(sub) -> None:
    """Register ``train``, ``predict`` and ``e2e`` on the argparse subparsers object ``sub``."""
    p = sub.add_parser("train", help="train the bundled EfficientPose on a BOP dataset (needs hwangmod[train])")
    p.add_argument("dataset", help="BOP dataset to train on")
    p.add_argument("--split", default="train_pbr", help="training split (default train_pbr)")
    p.add_argument("--preset", choices=["paper"], help="paper: phi 0 at 512 px, 80/20 split by scene, 6D augmentation")
    p.add_argument("--phi", type=int, default=None, help="compound scaling coefficient (default 0 = smallest)")
    p.add_argument("--long-side", type=int, default=None, help="network input long side in px (default 128 + 32 phi)")
    p.add_argument("--crop", metavar="WxH", default=None,
                   help="train on random WxH windows of the network input at its scale (multiples of 32; auto: "
                   "the phi's own input size), predict on whole images: a large --long-side at a small one's CPU")
    p.add_argument("--val", type=float, default=None, help="fraction of scenes held out for a validation loss")
    p.add_argument("--input", choices=["rgb", "rgbd"], default="rgb",
                   help="rgbd: depth_noisy (or depth) as two more input channels")
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto",
                   help="auto: CUDA when torch sees a GPU (mixed precision, DataLoader workers), else the CPU")
    p.add_argument("--workers", type=int, default=None, help="DataLoader processes (default: 0 on the CPU, up to 4 on CUDA)")
    p.add_argument("--epochs", type=int, default=50, help="passes over the training images (default 50)")
    p.add_argument("--batch", type=int, default=16, help="images per step (default 16)")
    p.add_argument("--lr", type=float, default=2e-3, help="learning rate (AdamW, default 0.002)")
    p.add_argument("--out", required=True, help="run folder (checkpoints, history)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--seed", type=int, default=0, help="seed of the weights, batches and augmentation")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--budget-min", type=float, help="stop after this many minutes")
    p.add_argument("--steps", type=int, default=None,
                   help="train exactly this many steps (the LR schedule spans them; load-independent) instead of --epochs")
    p.add_argument("--stem-ratio", type=float, default=None,
                   help="stem-stage steps per detector step (default 0: none; e.g. 1; docs/trainer.md)")
    p.set_defaults(func=run_train)
    q = sub.add_parser("predict", help="BOP19 results of a trained model on a split")
    q.add_argument("run", help="run folder of hwangmod train")
    q.add_argument("dataset", help="BOP dataset to predict on")
    q.add_argument("--split", default="test", help="split to predict (default test)")
    q.add_argument("--out", required=True, help="results CSV")
    q.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    q.add_argument("--min-score", type=float, default=0.3, help="keep detections scored at least this (default 0.3)")
    q.add_argument("--depth-fit", choices=["auto", "on", "off"], default="auto",
                   help="refit t from the depth image (auto: for rgbd models)")
    q.add_argument("--held-out", action="store_true", help="only the scenes the run held out (its split.json)")
    q.add_argument("--device", choices=["auto", "cpu", "cuda"], default="cpu", help="where the network runs (default cpu)")
    q.set_defaults(func=run_predict)
    e = sub.add_parser("e2e", help="render, train, predict, evaluate: the end-to-end proof")
    e.add_argument("--out", default="out/e2e", help="output folder (datasets, run, results; default out/e2e)")
    e.add_argument("--budget-min", type=float, default=15.0, help="minutes for the whole proof (default 15)")
    e.add_argument("--seed", type=int, default=0, help="seed of the datasets and the training")
    e.add_argument("--threads", type=int, default=2, help="CPU threads (default 2)")
    e.add_argument("--scenes", type=int, help="training scenes per preset (default from the budget)")
    e.add_argument("--engine", choices=["cycles", "raster"], help="renderer (default: cycles when bpy is installed, else raster)")
    e.add_argument("--phi", type=int, default=1, help="model size (1: trained on 160x128 windows; renders longer than 160 px "
                   "are seen whole at their own scale)")
    e.add_argument("--preset", choices=["orchard", "volume"], default="orchard",
                   help="the multi-fruit scenes trained and tested beside single fruit (default orchard)")
    e.add_argument("--steps", type=int, help="train exactly this many steps (load-independent) instead of the budget")
    e.add_argument("--render-size", metavar="WxH", help="rendered image size (default per preset: "
                   "hwangmod.e2e.RENDER_SIZE); longer than 160 px, the detector sees it at its own scale and "
                   "trains on windows of its phi's input size")
    e.add_argument("--real-test", metavar="DIR", help="also test on real photos with COCO boxes (recall, precision, "
                   "AP50, ripeness, contact sheet); trains an rgb model")
    e.add_argument("--input", choices=["rgb", "rgbd"], default=None,
                   help="network input (default rgbd; rgb with --real-test)")
    e.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto", help="training device (auto: CUDA when present)")
    e.add_argument("--assets", metavar="DIR", help="a folder with hwangmod's scenes/ and meshes/ (default: the "
                   "source checkout this hwangmod runs from; an installed wheel has none)")
    e.add_argument("--json", action="store_true", help="print the summary as JSON")
    e.set_defaults(func=run_e2e)


def run_train(args) -> int:
    require("torch", "train")
    from hwangmod.pose.train import PRESETS, Trainer

    preset = PRESETS.get(args.preset, {})
    phi = args.phi if args.phi is not None else preset.get("phi", 0)
    long_side = args.long_side if args.long_side is not None else preset.get("long_side")
    val = args.val if args.val is not None else preset.get("val_fraction", 0.0)
    if args.epochs < 1 or args.batch < 1 or phi < 0 or args.threads < 1 or (args.steps is not None and args.steps < 1):
        raise HwangmodError("need --epochs >= 1, --steps >= 1, --batch >= 1, --phi >= 0, --threads >= 1")
    if not 0 <= val < 1 or (long_side is not None and long_side < 32) or (args.workers or 0) < 0:
        raise HwangmodError("need 0 <= --val < 1, --long-side >= 32, --workers >= 0")
    tr = Trainer(args.dataset, args.split, phi=phi, out=args.out, seed=args.seed, batch=args.batch,
                 lr=args.lr, threads=args.threads, input=args.input, device=args.device, workers=args.workers,
                 long_side=long_side, val_fraction=val, crop=args.crop,
                 **({} if args.stem_ratio is None else {"stem_ratio": args.stem_ratio}))
    print(f"training on {tr.device} ({'mixed precision, ' if tr.amp else ''}{tr.workers} loader workers): "
          f"{len(tr.ds)} images at {tr.size[0]}x{tr.size[1]}"
          + (f" (windows of {tr.crop[0]}x{tr.crop[1]})" if tr.crop else "") + f", input {args.input}"
          + (f", {len(tr.val_ds)} held out" if tr.val_ds is not None else ""))
    if args.resume:
        tr.load(Path(args.out) / "last.pt")
    epochs = 10**9 if args.steps is not None else args.epochs  # --steps: as many epochs as the steps take
    h = tr.fit(epochs, None if args.budget_min is None else args.budget_min * 60, max_steps=args.steps)
    last = h[-1] if h else {"loss": float("nan"), "epoch": tr.epoch}
    val_loss = f", validation loss {last['val_loss']:.4f}" if "val_loss" in last else ""
    print(f"trained {tr.epoch} epochs ({tr.step} steps), loss {last['loss']:.4f}{val_loss} -> {args.out}/final.pt")
    return 0


def run_predict(args) -> int:
    require("torch", "train")
    from hwangmod.pose.predict import predict_split
    from hwangmod.pose.train import resolve_device

    scenes = None
    if args.held_out:
        split_json = Path(args.run) / "split.json"
        if not split_json.exists():
            raise HwangmodError("no split.json (train with --val or --preset paper)", split_json)
        scenes = set(json.loads(split_json.read_text())["val_scenes"])
        if not scenes:
            raise HwangmodError("the run held out no scenes (train with --val or --preset paper)", split_json)
    fit = {"auto": None, "on": True, "off": False}[args.depth_fit]
    r = predict_split(args.run, args.dataset, args.split, args.out, args.threads, args.min_score, depth_fit=fit,
                      scenes=scenes, device=resolve_device(args.device))
    fps = f"{r['fps']:.1f} FPS" if r["fps"] else "no images"
    print(f"{r['detections']} detections in {r['images']} images ({fps}) -> {args.out}")
    if not r["detections"] and r["images"]:
        print(f"hwangmod: warning: the model found nothing at score >= {args.min_score:g} (--min-score): "
              "train longer or lower --min-score", file=sys.stderr)
    return 0


def run_e2e(args) -> int:
    require("torch", "train")
    from hwangmod.e2e import format_report
    from hwangmod.e2e import run_e2e as harness
    from hwangmod.pose.predict import predict_images, predict_split
    from hwangmod.pose.train import Trainer

    rep = harness(args.out, args.budget_min, args.seed, args.threads, args.scenes, args.engine, args.phi,
                  trainer=Trainer, predict=predict_split, input=args.input, device=args.device, preset=args.preset,
                  steps=args.steps, real_test=args.real_test, predict_images=predict_images, assets=args.assets,
                  render_size=args.render_size)
    print(json.dumps(rep, indent=1, default=float) if args.json else format_report(rep))
    return 0
