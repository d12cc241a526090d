"""The domain-gap figure: one panel per statistic, both sides' histograms (densities) overlaid, the
Wasserstein distance in the title. Drawn from the report's JSON alone (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

COLOURS = {"synthetic": "#d9731a", "real": "#2a6fb0"}


def plot_report(report: dict, path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    stats = report["statistics"]
    n = len(stats)
    cols = 4
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows))
    for ax, st in zip(np.ravel(axes), stats.values()):
        h = st["hist"]
        edges = np.asarray(h["edges"], float)
        if edges.size > 1:
            for side in ("synthetic", "real"):
                ax.stairs(h[side], edges, fill=True, alpha=0.35, color=COLOURS[side], label=side)
                ax.stairs(h[side], edges, color=COLOURS[side], lw=1.2)
                p50 = st[side]["p50"]
                if p50 is not None:
                    ax.axvline(p50, color=COLOURS[side], ls="--", lw=1)
        w = st["wasserstein"]
        ax.set_title(f"{st['title']}\nW1 = {'-' if w is None else format(w, '.3g')}", fontsize=9)
        ax.set_xlabel(f"{st['unit']}, one value per {st['per']}", fontsize=8)
        ax.set_ylabel("density", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in np.ravel(axes)[n:]:
        ax.axis("off")
    np.ravel(axes)[0].legend(fontsize=8)
    s, r = report["synthetic"], report["real"]
    fig.suptitle(f"synthetic {Path(s['path']).name}: {s['images']} images, {s['fruit']} fruit  vs  "
                 f"real {Path(r['path']).name}: {r['images']} images, {r['fruit']} fruit (dashed: medians)", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
