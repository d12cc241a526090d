"""Shared helpers for bench/*.py: machine description, table printing, JSON results, run statistics."""

from __future__ import annotations

import json
import os
import platform
import resource
import statistics
import tempfile
import time
from pathlib import Path


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class Timer:
    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.s = time.perf_counter() - self.t0


def spread(values) -> dict:
    """{"runs", "min", "median", "max"} of a list of measurements (one per run)."""
    v = [float(x) for x in values]
    return {"runs": len(v), "min": min(v), "median": statistics.median(v), "max": max(v)}


def report(name: str, rows: list[dict], meta: dict | None = None) -> None:
    """Print rows as a table and write bench/results/<name>.json (with ``meta``: settings, raw runs)."""
    keys = list(rows[0])
    width = {k: max(len(k), *(len(_fmt(r.get(k, ""))) for r in rows)) for k in keys}
    print(f"# {name} — {machine()}")
    print("  ".join(k.ljust(width[k]) for k in keys))
    for r in rows:
        print("  ".join(_fmt(r.get(k, "")).ljust(width[k]) for k in keys))
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    doc = {"machine": machine(), "rows": rows}
    if meta:
        doc["meta"] = meta
    (out / f"{name}.json").write_text(json.dumps(doc, indent=1))


def _fmt(v) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def run_measured(cmd, cwd=None, env=None) -> dict:
    """Run ``cmd`` to completion, measured from outside: {"rc", "stdout", "stderr", "wall_s", "cpu_s" (user +
    system seconds of the process and the children it waited for, from wait4: robust to a shared machine's
    load), "peak_rss_mb" (its largest resident set, MiB)}."""
    import subprocess

    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t = time.perf_counter()
        p = subprocess.Popen([str(c) for c in cmd], cwd=cwd, env=env, stdout=out, stderr=err, text=True)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return {"rc": p.returncode, "stdout": out.read(), "stderr": err.read(), "wall_s": wall,
                "cpu_s": ru.ru_utime + ru.ru_stime, "peak_rss_mb": ru.ru_maxrss / 1024.0}
