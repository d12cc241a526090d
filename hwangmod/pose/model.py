"""EfficientPose-style network, small enough for a CPU.

Backbone: EfficientNet-style MBConv blocks (depthwise-separable convolutions, squeeze-and-excitation,
SiLU) with compound scaling: for φ, width × 1.1^φ, depth × 1.2^φ, input resolution 128 + 32 φ (long
side). Strides 8, 16, 32 feed a BiFPN (fast normalised fusion, top-down and bottom-up, repeated
``bifpn_layers`` times). Four heads on the fused stride-8 map, one prediction per feature cell
("centre cells", see docs/trainer.md):

* class   — a heatmap per class (sigmoid; peak = the cell holding the object's projected centre);
* box     — distances of the amodal box edges from the cell centre (log space, in cells);
* translation — sub-cell offset of the projected centre (2) and log depth (1), t from K (geometry.py);
* rotation — axis-angle (3), then ``refine_steps`` refinement steps that see the features and the
  current rotation and add a correction, as EfficientPose's iterative rotation refinement.

Input (``PoseConfig.input``): ``rgb`` — 3 channels in [0, 1]; ``rgbd`` — those plus depth in metres
(0 where invalid) and a validity channel, the layout :func:`hwangmod.pose.inputs.network_input` builds.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import nn
from torch.nn import functional as F

STRIDE = 8
INPUT_CHANNELS = {"rgb": 3, "rgbd": 5}  # RGB; RGB + depth (m) + depth valid
BASE_CHANNELS = (16, 24, 40, 80, 112)
BASE_DEPTHS = (1, 2, 2, 2, 1)


@dataclass
class PoseConfig:
    phi: int = 0
    num_classes: int = 2
    refine_steps: int = 1
    input: str = "rgb"  # "rgb" or "rgbd" (see the module docstring)
    long_side: int | None = None  # input long side (px); None: 128 + 32 phi

    def __post_init__(self):
        if self.input not in INPUT_CHANNELS:
            raise ValueError(f"input must be one of {', '.join(INPUT_CHANNELS)}, got {self.input!r}")

    @property
    def in_channels(self) -> int:
        return INPUT_CHANNELS[self.input]

    @property
    def width(self) -> float:
        return 1.1 ** self.phi

    @property
    def depth(self) -> float:
        return 1.2 ** self.phi

    @property
    def resolution(self) -> int:
        """Input long side (px); the short side keeps the dataset's aspect ratio, rounded to 32."""
        return self.long_side or 128 + 32 * self.phi

    @property
    def bifpn_channels(self) -> int:
        return int(32 + 16 * self.phi)

    @property
    def bifpn_layers(self) -> int:
        return 1 + self.phi // 2

    def to_dict(self) -> dict:
        return asdict(self)


def _ch(c, w):
    return max(8, int(math.ceil(c * w / 8) * 8))


