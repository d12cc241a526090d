"""What a render run records beside the scenes, and what makes a scene count as done.

* ``made_with`` — every scene's ``scene_spec.json`` carries what its bytes depend on: the job seed, a
  digest of the scene preset, the sampling inputs (views, image size, K, sequence), the render, effects,
  depth-noise and annotation settings, a digest of the models' models_info, and the library versions
  (:func:`library_versions`). A folder counts as a complete scene of a job only when its ``made_with``
  equals the job's; otherwise :func:`check_complete` names the first key that differs and both values
  (exit 2, nothing deleted; ``render --force`` renders those scenes again).
* claims — a process renders scene k only while it holds ``<out>/.hwangmod/<split>/claims/<k>.json``
  (created with O_EXCL: host, pid, time; its mtime is refreshed at each stage). A claim of a dead process
  on this host, or one not refreshed for :data:`CLAIM_STALE_S` on another host, is taken over. So
  processes that share an output folder share the work instead of doing it twice.
* interrupts — :func:`exit_on_signal`: SIGINT / SIGTERM end the run within a moment even inside a Cycles
  render (which holds no Python frame that could raise): one line on stderr, exit code 128 + the signal
  (130 for Ctrl-C, 143 for SIGTERM). A scene being written is abandoned in its temporary folder, which the
  next run removes, so a rerun resumes to the same bytes.

* complete scenes — job scene k is the folder ``<split>/<k:06d>``; it is written as
  ``<split>/.tmp-<k:06d>-<pid>/`` and renamed into place, so it is complete exactly when that folder exists
  (:func:`complete_scenes`); a run removes stale temporary folders of its own scenes (:func:`clean_stale_tmp`).
* progress markers — while a run is inside a scene, ``running/<host>-<pid>.json`` says which scene and
  stage (``sample``, ``build``, ``render`` with its view, ``write``, then ``done``) it is in, rewritten
  atomically before each stage (:class:`ProgressMarker`). A killed run leaves it behind as the record of
  where it died (the next run on that host removes markers of dead processes); a normal end removes it.
* done / failed records — ``done/<k>.json`` (timings, host, pid, shard: ``hwangmod jobs status``) and
  ``failed/<k>.txt`` (the error line of a scene that raised).
* the job record — ``job.json``: what rebuilding the split's shared files needs (image size, K,
  depth scale, the models folders, the classes, min_visib_fract), so ``hwangmod merge`` can finalise a
  shard folder that was never finalised (:func:`write_job_record`, :func:`read_job_record`).

Progress markers, done/failed records, claims and the job record all live in
``<out>/.hwangmod/<split>/``, never inside scene folders, so they cannot break determinism.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import socket
import sys
import threading
import time
import traceback
from importlib import metadata
from pathlib import Path

from hwangmod.bop import layout
from hwangmod.bop.provenance import MADE_WITH, scene_made_with, versions_differ  # noqa: F401 (the farm's API)
from hwangmod.core.atomic import write_text_atomic
from hwangmod.core.errors import HwangmodError
from hwangmod.sensor import effects

STATE_DIR = ".hwangmod"
CLAIMS_DIR = "claims"
RUNNING_DIR = "running"
TMP_PREFIX = ".tmp-"
JOB_RECORD = "job.json"
CLAIM_STALE_S = 3600.0  # a claim from another host not refreshed for this long is taken over
# the distributions whose version can change a dataset's bytes (bpy carries Cycles and OIDN)
BYTE_PACKAGES = ("numpy", "scipy", "trimesh", "opencv-contrib-python-headless", "pymeshlab", "fast-simplification",
                 "imageio", "OpenEXR", "bpy")


def state_dir(root, split: str) -> Path:
    return Path(root) / STATE_DIR / split


# ------------------------------------------------------------------ complete scenes, temporary folders
def complete_scenes(spec) -> set[int]:
    """The job scenes (0 .. scenes-1) whose folder exists in the job's output split."""
    split_dir = spec.out / spec.job["split"]
    if not split_dir.is_dir():
        return set()
    names = {d.name for d in split_dir.iterdir() if layout.SCENE_DIR_RE.match(d.name)}
    return {k for k in range(spec.job["scenes"]) if layout.scene_name(k) in names}


def tmp_scene_dir(split_dir: Path, k: int, suffix: str = "") -> Path:
    """The temporary folder this process writes scene k into (``suffix``: a second one, e.g. "-old")."""
    return split_dir / f"{TMP_PREFIX}{layout.scene_name(k)}-{os.getpid()}{suffix}"


