"""hwangmod: synthetic citrus 6D-pose data factory and BOP dataset toolkit.

Importing the package is cheap: heavy parts (bpy, torch, dask) load only when used. Only
``hwangmod/render/`` imports bpy, only ``hwangmod/pose/`` torch, only the farm executor dask.
The ``hwangmod`` command is ``hwangmod/cli.py``, which only assembles the per-package ``cli.py``
modules (mesh, farm, validate, stats, evaluate, track, pose, annotate, export); each of those
registers its commands with ``add_parser(sub)`` and imports its library inside the run functions.
This module imports nothing but :mod:`hwangmod.farm.runner`, lazily, in :func:`render_job`.
"""

__version__ = "0.1.0"


def render_job(job, **overrides):
    """Render a job (path to jobs/*.toml or a loaded JobSpec). See :func:`hwangmod.farm.runner.render_job`."""
    from hwangmod.farm.runner import render_job as _render_job

    return _render_job(job, **overrides)


__all__ = ["__version__", "render_job"]