class MBConv(nn.Module):
    def __init__(self, cin, cout, stride, expand=4, se=0.25):
        super().__init__()
        mid = cin * expand
        self.use_res = stride == 1 and cin == cout
        self.expand = nn.Sequential(nn.Conv2d(cin, mid, 1, bias=False), nn.BatchNorm2d(mid), nn.SiLU()) if expand != 1 else nn.Identity()
        mid = mid if expand != 1 else cin
        self.dw = nn.Sequential(nn.Conv2d(mid, mid, 3, stride, 1, groups=mid, bias=False), nn.BatchNorm2d(mid), nn.SiLU())
        sq = max(4, int(cin * se))
        self.se = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Conv2d(mid, sq, 1), nn.SiLU(), nn.Conv2d(sq, mid, 1), nn.Sigmoid())
        self.project = nn.Sequential(nn.Conv2d(mid, cout, 1, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        y = self.dw(self.expand(x))
        y = self.project(y * self.se(y))
        return x + y if self.use_res else y


class Backbone(nn.Module):
    def __init__(self, cfg: PoseConfig):
        super().__init__()
        chs = [_ch(c, cfg.width) for c in BASE_CHANNELS]
        self.stem = nn.Sequential(nn.Conv2d(cfg.in_channels, chs[0], 3, 2, 1, bias=False), nn.BatchNorm2d(chs[0]), nn.SiLU())
        stages, cin = [], chs[0]
        for i, (c, d) in enumerate(zip(chs, BASE_DEPTHS)):
            n = max(1, int(math.ceil(d * cfg.depth)))
            blocks = [MBConv(cin, c, 1 if i == 0 else 2, expand=1 if i == 0 else 4)]
            blocks += [MBConv(c, c, 1) for _ in range(n - 1)]
            stages.append(nn.Sequential(*blocks))
            cin = c
        self.stages = nn.ModuleList(stages)
        self.out_channels = chs[2:]

    def forward(self, x):
        x = self.stem(x)
        feats = []
        for i, s in enumerate(self.stages):
            x = s(x)
            if i >= 2:
                feats.append(x)
        return feats  # strides 8, 16, 32


class SepConv(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.op = nn.Sequential(nn.Conv2d(c, c, 3, 1, 1, groups=c, bias=False), nn.Conv2d(c, c, 1, bias=False),
                                nn.BatchNorm2d(c), nn.SiLU())

    def forward(self, x):
        return self.op(x)


class BiFPNLayer(nn.Module):
    """P3, P4, P5 -> fused P3, P4, P5 with learnable, non-negative, normalised fusion weights.

    The heads read only P3, so the last layer runs the top-down path alone (``top_down_only``): its
    bottom-up outputs would feed nothing.
    """

    def __init__(self, c, top_down_only: bool = False):
        super().__init__()
        self.top_down_only = top_down_only
        fusions = (2, 2) if top_down_only else (2, 2, 3, 2)
        self.w = nn.ParameterList([nn.Parameter(torch.ones(n)) for n in fusions])
        self.convs = nn.ModuleList([SepConv(c) for _ in fusions])

    def _fuse(self, i, xs):
        w = F.relu(self.w[i])
        w = w / (w.sum() + 1e-4)
        return self.convs[i](sum(wi * x for wi, x in zip(w, xs)))

    def forward(self, p3, p4, p5):
        p4_td = self._fuse(0, [p4, F.interpolate(p5, size=p4.shape[-2:], mode="nearest")])
        p3_out = self._fuse(1, [p3, F.interpolate(p4_td, size=p3.shape[-2:], mode="nearest")])
        if self.top_down_only:
            return p3_out, p4_td, p5
        p4_out = self._fuse(2, [p4, p4_td, F.adaptive_max_pool2d(p3_out, p4.shape[-2:])])
        p5_out = self._fuse(3, [p5, F.adaptive_max_pool2d(p4_out, p5.shape[-2:])])
        return p3_out, p4_out, p5_out


def _head(c, cout, layers=2):
    mods = []
    for _ in range(layers):
        mods += [nn.Conv2d(c, c, 3, 1, 1, groups=c, bias=False), nn.Conv2d(c, c, 1, bias=False), nn.BatchNorm2d(c), nn.SiLU()]
    mods.append(nn.Conv2d(c, cout, 1))
    return nn.Sequential(*mods)


class EfficientPose(nn.Module):
    def __init__(self, cfg: PoseConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or PoseConfig()
        self.backbone = Backbone(cfg)
        c = cfg.bifpn_channels
        self.lateral = nn.ModuleList([nn.Sequential(nn.Conv2d(ci, c, 1, bias=False), nn.BatchNorm2d(c))
                                      for ci in self.backbone.out_channels])
        n = cfg.bifpn_layers
        self.bifpn = nn.ModuleList([BiFPNLayer(c, top_down_only=k == n - 1) for k in range(n)])
        self.cls = _head(c, cfg.num_classes)
        self.box = _head(c, 4)
        self.trans = _head(c, 3)
        self.rot = _head(c, 3)
        self.refine = nn.ModuleList([nn.Sequential(nn.Conv2d(c + 3, c, 3, 1, 1, bias=False), nn.BatchNorm2d(c), nn.SiLU(),
                                                   nn.Conv2d(c, 3, 1)) for _ in range(cfg.refine_steps)])
        prior = 0.01
        nn.init.constant_(self.cls[-1].bias, -math.log((1 - prior) / prior))
        nn.init.zeros_(self.rot[-1].weight)
        nn.init.zeros_(self.rot[-1].bias)
        for r in self.refine:
            nn.init.zeros_(r[-1].weight)
            nn.init.zeros_(r[-1].bias)
        # channels-last (NHWC) weights and activations: oneDNN's CPU convolutions run a training step of
        # 16 x 160x128 (phi 1, one thread) in 0.49 instead of 0.65 CPU s (docs/benchmarks.md); the values
        # of the weights (and the state dict's) are those of the default layout
        self.to(memory_format=torch.channels_last)

    def forward(self, x) -> dict:
        """x (B, 3 or 5, H, W): RGB in [0, 1] (+ depth m, valid) -> per stride-8 cell: cls logits (B, C, h, w),
        box (B, 4, h, w) log-distances, trans (B, 3, h, w) = [du, dv, log tz/1000], rot (B, 3, h, w) axis-angle."""
        mean = x.new_tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
        std = x.new_tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
        x = torch.cat([(x[:, :3] - mean) / std, x[:, 3:]], 1) if x.shape[1] > 3 else (x - mean) / std
        x = x.contiguous(memory_format=torch.channels_last)
        feats = self.backbone(x)
        p = [lat(f) for lat, f in zip(self.lateral, feats)]
        for layer in self.bifpn:
            p = layer(*p)
        f = p[0]
        rot = self.rot(f)
        for r in self.refine:
            rot = rot + r(torch.cat([f, rot], 1))
        return {"cls": self.cls(f), "box": self.box(f), "trans": self.trans(f), "rot": rot}


def input_size(cfg: PoseConfig, width: int, height: int) -> tuple[int, int]:
    """Network input (W, H): long side = cfg.resolution, both multiples of 32, aspect ratio kept."""
    s = cfg.resolution / max(width, height)
    return max(32, int(round(width * s / 32)) * 32), max(32, int(round(height * s / 32)) * 32)
