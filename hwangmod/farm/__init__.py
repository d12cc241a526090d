"""Render farm: job specs, shards, the scene-by-scene runner with atomic output and resume, executors,
job status, and merging datasets rendered apart.

Owns: ``jobs/*.toml`` parsing and validation (job.py), shard selection incl. array-job environment
variables (shards.py), the loop over a job's scenes and split finalisation (runner.py), one scene's
pipeline — sample, render, depth noise, effects, annotate, write into a temporary folder renamed into
place (pipeline.py), the book-keeping under ``<out>/.hwangmod/`` — made_with, claims, progress markers,
done / failed records, complete scenes, the job record (bookkeeping.py), the local-process and Dask
executors (executors.py, the only module that imports ``dask``), ``hwangmod jobs status`` (status.py),
``hwangmod merge`` (merge.py, finalised datasets and shard folders) and their commands (cli.py).
``JobSpec.classes()``, ``assets()`` and ``job_toml()`` are what callers need from a job.

May import: the standard library, numpy, tqdm; hwangmod.core.errors, config, atomic, classes, geometry;
hwangmod.bop (every dataset file name, path, loader and writer comes from there: farm spells none);
hwangmod.scene (presets, sampler, spec), hwangmod.annotate, and hwangmod.render (``create_engine``
imports the engine the job names, so bpy loads only when a Cycles job runs). Only the top of the stack
(hwangmod.cli, hwangmod.render_job, e2e.py) imports farm. Units as in bop/: mm in the dataset files.
"""
