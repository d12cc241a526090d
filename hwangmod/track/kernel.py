"""The compiled per-frame kernel of :class:`hwangmod.track.sort.Sort`: the same SORT frame as the numpy path
(predict, IoU, the one-candidate shortcut, Kalman update, births, output, reaping) in one C function over
the same packed state rows, called through ctypes.

Built on first use with the system C compiler (``$CC``, else Python's, else ``cc``; ``-O2
-ffp-contract=off``, so no fused multiply-add changes a rounding) into ``$HWANGMOD_CACHE`` (default
``~/.cache/hwangmod``), keyed by a hash of the source and the platform; nothing is installed. Where no compiler works the
tracker falls back to numpy (:func:`load` returns None and :func:`status` says why).

Loading a shared object runs its code, so the cache is trusted only when it is private: the folder is
created 0700, and a folder or kernel file not owned by this user, or writable by group or others, is never
loaded (the kernel is then built in a private temporary folder, and :func:`status` says why). The build is
atomic (a temporary name in the same folder, then ``os.replace``). A kernel file that fails to load or
lacks ``sort_step`` means the numpy path, which gives the same tracks; :func:`status` names the file.

The Hungarian step stays scipy's ``linear_sum_assignment`` (called between the kernel's two phases), so
ties are broken exactly as in the numpy path and the published code.

Units and layout as :mod:`hwangmod.track.sort`: boxes [x1, y1, x2, y2] px, one row of ``N_COLS`` doubles
and one of 6 int64 per track. Imports numpy and the standard library only (and the C compiler, once).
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
from pathlib import Path

import numpy as np

# ctl (int64) slots shared with the C code
N, ND, PHASE, K_LSA, FRAME, MIN_HITS, MAX_AGE, NEXT_ID, FLAGS, N_OUT = range(10)
HAS_SCORE, HAS_CLS, HAS_T = 1, 2, 4
OUT_COLS = 10  # x1 y1 x2 y2 id score class tx ty tz
NEED_LSA = 1

SOURCE = r"""
#include <math.h>
#include <stdint.h>
#include <string.h>

#define NC 27
/* column layout, as hwangmod/track/sort.py */
#define POS 0
#define VEL 4
#define PA 8
#define PB 12
#define PC 16
#define T 20
#define TV 23
#define SCORE 26
#define ID 0
#define HITS 1
#define STREAK 2
#define SINCE 3
#define CLS 4
#define HAS_T 5

static const double QA[4] = {1.0, 1.0, 1.0, 1.0};
static const double QC[4] = {0.01, 0.01, 0.0001, 0.0};
static const double RB[4] = {1.0, 1.0, 10.0, 10.0};

static void state_box(const double *s, double *b) {
    double w = sqrt(s[2] * s[3]);
    double hw = w * 0.5, hh = (s[2] / w) * 0.5;
    b[0] = s[0] - hw; b[1] = s[1] - hh; b[2] = s[0] + hw; b[3] = s[1] + hh;
}

static void copy_track(double *st, int64_t *iv, int to, int from) {
    if (to != from) {
        memcpy(st + (size_t)to * NC, st + (size_t)from * NC, NC * sizeof(double));
        memcpy(iv + (size_t)to * 6, iv + (size_t)from * 6, 6 * sizeof(int64_t));
    }
}

/* ctl: n nd phase k_lsa frame min_hits max_age next_id flags n_out; par: thr alpha beta tiny p0_pos p0_vel
   phase 0: predict, IoU, shortcut; returns 1 when the caller must run the Hungarian step on iou (nd x n)
   and call again with phase 1 and the assignment in asg (rows then cols); otherwise finishes the frame. */