def scenes_in_progress(split_dir: Path) -> list[int]:
    """The scenes that have a temporary folder (in progress, or left by a killed run), ascending."""
    names = {d.name[len(TMP_PREFIX):len(TMP_PREFIX) + 6] for d in split_dir.iterdir()
             if d.name.startswith(TMP_PREFIX)} if split_dir.is_dir() else set()
    return sorted(int(x) for x in names if x.isdigit())


def clean_stale_tmp(split_dir: Path, scenes=None) -> int:
    """Remove temporary scene folders left by killed runs (only those of ``scenes`` when given)."""
    own = None if scenes is None else {layout.scene_name(k) for k in scenes}
    n = 0
    if split_dir.is_dir():
        for d in split_dir.iterdir():
            if d.name.startswith(TMP_PREFIX) and d.is_dir():
                if own is None or d.name[len(TMP_PREFIX):len(TMP_PREFIX) + 6] in own:
                    shutil.rmtree(d, ignore_errors=True)
                    n += 1
    return n


# ------------------------------------------------------------------ progress markers
def marker_path(root, split: str, pid: int | None = None, host: str | None = None) -> Path:
    """The progress marker of process ``pid`` (default: this one) on ``host`` (default: this machine)."""
    host = socket.gethostname() if host is None else host
    return state_dir(root, split) / RUNNING_DIR / f"{host}-{os.getpid() if pid is None else pid}.json"


def read_marker(path) -> dict | None:
    """{"scene", "stage", "view", "host", "pid", "time"} of a progress marker, None if absent or unreadable."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


class ProgressMarker:
    """Writes this process's progress marker (see the module docstring); ``close()`` removes it. Each
    ``set`` also refreshes this process's claim on the scene."""

    def __init__(self, root, split: str):
        self.path, self.root, self.split = marker_path(root, split), root, split
        self.path.parent.mkdir(parents=True, exist_ok=True)

    def set(self, scene: int, stage: str, view: int | None = None) -> None:
        refresh_claim(self.root, self.split, scene)
        rec = {"scene": scene, "stage": stage, "view": view, "host": socket.gethostname(), "pid": os.getpid(),
               "time": time.time()}
        write_text_atomic(self.path, json.dumps(rec))

    def close(self) -> None:
        self.path.unlink(missing_ok=True)


def clean_stale_markers(root, split: str) -> int:
    """Remove progress markers that processes of this host, now dead, left behind."""
    d = state_dir(root, split) / RUNNING_DIR
    host, n = socket.gethostname(), 0
    for p in d.glob("*.json") if d.is_dir() else []:
        rec = read_marker(p)
        if rec is None or rec.get("host") != host or rec.get("pid") == os.getpid():
            continue
        try:
            os.kill(int(rec["pid"]), 0)
        except ProcessLookupError:
            p.unlink(missing_ok=True)
            n += 1
        except (OSError, ValueError, TypeError):
            continue  # alive under another user, or not a pid: leave it
    return n


# ------------------------------------------------------------------ done / failed records
def record_done(root, split: str, k: int, t0: float, views: int, shard) -> None:
    """Scene k is complete: its timings (``t0``: its start, epoch s), host, pid and shard; no failure left."""
    d = state_dir(root, split)
    (d / "done").mkdir(parents=True, exist_ok=True)
    rec = {"scene": k, "images": views, "started": t0, "finished": time.time(), "host": socket.gethostname(),
           "pid": os.getpid(), "shard": list(shard) if shard else None}
    write_text_atomic(d / "done" / f"{k:06d}.json", json.dumps(rec))
    (d / "failed" / f"{k:06d}.txt").unlink(missing_ok=True)


def record_failure(root, split: str, k: int, exc: BaseException) -> str:
    """Scene k raised ``exc``: its one-line error (type, message, file:line) recorded and printed."""
    d = state_dir(root, split) / "failed"
    d.mkdir(parents=True, exist_ok=True)
    frame = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
    where = f" ({Path(frame.filename).name}:{frame.lineno})" if frame else ""
    line = f"{type(exc).__name__}: {exc}{where}".replace("\n", " ")
    write_text_atomic(d / f"{k:06d}.txt", line + "\n")
    print(f"hwangmod: scene {k} failed: {line}", file=sys.stderr)
    return line


