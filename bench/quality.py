"""Cost–quality of Cycles settings: which sample budget each preset needs (issue 19, item 2).

For each preset (``--presets volume,orchard``, scenes/<preset>.toml as shipped, the job seed 3 of
bench/render.py) and each of ``--scenes`` scenes × ``--views`` views at ``--width`` × ``--height``:

1. **Reference**: ``--reference-spp`` samples (1,024), adaptive sampling off, no denoiser,
   ``--reference-bounces`` light bounces (8: twice the job default, so fewer bounces show as error) and
   a Cycles seed different from the grid's (the view's seed + 1: with the same seed a 256-spp render is
   the first quarter of the reference's samples and scores too well).
2. **Grid**: every sample count of ``--samples`` × (each ``--adaptive`` threshold at ``--base-bounces``,
   and each ``--bounces`` count at ``--base-adaptive``); 0 = adaptive sampling off. Each setting is
   rendered once, with OIDN on and Cycles' denoising passes stored, so one render gives both denoiser
   rows: OIDN's output (Combined) and the same samples undenoised (the Noisy Image pass). The undenoised
   row's time is the render's minus the denoiser's own cost, measured per image as the median difference
   of ``--denoise-pairs`` renders with and without OIDN at the cheapest setting (the bench also checks that
   the Noisy Image pass equals the render without OIDN).
3. **Quality** against the reference, on 8-bit sRGB as rgb/ stores it (before JPEG): PSNR and SSIM over the
   fruit pixels (the label pass's fruit ids) and over the whole image (hwangmod.render.quality).
4. **Time per image**: the RGB render plus the label render (the 1-sample pass every image also pays), in
   one process with the scene built once, as ``hwangmod render`` does.
5. **Labels**: the label pass's depth and index of every render are compared with the reference's; the
   table says whether all were identical (they must be: labels never depend on the RGB settings).

Aggregated per preset and setting over its images: mean s/image, the worst (min) and mean PSNR/SSIM. The
default picked for a preset is the cheapest setting whose worst fruit PSNR reaches ``--min-psnr`` (35 dB;
settings within 5 % of its time count as equally cheap, and the best of them wins: one timing per image),
among the settings measured on all of the preset's images (a ``--resume`` run may add images to a part of
the grid only).
Results: bench/results/quality.json (table), quality_raw.json (every render, written as it goes, so a cut
run keeps its data; ``--aggregate-only`` re-reads it), the plot docs/images/quality.png.

``--time SETTINGS`` (``samples:adaptive:bounces:denoiser`` comma-separated, e.g. ``16:0:4:oidn``) only
times those settings on the same images, ``--timing-runs`` times each (interleaved, no reference, no
metrics): min / median / max s per image into bench/results/quality_timing.json. Use it to re-time the
chosen default and its neighbours on an idle machine; the grid itself times each setting once.

``--preset NAME`` is ``--presets NAME``; ``--tag T`` writes quality<T>.json, quality<T>_raw.json and
docs/images/quality<T>.png instead (a preset measured apart from the shipped table, e.g. the hedgerow:
``--preset orchard --tag _hedgerow``).

Run: .venv/bin/python bench/quality.py [--presets volume,orchard] [--scenes 1] [--views 2]
     [--samples 8,16,32,64,128,256] [--adaptive 0,0.02] [--bounces 2,4] [--reference-spp 1024]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).parent))
from _common import machine, report  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
RAW = Path(__file__).parent / "results" / "quality_raw.json"
REFS = Path(__file__).parent / "results" / "quality_refs"
PLOT = REPO / "docs" / "images" / "quality.png"
REF_SEED_OFFSET = 1
KEY = ("preset", "samples", "adaptive", "bounces", "denoiser")


def grid(a) -> list[tuple[int, float, int]]:
    """(samples, adaptive threshold, bounces) of every render: samples x adaptive at the base bounces,
    samples x bounces at the base adaptive threshold."""
    out = []
    for s in a.samples:
        for t in a.adaptive:
            out.append((s, t, a.base_bounces))
        for b in a.bounces:
            out.append((s, a.base_adaptive, b))
    return list(dict.fromkeys(out))


def _labels_hash(p: dict) -> str:
    import numpy as np

    h = hashlib.sha1(np.ascontiguousarray(p["index"]).tobytes())
    h.update(np.ascontiguousarray(p["depth_mm"]).tobytes())
    return h.hexdigest()


def _noisy_rgb(exr: Path):
    """The Noisy Image pass of an OIDN render (8-bit sRGB): the same samples as Combined, undenoised."""
    import numpy as np
    import OpenEXR

    from hwangmod.render.exr import linear_to_srgb8

    with OpenEXR.File(str(exr), separate_channels=True) as f:
        ch = {}
        for part in f.parts:
            ch.update(part.channels)
    lin = np.stack([np.asarray(ch[f"ViewLayer.Noisy Image.{c}"].pixels) for c in "RGB"], axis=-1).astype(np.float64)
    return linear_to_srgb8(lin), lin


class Bench:
    """One preset's scenes: builds each once, renders the reference and the grid of every view."""

    def __init__(self, a, preset: str, tmp: Path):
        import bpy  # noqa: F401  (before trimesh/pymeshlab: see hwangmod.render.blender)
        from render import _job

        from hwangmod.farm.job import load_job

        job_args = SimpleNamespace(scenes=a.scenes, width=a.width, height=a.height, samples=1, adaptive=0.0)
        self.job = load_job(_job(tmp, job_args, preset, name=preset))
        self.assets = self.job.assets()
        self.a, self.preset = a, preset
        self.base = dict(self.job.render, denoiser="oidn")

    def time_settings(self, settings: list[tuple], runs: int) -> dict:
        """{setting: [s per image of every run and image]}: each setting rendered ``runs`` times per image."""
        from hwangmod.render.blender import BlenderRenderer
        from hwangmod.scene.sampler import sample_scene

        self.r = BlenderRenderer(self.base)
        out = {st: [] for st in settings}
        for k in range(self.a.scenes):
            scene = sample_scene(self.job.preset, self.job.sampling(), self.assets, k)
            self.r.build(scene, self.assets)
            for view in scene["views"][:self.a.views]:
                self._render(view, 1, 0.0, self.a.base_bounces, "oidn")  # warm-up: BVH, kernels, OIDN
                for _ in range(runs):
                    for st in settings:
                        s, ad, b, den = st
                        _, rgb_s, label_s = self._render(view, s, ad, b, den)
                        out[st].append(rgb_s + label_s)
                        print(f"{self.preset} {s}:{ad:g}:{b}:{den} {rgb_s + label_s:.2f} s", file=sys.stderr)
        return out

    def run(self, raw: list) -> None:
        from hwangmod.render.blender import BlenderRenderer
        from hwangmod.scene.sampler import sample_scene

        a = self.a
        self.r = BlenderRenderer(self.base)
        for k in range(a.scenes):
            scene = sample_scene(self.job.preset, self.job.sampling(), self.assets, k)
            self.r.build(scene, self.assets)
            self.r.bpy.context.scene.view_layers[0].cycles.denoising_store_passes = True
            for v, view in enumerate(scene["views"][:a.views]):
                self.image(f"{self.preset}/{k}/{v}", view, scene, raw)

    def _render(self, view, samples, adaptive, bounces, denoiser):
        self.r.cfg = dict(self.base, samples=samples, adaptive_threshold=adaptive, light_bounces=bounces, denoiser=denoiser)
        t, lab = time.perf_counter(), self.r.label_seconds
        p = self.r.render_view(view)
        label_s = self.r.label_seconds - lab
        return p, time.perf_counter() - t - label_s, label_s

    def reference(self, name: str, view: dict) -> dict:
        """The reference render of one image, cached in bench/results/quality_refs/ (a later run, e.g. with
        other grid settings, reuses it): {"rgb", "index", "depth_mm", "seconds"}."""
        import numpy as np

        a = self.a
        REFS.mkdir(parents=True, exist_ok=True)
        path = REFS / (f"{name.replace('/', '_')}_{a.width}x{a.height}_{a.reference_spp}spp_{a.reference_bounces}b"
                       f"_seed{view['cycles_seed']}.npz")
        if path.exists():
            z = np.load(path)
            return {k: z[k] for k in ("rgb", "index", "depth_mm")} | {"seconds": float(z["seconds"])}
        ref_view = dict(view, cycles_seed=int(view["cycles_seed"]) + REF_SEED_OFFSET)
        p, ref_s, _ = self._render(ref_view, a.reference_spp, 0.0, a.reference_bounces, "none")
        out = {"rgb": p["rgb"], "index": p["index"], "depth_mm": p["depth_mm"], "seconds": ref_s}
        np.savez_compressed(path, **out)
        return out

    def image(self, name: str, view: dict, scene: dict, raw: list) -> None:
        import numpy as np

        from hwangmod.render.quality import fruit_mask, psnr, ssim

        a = self.a
        done = {(r["samples"], r["adaptive"], r["bounces"], r["denoiser"]) for r in raw if r["image"] == name}
        todo = [(s, ad, b) for s, ad, b in grid(a) if any((s, ad, b, d) not in done for d in a.denoisers
                                                          if d in ("none", "oidn") or s <= a.extra_max_samples)]
        if not todo:
            print(f"{name}: already measured", file=sys.stderr)
            return
        t0 = time.perf_counter()
        ref = self.reference(name, view)
        labels = _labels_hash(ref)
        mask = fruit_mask(ref["index"])
        print(f"{name}: reference {a.reference_spp} spp ({ref['seconds']:.0f} s), {int(mask.sum())} fruit px", file=sys.stderr)
        s0, ad0 = min(a.samples), a.base_adaptive
        pairs, noisy_err = [], 0.0
        for _ in range(a.denoise_pairs):
            pn, tn, _ = self._render(view, s0, ad0, a.base_bounces, "none")
            _, to, _ = self._render(view, s0, ad0, a.base_bounces, "oidn")
            pairs.append(to - tn)
            noisy_err = max(noisy_err, float(np.abs(_noisy_rgb(Path(self.r._tmp.name) / "rgb.exr")[1] - pn["rgb_linear"]).max()))
        denoise_s = max(statistics.median(pairs), 0.0)

        def row(s, ad, b, den, img, t, label_s, same):
            raw.append({"preset": self.preset, "image": name, "samples": s, "adaptive": ad, "bounces": b,
                        "denoiser": den, "rgb_s": t, "label_s": label_s, "s_per_image": t + label_s,
                        "psnr_fruit": psnr(img, ref["rgb"], mask), "psnr_all": psnr(img, ref["rgb"]),
                        "ssim_fruit": ssim(img, ref["rgb"], mask), "ssim_all": ssim(img, ref["rgb"]),
                        "labels_identical": same, "denoise_s": denoise_s, "noisy_pass_max_err": noisy_err,
                        "reference_s": ref["seconds"], "fruit_px": int(mask.sum())})
            print(f"  {s:4d} spp adaptive {ad:g} bounces {b} {den}: {t:6.1f} s, fruit PSNR {raw[-1]['psnr_fruit']:.1f} dB",
                  file=sys.stderr)

        for s, ad, b in todo:
            if {(s, ad, b, "none"), (s, ad, b, "oidn")} - done:  # one render: OIDN's output and its noisy input
                p, rgb_s, label_s = self._render(view, s, ad, b, "oidn")
                noisy = _noisy_rgb(Path(self.r._tmp.name) / "rgb.exr")[0]
                same = _labels_hash(p) == labels
                for den, img, t in (("none", noisy, rgb_s - denoise_s), ("oidn", p["rgb"], rgb_s)):
                    if den in a.denoisers and (s, ad, b, den) not in done:
                        row(s, ad, b, den, img, t, label_s, same)
            for den in a.denoisers:
                if den not in ("none", "oidn") and s <= a.extra_max_samples and (s, ad, b, den) not in done:
                    p, rgb_s, label_s = self._render(view, s, ad, b, den)
                    row(s, ad, b, den, p["rgb"], rgb_s, label_s, _labels_hash(p) == labels)
            _save_raw(raw)
        print(f"{name}: done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)


def _save_raw(raw: list) -> None:
    RAW.parent.mkdir(exist_ok=True)
    RAW.write_text(json.dumps({"machine": machine(), "renders": raw}, indent=0))


def aggregate(raw: list, min_psnr: float) -> tuple[list[dict], dict]:
    """-> (one row per preset and setting over its images, {preset: the chosen row})."""
    from hwangmod.render.quality import cheapest

    groups: dict[tuple, list] = {}
    for r in raw:
        groups.setdefault(tuple(r[k] for k in KEY), []).append(r)
    rows = []
    for key, rs in sorted(groups.items()):
        row = dict(zip(KEY, key))
        row["images"] = len(rs)
        row["s_per_image"] = statistics.mean(r["s_per_image"] for r in rs)
        for q in ("psnr_fruit", "psnr_all", "ssim_fruit", "ssim_all"):
            row[f"{q}_min"] = min(r[q] for r in rs)
            row[f"{q}_mean"] = statistics.mean(r[q] for r in rs)
        row["labels_identical"] = all(r["labels_identical"] for r in rs)
        rows.append(row)
    chosen = {}
    for p in dict.fromkeys(r["preset"] for r in rows):
        mine = [r for r in rows if r["preset"] == p]
        n = max(r["images"] for r in mine)  # only settings measured on every image of the preset compete
        c = cheapest([r for r in mine if r["images"] == n], min_psnr)
        chosen[p] = c
        for r in rows:
            if r["preset"] == p:
                r["default"] = "<- default" if r is c else ""
    return rows, chosen


def plot(rows: list[dict], chosen: dict, min_psnr: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    presets = list(dict.fromkeys(r["preset"] for r in rows))
    fig, axes = plt.subplots(1, len(presets), figsize=(6.2 * len(presets), 4.6), squeeze=False)
    for ax, p in zip(axes[0], presets):
        series: dict[tuple, list] = {}
        n = max(r["images"] for r in rows if r["preset"] == p)
        for r in rows:
            if r["preset"] == p:
                series.setdefault((r["images"] == n, r["denoiser"], r["adaptive"], r["bounces"]), []).append(r)
        for (full, den, ad, b), rs in sorted(series.items(), key=lambda kv: (not kv[0][0],) + kv[0][1:]):
            rs.sort(key=lambda r: r["samples"])
            some = "" if full else f" ({rs[0]['images']} of {n} images)"
            ax.plot([r["s_per_image"] for r in rs], [r["psnr_fruit_min"] for r in rs], marker="x" if den == "none" else "o",
                    ls="--" if den == "none" else "-", alpha=1.0 if full else 0.35, lw=1.6 if full else 1.0,
                    label=f"{den}, adaptive {ad:g}, {b} bounces{some}")
            for r in rs:
                ax.annotate(str(r["samples"]), (r["s_per_image"], r["psnr_fruit_min"]), fontsize=6,
                            textcoords="offset points", xytext=(2, 2))
        ax.axhline(min_psnr, color="k", lw=0.8, ls=":")
        c = chosen.get(p)
        if c:
            ax.plot([c["s_per_image"]], [c["psnr_fruit_min"]], "r*", ms=14, label=f"default (cheapest ≥ {min_psnr:g} dB)")
        ax.set_xscale("log")
        ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("s per image (RGB + label render, 2-core CPU)")
        ax.set_ylabel("worst-image PSNR on fruit pixels, dB")
        ax.set_title(f"{p}: worst of {n} images vs 1,024 spp (faded: fewer)", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, loc="lower right")
    fig.tight_layout()
    PLOT.parent.mkdir(exist_ok=True)
    fig.savefig(PLOT, dpi=110)


def time_only(a) -> None:
    from _common import spread

    settings = []
    for item in a.time.split(","):
        s, ad, b, den = item.split(":")
        settings.append((int(s), float(ad), int(b), den))
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for p in a.presets.split(","):
            for st, times in Bench(a, p, Path(d)).time_settings(settings, a.timing_runs).items():
                sp = spread(times)
                rows.append({"preset": p, "samples": st[0], "adaptive": st[1], "bounces": st[2], "denoiser": st[3],
                             "measurements": sp["runs"], "min_s": sp["min"], "median_s": sp["median"], "max_s": sp["max"],
                             "images_per_hour": 3600 / sp["median"]})
    report(f"quality_timing{a.tag}", rows, meta={"args": vars(a), "runs_per_image": a.timing_runs})


def main() -> None:
    ap = argparse.ArgumentParser()
    nums = lambda t: (lambda s: [t(x) for x in s.split(",") if x])  # noqa: E731
    ap.add_argument("--presets", default="volume,orchard")
    ap.add_argument("--preset", default=None, help="one preset: the same as --presets NAME")
    ap.add_argument("--tag", default="", help="suffix of the result files and the plot (see the docstring)")
    ap.add_argument("--scenes", type=int, default=1)
    ap.add_argument("--views", type=int, default=2)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--samples", type=nums(int), default=[8, 16, 32, 64, 128, 256])
    ap.add_argument("--adaptive", type=nums(float), default=[0.0, 0.02])
    ap.add_argument("--bounces", type=nums(int), default=[2, 4])
    ap.add_argument("--base-adaptive", type=float, default=0.02)
    ap.add_argument("--base-bounces", type=int, default=4)
    ap.add_argument("--reference-spp", type=int, default=1024)
    ap.add_argument("--reference-bounces", type=int, default=8)
    ap.add_argument("--denoise-pairs", type=int, default=3)
    ap.add_argument("--min-psnr", type=float, default=35.0)
    ap.add_argument("--denoisers", type=lambda x: x.split(","), default=["none", "oidn"],
                    help="none and oidn come from one render; oidn-balanced, oidn-fast each render again")
    ap.add_argument("--extra-max-samples", type=int, default=1 << 30,
                    help="render oidn-balanced/oidn-fast only up to this sample count")
    ap.add_argument("--resume", action="store_true", help="keep quality_raw.json's renders, add what is missing")
    ap.add_argument("--aggregate-only", action="store_true", help="re-read quality_raw.json, no rendering")
    ap.add_argument("--time", default="", help="only time these samples:adaptive:bounces:denoiser settings")
    ap.add_argument("--timing-runs", type=int, default=3)
    a = ap.parse_args()
    global RAW, PLOT
    if a.preset:
        a.presets = a.preset
    if a.tag:
        RAW, PLOT = RAW.with_name(f"quality{a.tag}_raw.json"), PLOT.with_name(f"quality{a.tag}.png")
    if a.time:
        return time_only(a)
    if a.aggregate_only:
        raw = json.loads(RAW.read_text())["renders"]
    else:
        raw = json.loads(RAW.read_text())["renders"] if a.resume and RAW.exists() else []
        with tempfile.TemporaryDirectory() as d:
            for p in a.presets.split(","):
                Bench(a, p, Path(d)).run(raw)
    rows, chosen = aggregate(raw, a.min_psnr)
    report(f"quality{a.tag}", [{k: v for k, v in r.items() if not k.endswith("_mean") or k == "psnr_fruit_mean"} for r in rows],
           meta={"args": vars(a), "min_psnr": a.min_psnr,
                 "chosen": chosen, "labels_identical": all(r["labels_identical"] for r in rows)})
    print("labels identical across every setting:", all(r["labels_identical"] for r in rows))
    for p, c in chosen.items():
        print(f"{p}: default " + (f"{c['samples']} spp, adaptive {c['adaptive']:g}, {c['bounces']} bounces, "
                                  f"denoiser {c['denoiser']}: {c['s_per_image']:.2f} s/image, worst fruit PSNR "
                                  f"{c['psnr_fruit_min']:.1f} dB" if c else f"none reaches {a.min_psnr} dB"))
    plot(rows, chosen, a.min_psnr)


if __name__ == "__main__":
    main()
