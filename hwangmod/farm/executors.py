"""Executors: run a job's shards as separate processes on this machine, or as tasks on a Dask cluster.

Each shard runs in its own ``python -m hwangmod render JOB --shard I/N`` process (one Blender process per
shard). The local executor restarts a worker's process every ``restart_every`` scenes so memory stays
flat over long shards, and restarts a crashed one (up to ``max_restarts`` times in a row without
progress). The Dask executor submits one task per shard; a task runs its shard in a fresh subprocess on
the worker (the output folder must be on a filesystem every worker sees), raises on a non-zero exit so
Dask retries it (``retries``), and Dask reschedules tasks of lost workers itself. The split is finalized
here once every scene is complete; results are identical to a single-process run (see shards.py).
"""

from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from hwangmod.core.errors import HwangmodError, require
from hwangmod.farm.bookkeeping import complete_scenes, state_dir
from hwangmod.farm.job import JobSpec, load_job
from hwangmod.farm.runner import RenderSummary, finalize_job, peak_rss_mib
from hwangmod.farm.shards import shard_scenes

EXIT_BAD_INPUT = 2
CYCLES_THREADS_PER_WORKER = 4  # on big CPUs: a few workers of 4 Cycles threads each (see plan_workers)


def plan_workers(cores: int | None = None) -> tuple[int, int]:
    """``--workers auto``: (workers, Cycles threads each) for this many cores (default: the CPUs this
    process may use). Each worker also does serial work per scene (sampling, building the Blender scene,
    annotating, PNG encoding), which a single Cycles process leaves the other cores idle during; several
    workers overlap it, but each costs a whole Blender (~0.5 GiB) and they compete for cache. Measured on
    2 cores (bench/farm.py, two runs): one process with 2 threads renders 1,940-2,450 images/hour against
    1,880-1,980 for 2 workers x 1 thread, so up to 4 cores: one worker with every core; up to 8: two workers splitting them;
    above: workers of 4 threads (Cycles' near-linear scaling to ~4 threads per process; above 2 cores
    not measured here)."""
    import os

    if cores is None:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    n = max(1, int(cores))
    if n <= 4:
        return 1, n
    if n <= 8:
        return 2, n // 2
    return n // CYCLES_THREADS_PER_WORKER, CYCLES_THREADS_PER_WORKER


@dataclass
class JobArgs:
    """What every shard process needs to see the same job as this one."""

    job: str
    out: str | None = None
    scenes: int | None = None
    seed: int | None = None
    threads: int | None = None  # Cycles threads per shard process (overrides [render] threads)

    def argv(self, shard: tuple[int, int], max_scenes: int | None = None) -> list[str]:
        a = [sys.executable, "-m", "hwangmod", "render", str(self.job), "--shard", f"{shard[0]}/{shard[1]}",
             "--no-progress", "--no-finalize"]
        for flag, v in (("--out", self.out), ("--scenes", self.scenes), ("--seed", self.seed), ("--threads", self.threads),
                        ("--max-scenes", max_scenes)):
            if v is not None:
                a += [flag, str(v)]
        return a

    def spec(self) -> JobSpec:
        return load_job(self.job, out=self.out, scenes=self.scenes, seed=self.seed, threads=self.threads)


def _bar(total, done, enabled, desc):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=done, unit="scene", desc=desc, file=sys.stderr, dynamic_ncols=True)


