"""``hwangmod stats``: what is in a BOP dataset, and how it differs from real photos.

* :mod:`hwangmod.stats.table` — ``hwangmod stats DATASET``: per split and class, instances, occlusion
  bands, camera distance, box sizes (JSON files only); the table, ``--json`` and ``--plots``.
* :mod:`hwangmod.stats.gap` — ``hwangmod stats DATASET --against REAL``: the domain-gap report (fruit per
  image, box size, fruit and non-fruit colour, brightness, sky fraction, sharpness, noise; a 1-D Wasserstein
  distance each), measured per image by :mod:`hwangmod.stats.measure` on images that
  :mod:`hwangmod.stats.sources` reads (the BOP dataset; real photos with COCO or YOLO boxes).
* :mod:`hwangmod.stats.cli` — the command (``add_parser``, ``run``).

The table's names are re-exported here (``from hwangmod.stats import dataset_stats, Hist``), as they were
when stats was one module.
"""

from hwangmod.stats.cli import add_parser, run
from hwangmod.stats.table import (
    BANDS,
    MAX_BARS,
    TABLE_LEGEND,
    VISIB_BINS,
    ClassStats,
    Hist,
    dataset_stats,
    format_table,
    histogram_bars,
    split_stats,
    write_plots,
)

__all__ = ["BANDS", "MAX_BARS", "TABLE_LEGEND", "VISIB_BINS", "ClassStats", "Hist", "add_parser", "dataset_stats",
           "format_table", "histogram_bars", "run", "split_stats", "write_plots"]
