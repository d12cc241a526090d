"""BOP19 results CSV: ``scene_id,im_id,obj_id,score,R,t,time`` (R 9 and t 3 space-separated floats, mm).

File names: ``METHOD_DATASET-SPLIT[-SPLITTYPE][_OPTIONALID].csv``; a malformed line is one FormatError
naming the file and line number. As the toolkit: an optional header on line 1, CRLF accepted, no empty
lines, ``time`` identical for all rows of an image (−1 when unknown).
"""

from __future__ import annotations

import re as _re
from pathlib import Path

import numpy as np

from hwangmod.core.errors import FormatError

HEADER = "scene_id,im_id,obj_id,score,R,t,time"
_NAME_RE = _re.compile(r"^(?P<method>[^_]+)_(?P<dataset>[^_\-]+)-(?P<split>[^_\-]+)(?:-(?P<split_type>[^_\-]+))?(?:_(?P<id>.+))?$")


def parse_result_filename(path) -> dict:
    """-> {method, dataset, split, split_type, id}; FormatError when the name breaks the convention."""
    stem = Path(path).name
    if stem.endswith(".csv"):
        stem = stem[:-4]
    m = _NAME_RE.match(stem)
    if not m:
        raise FormatError("result file name must be METHOD_DATASET-SPLIT[-TYPE][_ID].csv "
                          "(method without '_', dataset without '_' or '-')", path)
    return m.groupdict()


def result_filename(method: str, dataset: str, split: str) -> str:
    if "_" in method or "_" in dataset or "-" in dataset:
        raise FormatError(f"method {method!r} must not contain '_', dataset {dataset!r} neither '_' nor '-'")
    sp = split.split("_", 1)
    return f"{method}_{dataset}-{sp[0]}" + (f"-{sp[1]}" if len(sp) > 1 else "") + ".csv"


def load_results(path) -> list[dict]:
    """-> [{scene_id, im_id, obj_id, score, R (3x3), t (3,), time}] in file order."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FormatError("file not found", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FormatError(f"cannot read: {exc}", path) from None
    lines = text.replace("\r\n", "\n").split("\n")
    if lines and lines[-1] == "":
        lines = lines[:-1]
    out, times, header = [], {}, False
    for n, line in enumerate(lines, start=1):
        if n == 1 and line.strip().replace(" ", "") == HEADER:
            header = True
            continue
        f = line.split(",")
        if len(f) != 7:
            raise FormatError(f"line {n}: expected 7 comma-separated fields ({HEADER}), got {len(f)}", path)
        try:
            sid, im, obj = int(f[0]), int(f[1]), int(f[2])
            score, tm = float(f[3]), float(f[6])
            R = np.array([float(x) for x in f[4].split()], float)
            t = np.array([float(x) for x in f[5].split()], float)
        except ValueError as exc:
            raise FormatError(f"line {n}: {exc}", path) from None
        if R.size != 9 or t.size != 3:
            raise FormatError(f"line {n}: R needs 9 values and t 3, got {R.size} and {t.size}", path)
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t)) and np.isfinite(score)):
            raise FormatError(f"line {n}: NaN or infinite value", path)
        key = (sid, im)
        if key in times and abs(times[key] - tm) > 1e-3:
            raise FormatError(f"line {n}: time {tm} differs from {times[key]} of an earlier row of scene {sid} "
                              f"image {im} (one time per image)", path)
        times.setdefault(key, tm)
        out.append({"scene_id": sid, "im_id": im, "obj_id": obj, "score": score, "R": R.reshape(3, 3), "t": t,
                    "time": tm})
    if not out and not header:
        raise FormatError("no results", path)
    return out  # a header alone: a method that found nothing (hwangmod predict writes the header)


def predict_info_path(path) -> Path:
    """The JSON ``hwangmod predict`` writes beside its results CSV: {min_score, images, detections}."""
    return Path(path).with_name(Path(path).name + ".json")


def nothing_found(path) -> str:
    """The line that says a results file holds no estimate, naming predict's score threshold where known."""
    import json

    why = "the method found nothing"
    try:
        info = json.loads(predict_info_path(path).read_text())
        why = f"the model found nothing at score >= {float(info['min_score']):g} (predict --min-score)"
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return f"{Path(path).name} holds no pose estimates: {why}; every metric below counts each fruit as missed"


def save_results(path, rows) -> None:
    """Write rows (dicts as load_results returns) with the header, floats in full precision."""
    lines = [HEADER]
    for r in rows:
        R = " ".join(repr(float(x)) for x in np.asarray(r["R"], float).ravel())
        t = " ".join(repr(float(x)) for x in np.asarray(r["t"], float).ravel())
        lines.append(f"{int(r['scene_id'])},{int(r['im_id'])},{int(r['obj_id'])},{float(r['score'])!r},{R},{t},"
                     f"{float(r.get('time', -1.0))!r}")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text("\n".join(lines) + "\n", encoding="ascii")
