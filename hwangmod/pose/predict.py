"""Inference: one image -> detections (class, box, R, t, score); a split -> BOP19 results CSV.

Decoding: class heatmap peaks (3x3 max-pool suppression per class; at a cell only its hottest class; score
>= ``min_score``, at most ``max_det``);
at each peak the centre pixel (cell centre + offset), depth exp(·)·1000 mm and the intrinsics give t
(:func:`hwangmod.pose.geometry.translation_from_centre`), the axis-angle head gives R, the box head the
amodal box. Coordinates come back in the caller's image (the network works on a resized copy with
rescaled K: t is the same in both).

Depth: an ``rgbd`` model reads the depth image as input channels (:mod:`hwangmod.pose.inputs`); with
``depth_fit`` (default: on whenever a depth image is given) each t is then refitted from the depth image
at full resolution — the visible surface plus the model's radius along the ray
(:mod:`hwangmod.pose.depth_fit`). A split's depth is depth_noisy/ where it exists (the D435 model), else depth/.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from hwangmod.core.errors import require

torch = require("torch", "train")

from hwangmod.core.geometry import scale_intrinsics  # noqa: E402
from hwangmod.pose.depth_fit import fit_translation  # noqa: E402
from hwangmod.pose.geometry import axis_angle_to_matrix, translation_from_centre  # noqa: E402
from hwangmod.pose.inputs import network_input  # noqa: E402
from hwangmod.pose.model import STRIDE, EfficientPose, PoseConfig  # noqa: E402
from hwangmod.pose.stem_stage import STEM_FILE, StemNet, align_rotation  # noqa: E402
from hwangmod.pose.train import load_checkpoint  # noqa: E402


@dataclass
class Detection:
    obj_id: int
    score: float
    box: np.ndarray  # [x1, y1, x2, y2] px in the input image
    R: np.ndarray  # (3, 3)
    t: np.ndarray  # (3,) mm


MAX_DETECTIONS = 100  # per image (BOP's 2D-detection limit); a hedgerow image at 160x120 holds up to 85 fruit of visib >= 0.1


def decode(out: dict, K_net: np.ndarray, min_score: float = 0.3, max_det: int = MAX_DETECTIONS,
           class_obj_ids=(1, 2)) -> list[tuple]:
    """Network outputs of one image -> [(obj_id, score, box_net, R, t)] (box in network pixels); heatmap
    channel c is reported as obj_id ``class_obj_ids[c]`` (the training set's class map)."""
    # a cell gives one detection, of its hottest class (a fruit is ripe or unripe, not both): per-class peaks
    # alone made a quarter of the detections an other-class copy of a fruit (volume test, precision 0.59 -> 0.79)
    heat = torch.sigmoid(out["cls"][0])
    peak = torch.nn.functional.max_pool2d(heat[None], 3, 1, 1)[0]
    keep = (heat == peak) & (heat >= min_score) & (heat == heat.max(0, keepdim=True).values)
    c, j, i = torch.nonzero(keep, as_tuple=True)
    if len(c) == 0:
        return []
    s = heat[c, j, i]
    order = torch.argsort(s, descending=True)[:max_det]
    c, j, i, s = c[order], j[order], i[order], s[order]
    tr = out["trans"][0][:, j, i].T
    rot = out["rot"][0][:, j, i].T
    box = torch.exp(out["box"][0][:, j, i].T) * STRIDE
    cx, cy = (i.float() + 0.5) * STRIDE, (j.float() + 0.5) * STRIDE
    uv = torch.stack([(i.float() + 0.5 + tr[:, 0]) * STRIDE, (j.float() + 0.5 + tr[:, 1]) * STRIDE], 1)
    K = torch.as_tensor(K_net, dtype=torch.float32).expand(len(c), 3, 3)
    t = translation_from_centre(uv, torch.exp(tr[:, 2]) * 1000.0, K)
    R = axis_angle_to_matrix(rot)
    boxes = torch.stack([cx - box[:, 0], cy - box[:, 1], cx + box[:, 2], cy + box[:, 3]], 1)
    return [(int(class_obj_ids[int(cc)]), float(ss), bb.numpy().astype(float), RR.numpy().astype(float), tt.numpy().astype(float))
            for cc, ss, bb, RR, tt in zip(c, s, boxes.detach(), R.detach(), t.detach())]


class Predictor:
    """``Predictor(run_dir).predict(rgb, K) -> [Detection]`` — the Python API for one image."""

    def __init__(self, run: str | Path, threads: int = 1, min_score: float = 0.3, depth_fit: bool | None = None,
                 device: str = "cpu"):
        run = Path(run)
        path = run / "final.pt" if run.is_dir() else run
        if run.is_dir() and not path.exists():
            path = run / "last.pt"
        ck = load_checkpoint(path)
        torch.set_num_threads(max(1, int(threads)))
        self.cfg = PoseConfig(**ck["config"])
        self.size = tuple(ck["size"])
        self.class_obj_ids = list(ck.get("class_obj_ids", [1, 2]))  # older checkpoints: obj_id = index + 1
        self.device = device
        self.model = EfficientPose(self.cfg)
        self.model.load_state_dict(ck["model"])
        self.model.to(device).eval()
        self.min_score = min_score
        self.depth_fit = depth_fit
        self.pts = {int(o): np.asarray(v["pts"], float) for o, v in ck.get("models", {}).items()}
        self.stem = None  # the stem stage (pose/stem_stage.py), when the run has one: STEM_FILE beside the checkpoint
        if path.with_name(STEM_FILE).exists():
            self.stem = StemNet()
            self.stem.load_state_dict(load_checkpoint(path.with_name(STEM_FILE))["model"])
            self.stem.eval()

    @property
    def needs_depth(self) -> bool:
        return self.cfg.input == "rgbd"

    @torch.no_grad()
    def predict(self, rgb: np.ndarray, K, depth: np.ndarray | None = None) -> list[Detection]:
        """``rgb`` (H, W, 3) uint8, ``K`` its intrinsics, ``depth`` (H, W) mm (0 = invalid; rgbd models need
        it, and it refits t unless ``depth_fit`` was set False)."""
        H0, W0 = rgb.shape[:2]
        W, H = self.size
        sx, sy = W / W0, H / H0
        im = cv2.resize(rgb, (W, H), interpolation=cv2.INTER_AREA) if (W, H) != (W0, H0) else rgb
        d = None
        if depth is not None and self.needs_depth:
            d = cv2.resize(depth, (W, H), interpolation=cv2.INTER_NEAREST) if (W, H) != (W0, H0) else depth
        x = torch.from_numpy(network_input(im, d, self.cfg.input))[None].to(self.device)
        dets = decode({k: v.float().cpu() for k, v in self.model(x).items()}, scale_intrinsics(K, sx, sy), self.min_score,
                      class_obj_ids=self.class_obj_ids)
        fit = depth is not None and self.depth_fit is not False
        boxes = [np.array([(b[0] + 0.5) / sx - 0.5, (b[1] + 0.5) / sy - 0.5, (b[2] + 0.5) / sx - 0.5, (b[3] + 0.5) / sy - 0.5])
                 for _, _, b, _, _ in dets]
        axes = self.stem.predict_axes(rgb, K, boxes) if self.stem is not None and dets else None
        out = []
        for k, ((o, s, _, R, t), box) in enumerate(zip(dets, boxes)):
            if axes is not None:
                R = align_rotation(R, axes[k])
            if fit and o in self.pts:
                t = fit_translation(depth, np.asarray(K, float), R, t, self.pts[o])[0]
            out.append(Detection(o, s, box, R, t))
        return out


def predict_split(run, dataset, split: str, out_csv, threads: int = 1, min_score: float = 0.3,
                  progress: bool = True, depth_fit: bool | None = None, scenes=None, device: str = "cpu") -> dict:
    """Write BOP19 results for every image of a split (or of ``scenes``); returns {images, detections, fps}.
    ``depth_fit`` None: refit t from depth for rgbd models only; True: for any model (reads depth); False: never."""
    from hwangmod.bop import images, jsonio, layout
    from hwangmod.core.atomic import write_text_atomic
    from hwangmod.data import depth_path
    from hwangmod.evaluate.results import predict_info_path, save_results

    pred = Predictor(run, threads, min_score, device=device)
    pred.depth_fit = pred.needs_depth if depth_fit is None else depth_fit
    read_depth = pred.needs_depth or pred.depth_fit
    dl = layout.DatasetLayout(dataset)
    dl.require_split(split)
    rows, n_img, t_net = [], 0, 0.0
    for sid in dl.scene_ids(split):
        if scenes is not None and sid not in scenes:
            continue
        sl = dl.scene(split, sid)
        cams = jsonio.load_scene_camera(sl.scene_camera)
        for im in sorted(cams):
            rgb = images.load_rgb(sl.find_rgb(im))
            depth = images.load_depth(depth_path(sl, im), cams[im]["depth_scale"]) if read_depth else None
            t0 = time.perf_counter()
            dets = pred.predict(rgb, cams[im]["cam_K"], depth)
            dt = time.perf_counter() - t0
            t_net += dt
            n_img += 1
            for d in dets:
                rows.append({"scene_id": sid, "im_id": im, "obj_id": d.obj_id, "score": d.score, "R": d.R, "t": d.t,
                             "time": dt})
    save_results(out_csv, rows)
    info = {"min_score": float(min_score), "images": n_img, "detections": len(rows)}
    write_text_atomic(predict_info_path(out_csv), json.dumps(info, indent=1))
    return {**info, "fps": n_img / t_net if t_net else None}


def predict_images(run, photos, threads: int = 1, min_score: float = 0.3, device: str = "cpu") -> list[list[tuple]]:
    """``photos``: [(path, K)] of RGB photos -> per photo [(obj_id, score, box [x1, y1, x2, y2] px)] (no depth
    is read: an rgb model; an rgbd model cannot run on photos without depth and is refused)."""
    from hwangmod.bop import images
    from hwangmod.core.errors import HwangmodError

    pred = Predictor(run, threads, min_score, depth_fit=False, device=device)
    if pred.needs_depth:
        raise HwangmodError("an rgbd model needs depth, and these photos have none (train with --input rgb)", run)
    return [[(d.obj_id, d.score, d.box) for d in pred.predict(images.load_rgb(p), K)] for p, K in photos]
