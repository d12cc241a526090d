"""The ``hwangmod train``, ``predict`` and ``e2e`` commands (the bundled EfficientPose; need hwangmod[train]).

``e2e`` runs the model-agnostic harness :func:`hwangmod.e2e.run_e2e` with this package's Trainer and
predict_split (pose imports e2e; e2e never imports pose).

Thin: parse, call :mod:`hwangmod.pose` / :mod:`hwangmod.e2e`, print, return the exit code. This module
imports no torch at import time (building the parser must stay cheap): the run functions check the extra
with :func:`hwangmod.errors.require` and import the torch modules inside.
"""

from __future__ import annotations

import json
from pathlib import Path

from hwangmod.errors import HwangmodError, require


def add_parser(sub) -> None:
    """Register ``train``, ``predict`` and ``e2e`` on the argparse subparsers object ``sub``."""
    p = sub.add_parser("train", help="train the bundled EfficientPose on a BOP dataset (needs hwangmod[train])")
    p.add_argument("dataset")
    p.add_argument("--split", default="train_pbr")
    p.add_argument("--phi", type=int, default=0, help="compound scaling coefficient (0 = smallest)")
    p.add_argument("--epochs", type=int, default=50)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--out", required=True, help="run folder (checkpoints, history)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--budget-min", type=float, help="stop after this many minutes")
    p.set_defaults(func=run_train)
    q = sub.add_parser("predict", help="BOP19 results of a trained model on a split")
    q.add_argument("run", help="run folder of hwangmod train")
    q.add_argument("dataset")
    q.add_argument("--split", default="test")
    q.add_argument("--out", required=True, help="results CSV")
    q.add_argument("--threads", type=int, default=1)
    q.add_argument("--min-score", type=float, default=0.3)
    q.set_defaults(func=run_predict)
    e = sub.add_parser("e2e", help="render, train, predict, evaluate: the end-to-end proof")
    e.add_argument("--out", default="out/e2e")
    e.add_argument("--budget-min", type=float, default=15.0)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--threads", type=int, default=2)
    e.add_argument("--scenes", type=int, help="training scenes per preset (default from the budget)")
    e.add_argument("--engine", choices=["cycles", "raster"])
    e.add_argument("--phi", type=int, default=1, help="model size (1: 160 px input, the best in 15 min here)")
    e.add_argument("--json", action="store_true")
    e.set_defaults(func=run_e2e)


def run_train(args) -> int:
    require("torch", "train")
    from hwangmod.pose.train import Trainer

    if args.epochs < 1 or args.batch < 1 or args.phi < 0 or args.threads < 1:
        raise HwangmodError("need --epochs >= 1, --batch >= 1, --phi >= 0, --threads >= 1")
    tr = Trainer(args.dataset, args.split, phi=args.phi, out=args.out, seed=args.seed, batch=args.batch,
                 lr=args.lr, threads=args.threads)
    if args.resume:
        tr.load(Path(args.out) / "last.pt")
    h = tr.fit(args.epochs, None if args.budget_min is None else args.budget_min * 60)
    last = h[-1] if h else {"loss": float("nan"), "epoch": tr.epoch}
    print(f"trained {tr.epoch} epochs ({tr.step} steps), loss {last['loss']:.4f} -> {args.out}/final.pt")
    return 0


def run_predict(args) -> int:
    require("torch", "train")
    from hwangmod.pose.predict import predict_split

    r = predict_split(args.run, args.dataset, args.split, args.out, args.threads, args.min_score)
    print(f"{r['detections']} detections in {r['images']} images ({r['fps']:.1f} FPS) -> {args.out}")
    return 0


def run_e2e(args) -> int:
    require("torch", "train")
    from hwangmod.e2e import format_report
    from hwangmod.e2e import run_e2e as harness
    from hwangmod.pose.predict import predict_split
    from hwangmod.pose.train import Trainer

    rep = harness(args.out, args.budget_min, args.seed, args.threads, args.scenes, args.engine, args.phi,
                  trainer=Trainer, predict=predict_split)
    print(json.dumps(rep, indent=1, default=float) if args.json else format_report(rep))
    return 0