def done_records(root, split: str) -> list[dict]:
    """Every readable done record of the split (any scene), in scene order."""
    d = state_dir(root, split) / "done"
    out = []
    for p in sorted(d.glob("*.json")) if d.is_dir() else []:
        try:
            out.append(json.loads(p.read_text()))
        except (OSError, ValueError):
            continue
    return out


def failures(root, split: str) -> dict[int, str]:
    """{scene: error line} of every recorded failure of the split."""
    d = state_dir(root, split) / "failed"
    return {int(p.stem): p.read_text().strip() for p in sorted(d.glob("*.txt"))} if d.is_dir() else {}


# ------------------------------------------------------------------ the job record
def finalize_inputs(spec) -> dict:
    """The keyword arguments of :func:`hwangmod.bop.writer.finalize_split` for a job, beside root and split:
    image size, K, depth scale, the models folders, the class map and min_visib_fract."""
    r = spec.render
    return {"obj_ids": spec.classes(), "width": r["width"], "height": r["height"], "K": spec.K(),
            "depth_scale": r["depth_scale"],
            "models_dirs": dict(zip(layout.MODEL_KINDS, (spec.job["models"], spec.job["models_eval"]))),
            "min_visib_fract": spec.annotate["min_visib_fract"]}


def write_job_record(spec) -> None:
    """``job.json`` of the job's split (JSON of :func:`finalize_inputs`, plus the job file's path)."""
    f = finalize_inputs(spec)
    rec = {**f, "obj_ids": f["obj_ids"].to_json(), "K": [[float(x) for x in row] for row in f["K"]],
           "job": str(spec.path)}
    p = state_dir(spec.out, spec.job["split"]) / JOB_RECORD
    p.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(p, json.dumps(rec, sort_keys=True))


def read_job_record(root, split: str) -> dict | None:
    """The job record of a split as :func:`finalize_inputs` gives it (a ClassMap, a K array) plus
    ``job``; None when absent or unreadable."""
    import numpy as np

    from hwangmod.core.classes import parse_classes

    try:
        rec = json.loads((state_dir(root, split) / JOB_RECORD).read_text())
        return {**rec, "obj_ids": parse_classes(rec["obj_ids"]), "K": np.asarray(rec["K"], float)}
    except (OSError, ValueError, KeyError, TypeError):
        return None


# ------------------------------------------------------------------ made_with: what a scene's bytes depend on
def library_versions() -> dict:
    """{package: version} of hwangmod, Python and :data:`BYTE_PACKAGES` (absent packages left out)."""
    out = {"python": ".".join(map(str, sys.version_info[:3]))}
    for name in ("hwangmod", *BYTE_PACKAGES):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def made_with(spec) -> dict:
    """The ``made_with`` record of a job (a :class:`hwangmod.farm.job.JobSpec`): plain JSON values."""
    s = spec.sampling()
    info = Path(spec.job["models"]) / layout.MODELS_INFO
    render = {k: v for k, v in spec.render.items() if k not in ("threads", "quality_from")}
    return {
        "seed": int(spec.job["seed"]),
        "preset": {"file": Path(spec.job["scene"]).name, "digest": _digest(spec.preset)},
        "sampling": {"views": s.views, "width": s.width, "height": s.height,
                     "K": [[float(x) for x in row] for row in s.K], "sequence": s.sequence},
        "render": json.loads(json.dumps(render, default=str)),
        "effects": json.loads(json.dumps(spec.effects, default=str)) if effects.enabled(spec.effects) else None,
        "depth_noise": dict(spec.depth_noise),
        "annotate": dict(spec.annotate),
        "models": _digest(info.read_text()) if info.exists() else None,
        "versions": library_versions(),
    }


