"""The compiled per-frame kernel of :class:`hwangmod.track.sort.Sort`: the same SORT frame as the numpy path
(predict, IoU, the one-candidate shortcut, Kalman update, births, output, reaping) in one C function,
``sort_step`` in ``sort_kernel.c`` (package data beside this module), over the same packed state rows,
called through ctypes. The C source restates no layout: :func:`defines` passes the columns and filter
constants of :mod:`hwangmod.track.state` and this module's ctl slots as ``-D`` flags.

Built on first use with the system C compiler (``$CC``, else Python's, else ``cc``; ``-O2
-ffp-contract=off``, so no fused multiply-add changes a rounding) into ``$HWANGMOD_CACHE`` (default
``~/.cache/hwangmod``), keyed by a hash of the C source, the options and ``-D`` flags and the platform
(:func:`kernel_name`); nothing is installed. Where no compiler works the
tracker falls back to numpy (:func:`load` returns None and :func:`status` says why).

Loading a shared object runs its code, so the cache is trusted only when it is private: the folder is
created 0700, and a folder or kernel file not owned by this user, or writable by group or others, is never
loaded (the kernel is then built in a private temporary folder, and :func:`status` says why). The build is
atomic (a temporary name in the same folder, then ``os.replace``). A kernel file that fails to load or
lacks ``sort_step`` means the numpy path, which gives the same tracks; :func:`status` names the file.

The Hungarian step stays scipy's ``linear_sum_assignment`` (called between the kernel's two phases), so
ties are broken exactly as in the numpy path and the published code.

Units and layout as :mod:`hwangmod.track.state`: boxes [x1, y1, x2, y2] px, one row of ``N_COLS`` doubles
and one of ``N_INT`` int64 per track. Imports numpy and the standard library only (and the C compiler, once).
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import os
import platform
import shutil
import stat
import subprocess
import sysconfig
import tempfile
from importlib import resources
from pathlib import Path

import numpy as np

from hwangmod.track import state

# ctl (int64) slots, flags and output width, passed to the C code by defines()
N, ND, PHASE, K_LSA, FRAME, MIN_HITS, MAX_AGE, NEXT_ID, FLAGS, N_OUT = range(10)
HAS_SCORE, HAS_CLS, HAS_T = 1, 2, 4
OUT_COLS = 10  # x1 y1 x2 y2 id score class tx ty tz
NEED_LSA = 1

OPTIONS = ("-O2", "-shared", "-fPIC", "-ffp-contract=off")


def source() -> str:
    """The C source, ``sort_kernel.c`` (package data beside this module)."""
    return resources.files(__package__).joinpath("sort_kernel.c").read_text(encoding="utf-8")


def defines() -> list[str]:
    """The ``-D`` flags that give the C source its layout: the state rows' columns and the filter constants
    from :mod:`hwangmod.track.state`, this module's ctl slots, flags and output width. Floats are written
    as C99 hexadecimal literals, which the compiler reads exactly (a decimal literal may be rounded either
    way), so the C constants are the numpy path's bit for bit."""
    cols = {"NC": state.N_COLS, "NI": state.N_INT, "SCORE": state.SCORE, "ID": state.ID, "HITS": state.HITS,
            "STREAK": state.STREAK, "SINCE": state.SINCE, "CLS": state.CLS, "HAS_T": state.HAS_T}
    cols.update({name: getattr(state, name).start for name in ("POS", "VEL", "PA", "PB", "PC", "T", "TV")})
    ctl = {"CTL_N": N, "CTL_ND": ND, "CTL_PHASE": PHASE, "CTL_K_LSA": K_LSA, "CTL_FRAME": FRAME,
           "CTL_MIN_HITS": MIN_HITS, "CTL_MAX_AGE": MAX_AGE, "CTL_NEXT_ID": NEXT_ID, "CTL_FLAGS": FLAGS,
           "CTL_N_OUT": N_OUT}
    ints = {**cols, **ctl, "FLAG_SCORE": HAS_SCORE, "FLAG_CLS": HAS_CLS, "FLAG_T": HAS_T, "OUT_COLS": OUT_COLS,
            "NEED_LSA": NEED_LSA}
    floats = {name: getattr(state, name) for name in ("Q_POS", "Q_VEL", "Q_SVEL", "R_POS", "R_SHAPE")}
    return [f"-D{k}={int(v)}" for k, v in ints.items()] + [f"-D{k}={float(v).hex()}" for k, v in floats.items()]