def run_local(args: JobArgs, workers: int, restart_every: int = 50, max_restarts: int = 3,
              progress: bool = True, poll_s: float = 0.5) -> RenderSummary:
    """W shard processes (shard i/W each), restarted every ``restart_every`` scenes."""
    if workers < 1:
        raise HwangmodError(f"--workers must be at least 1, got {workers}")
    if restart_every < 1:
        raise HwangmodError(f"--restart-every must be at least 1, got {restart_every}")
    spec = args.spec()
    total = spec.job["scenes"]
    t0 = time.perf_counter()
    before = complete_scenes(spec)
    shards = [(i, workers) for i in range(workers)]
    remaining = {s: [k for k in shard_scenes(total, s) if k not in before] for s in shards}
    procs, fails = {}, {s: 0 for s in shards}
    logs = state_dir(spec.out, spec.job["split"]) / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    bar = _bar(total, len(before), progress, f"render ×{workers}")
    last_err = ""
    try:
        while True:
            done = complete_scenes(spec)
            for s in shards:
                left = [k for k in remaining[s] if k not in done]
                p = procs.get(s)
                if p is not None and p.poll() is None:
                    continue
                if p is not None:
                    p.hw_log.close()
                    err = _tail(p.hw_log.name)
                    if p.returncode == EXIT_BAD_INPUT:
                        raise HwangmodError(err or "a shard process rejected the job")
                    progressed = len(left) < len(p.hw_left)
                    if p.returncode != 0 and not progressed:
                        fails[s] += 1
                        last_err = err or f"exit code {p.returncode}"
                        if fails[s] > max_restarts:
                            raise HwangmodError(f"shard {s[0]}/{s[1]} failed {fails[s]} times in a row: {last_err}")
                    elif progressed:
                        fails[s] = 0
                    if p.returncode == 0 and not progressed and left:
                        left = []  # the shard reports nothing left to do (failed scenes are recorded)
                    procs.pop(s)
                    remaining[s] = left
                if left:
                    log = open(logs / f"shard-{s[0]}-of-{s[1]}.log", "ab")
                    q = subprocess.Popen(args.argv(s, restart_every), stdout=subprocess.DEVNULL, stderr=log)
                    q.hw_left, q.hw_log = left, log
                    procs[s] = q
            if bar is not None:
                bar.n = len(done)
                bar.refresh()
            if not procs:
                break
            time.sleep(poll_s)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
            p.hw_log.close()
        if bar is not None:
            bar.close()
    summ = _finish(spec, before, t0)
    summ.peak_rss_mib = peak_rss_mib("children")
    return summ


def _tail(path) -> str:
    """The last non-empty line a shard process wrote to its log."""
    try:
        lines = [ln for ln in Path(path).read_bytes()[-4096:].decode(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1].strip() if lines else ""


def _finish(spec: JobSpec, before: set, t0: float) -> RenderSummary:
    done = complete_scenes(spec)
    total = spec.job["scenes"]
    if len(done) == total:
        summ = finalize_job(spec)
    else:
        summ = RenderSummary(str(spec.out), spec.job["split"], total)
    summ.scenes_total = total
    summ.scenes_skipped = len(before)
    summ.scenes_done = len(done - before)
    summ.scenes_failed = total - len(done)
    summ.images = summ.scenes_done * spec.job["views"]
    summ.seconds = time.perf_counter() - t0
    return summ


def _dask_shard(argv: list[str]) -> str:
    """Run on a Dask worker: one shard in a fresh process; raise on failure so Dask retries it."""
    r = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    err = r.stderr.decode(errors="replace").strip()
    if r.returncode != 0:
        raise RuntimeError(err.splitlines()[-1] if err else f"shard exited with code {r.returncode}")
    return err.splitlines()[-1] if err else ""


def run_dask(args: JobArgs, scheduler: str, shards: int | None = None, retries: int = 2,
             progress: bool = True) -> RenderSummary:
    """Submit one task per shard to the Dask scheduler at ``scheduler`` and wait for all of them."""
    require("dask.distributed", "farm")
    from dask.distributed import Client, as_completed

    spec = args.spec()
    total = spec.job["scenes"]
    t0 = time.perf_counter()
    before = complete_scenes(spec)
    try:
        client = Client(scheduler, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise HwangmodError(f"cannot reach the Dask scheduler at {scheduler} ({exc})") from None
    try:
        if shards is None:
            threads = sum(client.nthreads().values()) or 1
            shards = max(1, min(total, 4 * threads))
        if shards < 1:
            raise HwangmodError(f"--shards must be at least 1, got {shards}")
        futures = [client.submit(_dask_shard, args.argv((i, shards)), key=f"hwangmod-{spec.job['name']}-{i}-of-{shards}",
                                 retries=retries, pure=False) for i in range(shards)]
        bar = _bar(shards, 0, progress, "dask shards")
        errors = []
        for fut in as_completed(futures):
            if fut.status == "error":
                errors.append(str(fut.exception()))
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
    finally:
        client.close()
    summ = _finish(spec, before, t0)
    if errors and summ.scenes_failed:
        raise HwangmodError(f"{len(errors)} of {shards} shards failed after {retries} retries: {errors[0]}")
    return summ
