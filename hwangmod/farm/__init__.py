"""Render farm: job specs, shards, the scene-by-scene runner with atomic output and resume, executors,
job status, and merging datasets rendered apart.

Owns: ``jobs/*.toml`` parsing and validation (job.py), shard selection incl. array-job environment
variables (shards.py), rendering a job scene by scene into temporary folders renamed into place, the
book-keeping under ``<out>/.hwangmod/`` and split finalisation (runner.py), the local-process and Dask
executors (executors.py, the only module that imports ``dask``), ``hwangmod jobs status`` (status.py),
``hwangmod merge`` (merge.py) and their commands (cli.py).

May import: the standard library, numpy, tqdm; hwangmod.core.errors, config, atomic, classes, geometry;
hwangmod.bop (every dataset file name, path, loader and writer comes from there: farm spells none);
hwangmod.scene (presets, sampler, spec), hwangmod.annotate, and hwangmod.render lazily inside the runner
(the renderer is chosen per job, so bpy loads only when a Cycles job runs). Only the top of the stack
(hwangmod.cli, hwangmod.render_job, e2e.py) imports farm. Units as in bop/: mm in the dataset files.
"""