def _first_difference(a, b, path=""):
    """(dotted key, value in a, value in b) of the first difference, or None."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            d = _first_difference(a.get(k), b.get(k), f"{path}.{k}" if path else k)
            if d:
                return d
        return None
    return None if a == b else (path, a, b)


def check_complete(spec, scenes, force: bool = False) -> list[int]:
    """The scenes among ``scenes`` (complete folders) that were made with another job: [] when all match.
    Without ``force`` the first mismatch raises one line naming the scene, the key and both values."""
    want = made_with(spec)
    split_dir = spec.out / spec.job["split"]
    stale = []
    for k in sorted(scenes):
        got = scene_made_with(layout.SceneLayout(split_dir / layout.scene_name(k), spec.job["split"]))
        d = ("made_with", "absent (not rendered by this hwangmod)", "this job's") if got is None else \
            _first_difference(got, want)
        if d is None:
            continue
        if not force:
            key, there, here = d
            raise HwangmodError(f"scene {layout.scene_name(k)} was made with another job ({key}: {there!r} there, "
                                f"{here!r} in this job); nothing was changed: render into another --out, or "
                                "--force to render the mismatched scenes again", split_dir / layout.scene_name(k))
        stale.append(k)
    return stale


# ------------------------------------------------------------------ claims: processes sharing a folder
def _claim_path(root, split: str, k: int) -> Path:
    return state_dir(root, split) / CLAIMS_DIR / f"{k:06d}.json"


def _claim_record() -> str:
    return json.dumps({"host": socket.gethostname(), "pid": os.getpid(), "time": time.time()})


def _claim_is_stale(path: Path) -> bool:
    try:
        rec = json.loads(path.read_text())
        age = time.time() - path.stat().st_mtime
    except (OSError, ValueError):
        return True  # half-written or gone: take it
    if rec.get("host") != socket.gethostname():
        return age > CLAIM_STALE_S
    try:
        os.kill(int(rec["pid"]), 0)
    except ProcessLookupError:
        return True
    except (OSError, ValueError, TypeError, KeyError):
        return False
    return False


def _owns(path: Path) -> bool:
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return rec.get("host") == socket.gethostname() and rec.get("pid") == os.getpid()


def claim_scene(root, split: str, k: int) -> bool:
    """Take scene k for this process: True when it is ours (new, already ours, or a stale claim taken over)."""
    p = _claim_path(root, split, k)
    p.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(p, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        if _owns(p):
            return True
        if not _claim_is_stale(p):
            return False
        write_text_atomic(p, _claim_record())
        time.sleep(0.05)  # another process taking over the same stale claim writes last: let it show
        return _owns(p)
    with os.fdopen(fd, "w") as f:
        f.write(_claim_record())
    return True


def refresh_claim(root, split: str, k: int) -> None:
    """Mark the claim on scene k as alive (its mtime)."""
    try:
        os.utime(_claim_path(root, split, k))
    except OSError:
        pass


def release_claim(root, split: str, k: int) -> None:
    p = _claim_path(root, split, k)
    if _owns(p):
        p.unlink(missing_ok=True)


# ------------------------------------------------------------------ interrupts
class exit_on_signal:
    """Context manager: SIGINT / SIGTERM print ``message()`` and end the process with 128 + signal.

    Python runs signal handlers only between bytecodes of the main thread, and a Cycles render keeps the
    main thread inside C for minutes. So the handlers only note the signal, and ``signal.set_wakeup_fd``
    wakes a watcher thread (Cycles releases the GIL while it renders), which exits. Outside the main thread
    (where signals cannot be handled) it does nothing."""

    def __init__(self, message):
        self.message = message
        self._active = False

    def __enter__(self):
        if threading.current_thread() is not threading.main_thread():
            return self
        self._r, self._w = os.pipe()
        os.set_blocking(self._w, False)
        self._old = {s: signal.signal(s, lambda *_: None) for s in (signal.SIGINT, signal.SIGTERM)}
        self._old_fd = signal.set_wakeup_fd(self._w)
        self._active = True
        threading.Thread(target=self._watch, daemon=True, name="hwangmod-signal").start()
        return self

    def _watch(self):
        while True:
            try:
                b = os.read(self._r, 1)
            except OSError:
                b = b""
            if not b or not self._active:
                os.close(self._r)
                return
            if b[0] in (signal.SIGINT, signal.SIGTERM):
                break
            if self._old_fd >= 0:  # another signal (asyncio's SIGCHLD, say): hand it to the previous fd
                try:
                    os.write(self._old_fd, b)
                except OSError:
                    pass
        sig = b[0]
        try:
            sys.stdout.flush()
            sys.stderr.write(f"\nhwangmod: {signal.Signals(sig).name}: {self.message()}\n")
            sys.stderr.flush()
        finally:
            os._exit(128 + sig)

    def __exit__(self, *exc):
        if not self._active:
            return False
        self._active = False
        signal.set_wakeup_fd(self._old_fd)
        for s, h in self._old.items():
            signal.signal(s, h)
        os.close(self._w)  # the watcher's read returns b"", it closes its end and ends
        return False