_CACHE: dict = {}


def _compiler() -> str:
    return os.environ.get("CC") or (sysconfig.get_config_var("CC") or "cc").split()[0]


def cache_dir() -> Path:
    """``$HWANGMOD_CACHE``, else ``~/.cache/hwangmod`` (RuntimeError where there is no home folder)."""
    return Path(os.environ.get("HWANGMOD_CACHE") or Path.home() / ".cache" / "hwangmod")


def kernel_name() -> str:
    """The kernel's file name: a hash of the C source, the compiler options and ``-D`` flags and the
    platform, so an edit of the source or of the layout, or another machine, rebuilds."""
    key = "\0".join([source(), *OPTIONS, *defines(), platform.machine(), platform.system()])
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    return f"sort_kernel-{digest}{sysconfig.get_config_var('SHLIB_SUFFIX') or '.so'}"


def untrusted(path: Path, kind: str) -> str | None:
    """Why ``path`` (the cache folder, ``kind="folder"``, or a kernel file) must not be loaded from, or None
    where it is private: a folder / regular file (links followed) owned by this user and writable by no
    one else. Ownership and mode are POSIX notions: elsewhere only the kind is checked."""
    st = os.stat(path)
    if not (stat.S_ISDIR if kind == "folder" else stat.S_ISREG)(st.st_mode):
        return f"{kind} {path} is not a {'folder' if kind == 'folder' else 'regular file'}"
    if os.name != "posix":
        return None
    if st.st_uid != os.getuid():
        return f"{kind} {path} is owned by uid {st.st_uid}, not by this user (uid {os.getuid()})"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"{kind} {path} is writable by group/others (mode {stat.S_IMODE(st.st_mode):04o})"
    return None


def _build(path: Path) -> None:
    """Compile :func:`source` with :data:`OPTIONS` and :func:`defines` to ``path``, atomically: to a fresh temporary name in the same folder, made
    private (0700, whatever the umask), then ``os.replace``; a failed compile leaves nothing behind."""
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "sort_kernel.c"
        src.write_text(source(), encoding="utf-8")
        fd, out = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
        try:
            subprocess.run([_compiler(), *OPTIONS, *defines(), "-o", out, str(src), "-lm"],
                           check=True, capture_output=True, timeout=120)
            os.chmod(out, 0o700)
            os.replace(out, path)
        finally:
            if os.path.lexists(out):
                os.unlink(out)


def _cached() -> tuple[Path | None, str | None]:
    """(the kernel in the private cache folder, built there if absent; None) or (None, why the cache is
    refused). The folder is created 0700; a folder or kernel file that is not private is never loaded."""
    try:
        cache = cache_dir()
        try:
            cache.mkdir(mode=0o700, parents=True)
            os.chmod(cache, 0o700)  # the umask only removes bits, but say it outright
        except FileExistsError:
            pass
        why = untrusted(cache, "folder")
        if why:
            return None, why
        path = cache / kernel_name()
        if os.path.lexists(path):
            why = untrusted(path, "kernel file")
            return (None, why) if why else (path, None)
    except (OSError, RuntimeError) as err:  # no home folder, a read-only parent, a dangling link ...
        return None, f"cache folder unusable: {err}"
    _build(path)  # outside the try: a failed compile is the numpy fallback, not a second build elsewhere
    return path, None


def _open(path: Path):
    fn = ctypes.CDLL(str(path)).sort_step  # the function keeps its library alive
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_void_p] * 13
    return fn