int sort_step(double *st, int64_t *iv, const double *det, const double *score, const int64_t *cls,
              const double *tt, double *pred, double *iou, int64_t *asg, int64_t *work, double *out,
              int64_t *ctl, const double *par) {
    int n = (int)ctl[0], nd = (int)ctl[1];
    double thr = par[0];
    int64_t *mt = work;            /* matched track per detection, -1 none, -2 dropped by the gate */
    int64_t *order = work + nd;    /* unmatched detections, in the order they become tracks */
    int nm = 0, nu = 0;
    if (ctl[2] == 0) {
        int keep = 0;
        for (int i = 0; i < n; i++) {
            double *s = st + (size_t)i * NC;
            int64_t *v = iv + (size_t)i * 6;
            if (s[6] + s[2] <= 0.0) s[6] = 0.0;
            for (int q = 0; q < 4; q++) {
                double pa = s[PA + q], pb = s[PB + q], pc = s[PC + q];
                s[POS + q] = s[POS + q] + s[VEL + q];
                s[PA + q] = pa + 2.0 * pb + pc + QA[q];
                s[PB + q] = pb + pc;
                s[PC + q] = pc + QC[q];
            }
            for (int k = 0; k < 3; k++) s[T + k] = s[T + k] + s[TV + k];
            if (v[SINCE] > 0) v[STREAK] = 0;
            v[SINCE] += 1;
            double *b = pred + (size_t)keep * 4;
            state_box(s, b);
            if (isnan(b[0]) || isnan(b[1]) || isnan(b[2]) || isnan(b[3])) continue;
            copy_track(st, iv, keep, i);
            keep++;
        }
        n = keep;
        ctl[0] = n;
        for (int d = 0; d < nd; d++) {
            const double *a = det + (size_t)d * 4;
            double area_a = (a[2] - a[0]) * (a[3] - a[1]);
            for (int t = 0; t < n; t++) {
                const double *b = pred + (size_t)t * 4;
                double xx1 = a[0] > b[0] ? a[0] : b[0], yy1 = a[1] > b[1] ? a[1] : b[1];
                double xx2 = a[2] < b[2] ? a[2] : b[2], yy2 = a[3] < b[3] ? a[3] : b[3];
                double w = xx2 - xx1, h = yy2 - yy1;
                w = w > 0.0 ? w : 0.0; h = h > 0.0 ? h : 0.0;  /* np.maximum(0, x): NaN stays NaN */
                if (isnan(xx2 - xx1)) w = NAN;
                if (isnan(yy2 - yy1)) h = NAN;
                double inter = w * h;
                double uni = area_a + (b[2] - b[0]) * (b[3] - b[1]) - inter;
                double den = (uni > par[3] || isnan(uni)) ? uni : par[3];
                iou[(size_t)d * n + t] = inter / den;
            }
        }
        for (int d = 0; d < nd; d++) mt[d] = -1;
        if (n > 0 && nd > 0) {
            int rmax = 0, cmax = 0;
            for (int d = 0; d < nd; d++) {
                int c = 0;
                for (int t = 0; t < n; t++) c += iou[(size_t)d * n + t] > thr;
                if (c > rmax) rmax = c;
            }
            for (int t = 0; t < n; t++) {
                int c = 0;
                for (int d = 0; d < nd; d++) c += iou[(size_t)d * n + t] > thr;
                if (c > cmax) cmax = c;
            }
            if (!(rmax == 1 && cmax == 1)) return 1;
            for (int d = 0; d < nd; d++)
                for (int t = 0; t < n; t++)
                    if (iou[(size_t)d * n + t] > thr) mt[d] = t;
        }
        for (int d = 0; d < nd; d++) if (mt[d] < 0) order[nu++] = d;
    } else {
        int k = (int)ctl[3];
        for (int d = 0; d < nd; d++) mt[d] = -1;
        for (int j = 0; j < k; j++) {
            int64_t d = asg[j], t = asg[k + j];
            mt[d] = iou[(size_t)d * n + t] >= thr ? t : -2;
        }
        for (int d = 0; d < nd; d++) if (mt[d] == -1) order[nu++] = d;
        for (int j = 0; j < k; j++) if (mt[asg[j]] == -2) order[nu++] = asg[j];
    }
    int64_t flags = ctl[8];
    double alpha = par[1], beta = par[2];
    for (int d = 0; d < nd; d++) {
        if (mt[d] < 0) continue;
        nm++;
        double *s = st + (size_t)mt[d] * NC;
        int64_t *v = iv + (size_t)mt[d] * 6;
        const double *bx = det + (size_t)d * 4;
        double w = bx[2] - bx[0], h = bx[3] - bx[1];
        double z[4] = {bx[0] + w / 2.0, bx[1] + h / 2.0, w * h, w / h};
        for (int q = 0; q < 4; q++) {
            double a = s[PA + q], b = s[PB + q], c = s[PC + q];
            double S = a + RB[q];
            double k0 = a / S, k1 = b / S;
            double y = z[q] - s[POS + q];
            s[POS + q] = s[POS + q] + k0 * y;
            s[VEL + q] = s[VEL + q] + k1 * y;
            double m = 1.0 - k0, bk = b - k1 * a, kr = k0 * RB[q];
            double nc = (c - k1 * b) - k1 * bk + k1 * RB[q] * k1;
            s[PA + q] = m * a * m + kr * k0;
            s[PB + q] = m * bk + kr * k1;
            s[PC + q] = nc;
        }
        v[HITS] += 1; v[STREAK] += 1; v[SINCE] = 0;
        if (flags & 2) v[CLS] = cls[d];
        if (flags & 1) s[SCORE] = score[d];
        if (flags & 4) {
            const double *nt = tt + (size_t)d * 3;
            for (int j = 0; j < 3; j++) {
                double r = nt[j] - s[T + j];
                if (v[HAS_T] == 0) { s[T + j] = nt[j]; s[TV + j] = 0.0; }
                else { s[T + j] = s[T + j] + alpha * r; s[TV + j] = s[TV + j] + beta * r; }
            }
            v[HAS_T] = 1;
        }
    }
    (void)nm;
    for (int j = 0; j < nu; j++) {
        int d = (int)order[j];
        double *s = st + (size_t)n * NC;
        int64_t *v = iv + (size_t)n * 6;
        const double *bx = det + (size_t)d * 4;
        memset(s, 0, NC * sizeof(double));
        memset(v, 0, 6 * sizeof(int64_t));
        double w = bx[2] - bx[0], h = bx[3] - bx[1];
        s[0] = bx[0] + w / 2.0; s[1] = bx[1] + h / 2.0; s[2] = w * h; s[3] = w / h;
        for (int q = 0; q < 4; q++) s[PA + q] = par[4];
        for (int q = 0; q < 3; q++) s[PC + q] = par[5];
        s[SCORE] = (flags & 1) ? score[d] : 1.0;
        v[ID] = ctl[7]++;
        if (flags & 2) v[CLS] = cls[d];
        if (flags & 4) { for (int k = 0; k < 3; k++) s[T + k] = tt[(size_t)d * 3 + k]; v[HAS_T] = 1; }
        n++;
    }
    int64_t frame = ctl[4], min_hits = ctl[5], max_age = ctl[6];
    int no = 0;
    for (int i = n - 1; i >= 0; i--) {
        double *s = st + (size_t)i * NC;
        int64_t *v = iv + (size_t)i * 6;
        if (v[SINCE] < 1 && (v[STREAK] >= min_hits || frame <= min_hits)) {
            double *o = out + (size_t)no * 10;
            state_box(s, o);
            o[4] = (double)v[ID]; o[5] = s[SCORE]; o[6] = (double)v[CLS];
            for (int k = 0; k < 3; k++) o[7 + k] = v[HAS_T] ? s[T + k] : NAN;
            no++;
        }
    }
    int keep = 0;
    for (int i = 0; i < n; i++) {
        if (iv[(size_t)i * 6 + SINCE] > max_age) continue;
        copy_track(st, iv, keep, i);
        keep++;
    }
    ctl[0] = keep;
    ctl[9] = no;
    return 0;
}
"""

_CACHE: dict = {}


def _compiler() -> str:
    return os.environ.get("CC") or (sysconfig.get_config_var("CC") or "cc").split()[0]


def cache_dir() -> Path:
    """``$HWANGMOD_CACHE``, else ``~/.cache/hwangmod`` (RuntimeError where there is no home folder)."""
    return Path(os.environ.get("HWANGMOD_CACHE") or Path.home() / ".cache" / "hwangmod")


def kernel_name() -> str:
    """The kernel's file name: a hash of the source and the platform, so an edit or another machine rebuilds."""
    digest = hashlib.sha256(f"{SOURCE}{platform.machine()}{platform.system()}".encode()).hexdigest()[:16]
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
    """Compile :data:`SOURCE` to ``path``, atomically: to a fresh temporary name in the same folder, made
    private (0700, whatever the umask), then ``os.replace``; a failed compile leaves nothing behind."""
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "sort_kernel.c"
        src.write_text(SOURCE)
        fd, out = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
        try:
            subprocess.run([_compiler(), "-O2", "-shared", "-fPIC", "-ffp-contract=off", "-o", out, str(src), "-lm"],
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
            st, iv = np.zeros((cap, self.n_cols)), np.zeros((cap, 6), np.int64)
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