def load():
    """The compiled ``sort_step`` (a ctypes function), or None where it cannot be built or loaded (see
    :func:`status`). Only a private cache is trusted; where it is refused the kernel is built in a private
    temporary folder (``tempfile.mkdtemp``, 0700, removed at exit). Never raises for a bad kernel file."""
    if "fn" in _CACHE:
        return _CACHE["fn"]
    fn = path = why = None
    stage = "no compiled kernel"
    try:
        path, why = _cached()
        if path is None:
            tmp = tempfile.mkdtemp(prefix="hwangmod-kernel-")
            # removed at exit, not now: glibc's dlopen matches loaded libraries by inode, so a deleted
            # kernel's reused inode could hand this kernel to a later dlopen of another file
            atexit.register(shutil.rmtree, tmp, True)
            path = Path(tmp) / kernel_name()
            _build(path)
        stage = f"kernel {path} failed to load"
        fn = _open(path)
        _CACHE["status"] = f"compiled kernel {path}" + (f" (private temporary folder; cache refused: {why})" if why else "")
    except (OSError, AttributeError, RuntimeError, subprocess.SubprocessError, ValueError) as err:
        detail = (getattr(err, "stderr", b"") or b"").decode(errors="replace")[:200]
        refused = f"; cache refused: {why}" if why else ""
        _CACHE["status"] = f"numpy ({stage}: {err} {detail}".strip() + f"{refused})"
    _CACHE["fn"] = fn
    return fn


def status() -> str:
    """Which path ``kernel="auto"`` uses, and why."""
    load()
    return _CACHE["status"]


class KernelRunner:
    """Buffers (grown on demand, their addresses cached) and the two-phase call of ``sort_step`` for one
    tracker. ``st``/``iv`` are the tracker's packed state; after :meth:`step` the live tracks are the
    first ``n`` rows."""

    def __init__(self, fn, n_cols: int, par):
        self.fn, self.n_cols = fn, n_cols
        self.ctl = np.zeros(10, np.int64)
        self.par = np.asarray(par, float)
        self.cap = self.cap_d = self.cap_iou = 0
        self.n = 0
        self._grow(64, 64, 64 * 64)

    def _grow(self, cap, cap_d, cap_iou):
        if cap > self.cap:
            st, iv = np.zeros((cap, self.n_cols)), np.zeros((cap, state.N_INT), np.int64)
            if self.cap:
                st[:self.n], iv[:self.n] = self.st[:self.n], self.iv[:self.n]
            self.st, self.iv = st, iv
            self.pred, self.out = np.zeros((cap, 4)), np.zeros((cap, OUT_COLS))
            self.cap = cap
        if cap_d > self.cap_d:
            self.det, self.score = np.zeros((cap_d, 4)), np.zeros(cap_d)
            self.cls, self.t = np.zeros(cap_d, np.int64), np.zeros((cap_d, 3))
            self.work, self.asg = np.zeros(2 * cap_d, np.int64), np.zeros(2 * cap_d, np.int64)
            self.cap_d = cap_d
        if cap_iou > self.cap_iou:
            self.iou = np.zeros(cap_iou)
            self.cap_iou = cap_iou
        self.ptrs = [a.ctypes.data for a in (self.st, self.iv, self.det, self.score, self.cls, self.t, self.pred,
                                              self.iou, self.asg, self.work, self.out, self.ctl, self.par)]

    def step(self, boxes, scores, classes, t, frame: int, min_hits: int, max_age: int, next_id: int, lsa):
        """One frame -> (rows (M, OUT_COLS) [x1 y1 x2 y2 id score class tx ty tz], next id)."""
        n, nd = self.n, len(boxes)
        if n + nd > self.cap or nd > self.cap_d or n * nd > self.cap_iou:
            self._grow(max(self.cap, 2 * (n + nd)), max(self.cap_d, 2 * nd), max(self.cap_iou, 4 * n * nd))
        ctl = self.ctl
        self.det[:nd] = boxes
        flags = 0
        if scores is not None:
            self.score[:nd] = scores
            flags |= HAS_SCORE
        if classes is not None:
            self.cls[:nd] = classes
            flags |= HAS_CLS
        if t is not None:
            self.t[:nd] = t
            flags |= HAS_T
        ctl[:FLAGS + 1] = (n, nd, 0, 0, frame, min_hits, max_age, next_id, flags)
        p = self.ptrs
        if self.fn(*p) == NEED_LSA:
            nt = int(ctl[N])
            r, c = lsa(-self.iou[:nd * nt].reshape(nd, nt))
            k = len(r)
            self.asg[:k], self.asg[k:2 * k] = r, c
            ctl[PHASE], ctl[K_LSA] = 1, k
            self.fn(*p)
        self.n = int(ctl[N])
        return self.out[:ctl[N_OUT]].copy(), int(ctl[NEXT_ID])
