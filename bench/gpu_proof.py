"""The GPU proof (issue 29 item 6): one prepared command that runs hwangmod's end-to-end proof on a CUDA GPU
in under 10 minutes and checks that the GPU's report has the CPU report's keys.

Phases, each a subprocess with a hard time limit (and the whole run capped at ``--limit-s``, 590 s):

* ``gpu_check``: torch.cuda (name, capability, memory, bf16) and ``nvidia-smi`` when present. Without a CUDA
  GPU the script says so in one line and exits 3, unless ``--cpu-smoke``.
* ``render_probe``: ``hwangmod render`` of one scene (2 views, 640x480, 32 spp) with ``[render] device =
  "optix"``, then ``"cuda"`` if OptiX is refused: the Cycles device found (the render summary's "on ...")
  and what a full-size view costs there; it also fills the driver's kernel cache before the e2e renders.
* ``cpu_reference``: a tiny plain CPU ``hwangmod e2e`` (raster, volume, 1 scene, 1 step): the real CPU report
  whose keys the GPU report must have (``--reference REPORT.json`` gives one instead).
* ``e2e``: ``hwangmod e2e --device cuda --preset orchard --scenes 30 --steps 800`` (Cycles with ``[render]
  device`` auto, which takes OptiX, then CUDA, as the probe found them).
* ``paper_train``: ``hwangmod train OUT/e2e/train --preset paper --input rgbd --device cuda`` (phi 0 at a
  512 px long side, 80/20 by scene), stopped by its own budget (``--paper-budget-min``).
* ``paper_predict_*``, ``paper_eval_*``: ``hwangmod predict --device cuda`` and ``hwangmod eval poses`` of the
  paper model on the e2e's held-out test sets (test-single, test-multi).

Writes OUT/summary.json (on a GPU also bench/results/gpu_proof.json) and prints a table. Exit codes: 0 every
phase ran and every check held; 2 bad input; 3 no CUDA GPU; 4 a phase failed or ran past its limit; 5 a
check failed (keys differ from the CPU report's, not on CUDA, Cycles not on a GPU). ``--cpu-smoke`` runs the
same pipeline tiny on the CPU (raster e2e of 2 scenes and 2 steps, a 96x72 probe, paper training at a 96 px
long side for one epoch) so that CI tests this script (tests/test_gpu_proof.py). Times: wall seconds;
CPU seconds are user + system of each phase's process and the children it waited for (wait4).
Run: .venv/bin/python bench/gpu_proof.py [--out out/gpu-proof] [--cpu-smoke] [--reference REPORT.json]
     [--preset orchard|volume] [--scenes N] [--steps N] [--paper-budget-min M] [--limit-s S]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
MARKER = ".gpu_proof"  # in OUT: the script made the folder, so a next run may empty it
EXIT_OK, EXIT_INPUT, EXIT_NO_GPU, EXIT_PHASE, EXIT_CHECK = 0, 2, 3, 4, 5
# report keys whose own keys are compared too (their values are dicts whose keys do not depend on the data)
NESTED = ("stem_axis_err_deg", "t_err_mm", "stem_axis_err_deg_multi", "t_err_mm_multi", "populations", "cpu_s",
          "load_average", "wall_s")
# per phase: the hard limit in s on a GPU (sums to 590 with the 2 predicts and 2 evals) and in --cpu-smoke
LIMITS = {"gpu_check": (20, 60), "render_probe": (90, 120), "cpu_reference": (60, 120), "e2e": (275, 180),
          "paper_train": (85, 90), "paper_predict": (15, 60), "paper_eval": (15, 60)}
SETTINGS = {  # what each mode runs; docs/gpu.md says why these sizes
    "gpu": {"preset": "orchard", "scenes": 30, "steps": 800, "threads": 4, "paper_epochs": 200,
            "paper_budget_min": 0.9, "long_side": 512, "probe": (640, 480, 32), "limit_s": 590},
    "cpu-smoke": {"preset": "volume", "scenes": 2, "steps": 2, "threads": 1, "paper_epochs": 1,
                  "paper_budget_min": 0.5, "long_side": 96, "probe": (96, 72, 4), "limit_s": 600},
}
CHECK_PY = r"""
import importlib.util, json, os, platform
d = {"cpu_count": os.cpu_count(), "python": platform.python_version(), "bpy": importlib.util.find_spec("bpy") is not None}
try:
    import torch
except ImportError:
    d.update(torch=None, cuda=False)
else:
    d.update(torch=torch.__version__, torch_cuda=torch.version.cuda, cuda=torch.cuda.is_available())
    if d["cuda"]:
        p = torch.cuda.get_device_properties(0)
        d.update(gpu=p.name, gpus=torch.cuda.device_count(), capability=f"{p.major}.{p.minor}",
                 memory_gib=round(p.total_memory / 2**30, 1), bf16=torch.cuda.is_bf16_supported())
print(json.dumps(d))
"""


class Phases:
    """Runs each phase's command with a hard limit; records status, rc, wall and CPU seconds, log paths."""

    def __init__(self, limit_s: float, smoke: bool):
        self.t0, self.limit_s, self.smoke, self.rec = time.perf_counter(), limit_s, smoke, {}
        self.logs: Path | None = None  # set once OUT exists; until then outputs stay in memory

    def left(self) -> float:
        return self.limit_s - (time.perf_counter() - self.t0)

    def run(self, name: str, cmd: list, kind: str | None = None) -> dict:
        """Run ``cmd`` (from the repo root) -> the phase record, with its ``stdout`` / ``stderr`` text."""
        cap = LIMITS[kind or name][1 if self.smoke else 0]
        limit = min(cap, self.left())
        if self.logs is not None:  # progress on stderr once the run is under way (not for the GPU check)
            print(f"gpu_proof: [{time.perf_counter() - self.t0:4.0f} s] {name} (limit {limit:.0f} s)", file=sys.stderr,
                  flush=True)
        r = self.rec[name] = {"status": "skipped", "limit_s": round(limit, 1), "cmd": shlex.join(map(str, cmd))}
        if limit < 1:
            r["message"] = f"{name}: skipped, no time left of the --limit-s {self.limit_s:.0f} s"
            return r
        err_path = None if self.logs is None else self.logs / f"{name}.err"
        with tempfile.TemporaryFile("w+") as fo, tempfile.TemporaryFile("w+") as fe:
            t = time.perf_counter()
            p = subprocess.Popen([str(c) for c in cmd], cwd=REPO, stdout=fo, stderr=fe, text=True,
                                 start_new_session=True)
            timed_out = False
            while True:
                pid, status, ru = os.wait4(p.pid, os.WNOHANG)
                if pid:
                    break
                if time.perf_counter() - t > limit:  # the hard limit: the process and its children go
                    os.killpg(p.pid, signal.SIGKILL)
                    _, status, ru = os.wait4(p.pid, 0)
                    timed_out = True
                    break
                time.sleep(0.05)
            p.returncode = os.waitstatus_to_exitcode(status)
            fo.seek(0)
            fe.seek(0)
            r.update(stdout=fo.read(), stderr=fe.read())
        r.update(rc=p.returncode, wall_s=round(time.perf_counter() - t, 2), cpu_s=round(ru.ru_utime + ru.ru_stime, 2))
        if timed_out:
            r.update(status="timeout", message=f"{name}: ran past its {limit:.0f} s limit and was stopped (see "
                     f"{err_path or 'its stderr'}; lower --scenes / --steps or raise --limit-s)")
        elif p.returncode:
            last = [ln for ln in r["stderr"].replace("\r", "\n").splitlines() if ln.strip()][-1:] or ["(no output)"]
            r.update(status="failed", message=f"{name}: exit {p.returncode}: {last[0].strip()}")
        else:
            r["status"] = "ok"
        self._write_logs(name)
        return r

    def skip(self, name: str, why: str) -> None:
        self.rec[name] = {"status": "skipped", "limit_s": 0.0, "message": f"{name}: skipped, {why}"}

    def _write_logs(self, name: str) -> None:
        if self.logs is not None:
            r = self.rec[name]
            for key in ("stdout", "stderr"):
                path = self.logs / f"{name}.{key[3:]}"
                path.write_text(r.get(key, ""))
                r[f"{key}_log"] = str(path)

    def attach(self, logs: Path) -> None:
        """OUT exists now: write the outputs kept in memory so far."""
        self.logs = logs
        for name in self.rec:
            self._write_logs(name)

    def public(self) -> dict:
        return {k: {a: b for a, b in r.items() if a not in ("stdout", "stderr")} for k, r in self.rec.items()}


def nvidia_smi() -> list[str] | None:
    """nvidia-smi's one line per GPU (name, driver, memory), or None where it is absent or fails."""
    exe = shutil.which("nvidia-smi")
    if not exe:
        return None
    try:
        p = subprocess.run([exe, "--query-gpu=name,driver_version,memory.total", "--format=csv,noheader"],
                           capture_output=True, text=True, timeout=15)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return [ln.strip() for ln in p.stdout.splitlines() if ln.strip()] if p.returncode == 0 else None


def describe(gpu: dict) -> str:
    """What the GPU check found, in one line."""
    smi = "; ".join(gpu.get("nvidia_smi") or []) or "absent"
    if gpu.get("cuda"):
        dev = (f"{gpu.get('gpu')} x{gpu.get('gpus')} (capability {gpu.get('capability')}, {gpu.get('memory_gib')} GiB, "
               f"bf16 {'yes' if gpu.get('bf16') else 'no'})")
    else:
        dev = "no CUDA GPU"
    return (f"{dev}; torch {gpu.get('torch')} (CUDA {gpu.get('torch_cuda')}); nvidia-smi: {smi}; "
            f"bpy {'yes' if gpu.get('bpy') else 'no'}; {gpu.get('cpu_count')} CPUs")


def key_diff(report: dict, reference: dict) -> dict:
    """Keys of ``report`` against ``reference``: top level, and one level down for :data:`NESTED`."""
    d = {"missing": sorted(set(reference) - set(report)), "extra": sorted(set(report) - set(reference))}
    for k in NESTED:
        a, b = report.get(k), reference.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            for side, s in (("missing", set(b) - set(a)), ("extra", set(a) - set(b))):
                d[side] += [f"{k}.{x}" for x in sorted(s)]
    return d


def probe_job(path: Path, out: Path, w: int, h: int, spp: int, engine: str, device: str) -> Path:
    """One scene (2 views) of the volume preset at w x h and spp on ``device``: the render probe's job."""
    from hwangmod.farm.job import job_toml

    path.write_text(job_toml(
        job={"name": "gpu-probe", "split": "train_pbr", "scenes": 1, "views": 2, "seed": 11,
             "scene": REPO / "scenes" / "volume.toml", "output": out, "models": REPO / "meshes" / "models",
             "occluders": REPO / "meshes" / "occluders"},
        render={"engine": engine, "width": w, "height": h, "samples": spp, "adaptive_threshold": 0.0,
                "denoiser": "none", "device": device}))
    return path


RENDERED = re.compile(r"rendered (\d+) scenes \((\d+) images\) in ([\d.]+) s \(\d+ images/h(?:, on (.*))?\), skipped")
TRAINED = re.compile(r"training on (\w+) .*?: (\d+) images at (\d+)x(\d+), input (\w+)(?:, (\d+) held out)?")
PREDICTED = re.compile(r"(\d+) detections in (\d+) images \(([\d.]+) FPS\)")


def parse_render(text: str) -> dict:
    m = RENDERED.search(text)
    if not m:
        return {}
    return {"scenes": int(m[1]), "images": int(m[2]), "seconds": float(m[3]),
            "s_per_image": float(m[3]) / max(1, int(m[2])), "device": m[4] or ""}


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/gpu-proof", help="output folder, emptied first (default out/gpu-proof)")
    ap.add_argument("--cpu-smoke", action="store_true", help="the same pipeline tiny on the CPU (tests the script)")
    ap.add_argument("--reference", metavar="REPORT", help="a CPU hwangmod e2e report.json to compare keys with "
                    "(default: run a tiny CPU e2e)")
    ap.add_argument("--preset", choices=("orchard", "volume"), help="the e2e's multi-fruit preset")
    ap.add_argument("--scenes", type=int, help="e2e training scenes per preset")
    ap.add_argument("--steps", type=int, help="e2e training steps")
    ap.add_argument("--paper-budget-min", type=float, help="minutes of train --preset paper")
    ap.add_argument("--seed", type=int, default=0, help="the e2e seed (default 0)")
    ap.add_argument("--limit-s", type=float, help="hard limit of the whole run in s (default 590; smoke 600)")
    ap.add_argument("--results", help="also write the summary here (default on a GPU: bench/results/gpu_proof.json)")
    a = ap.parse_args(argv)
    s = dict(SETTINGS["cpu-smoke" if a.cpu_smoke else "gpu"])
    for k in ("preset", "scenes", "steps", "paper_budget_min", "limit_s"):
        if getattr(a, k) is not None:
            s[k] = getattr(a, k)
    if s["scenes"] < 1 or s["steps"] < 1 or s["paper_budget_min"] <= 0 or s["limit_s"] <= 0 or a.seed < 0:
        raise SystemExit(_bad("need --scenes >= 1, --steps >= 1, --paper-budget-min > 0, --limit-s > 0, --seed >= 0"))
    return a, s


def _bad(msg: str) -> int:
    print(f"gpu_proof: error: {msg}", file=sys.stderr)
    return EXIT_INPUT


def check_out(out: Path) -> None:
    """OUT may be emptied for a run from nothing only when this script made it (its MARKER) or it is empty."""
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / MARKER).exists())):
        raise SystemExit(_bad(f"{out}: exists and is not a gpu_proof folder (no {MARKER}): pick another --out"))


def prepare_out(out: Path) -> None:
    check_out(out)
    if out.exists():
        shutil.rmtree(out)
    (out / "logs").mkdir(parents=True)
    (out / MARKER).write_text("made by bench/gpu_proof.py, which empties this folder on its next run\n")


def main(argv=None) -> int:
    a, s = parse_args(argv)
    smoke = a.cpu_smoke
    dev = "cpu" if smoke else "cuda"
    ref_path = Path(a.reference) if a.reference else None
    if ref_path is not None and not ref_path.is_file():
        return _bad(f"{ref_path}: no such report (--reference)")
    out = Path(a.out).resolve()
    check_out(out)
    hw = Path(sys.executable).with_name("hwangmod")
    hw = [str(hw)] if hw.exists() else [sys.executable, "-m", "hwangmod"]
    ph = Phases(s["limit_s"], smoke)
    from hwangmod.e2e import LoadMonitor

    load = LoadMonitor()
    r = ph.run("gpu_check", [sys.executable, "-c", CHECK_PY])
    gpu = json.loads(r["stdout"]) if r["status"] == "ok" else {"cuda": False, "error": r.get("message")}
    gpu["nvidia_smi"] = nvidia_smi()
    if not gpu.get("cuda") and not smoke:
        seen = f"nvidia-smi lists {'; '.join(gpu['nvidia_smi'])}" if gpu["nvidia_smi"] else "no nvidia-smi GPU"
        torch_said = gpu["error"] if "error" in gpu else f"torch {gpu.get('torch')} sees none"
        print(f"gpu_proof: no CUDA GPU here ({torch_said}; {seen}): nothing run "
              "(--cpu-smoke runs the pipeline tiny on the CPU)")
        return EXIT_NO_GPU
    print(f"gpu_proof: found {describe(gpu)}", file=sys.stderr, flush=True)
    prepare_out(out)
    ph.attach(out / "logs")
    summary = {"mode": "cpu-smoke" if smoke else "gpu", "machine": gpu, "settings": {**s, "seed": a.seed}}

    # Cycles on the GPU, the device named (OptiX first, CUDA if OptiX is refused); the CPU in the smoke
    w, h, spp = s["probe"]
    engine = "cycles" if gpu.get("bpy") else "raster"
    refused = []
    for device in (("cpu",) if smoke else ("optix", "cuda")):
        job = probe_job(out / f"probe-{device}.toml", out / f"probe-{device}", w, h, spp, engine, device)
        r = ph.run("render_probe", [*hw, "render", job, "--no-progress"])
        if r["status"] != "failed" or "GPU" not in r["message"]:
            break
        refused.append({k: r[k] for k in ("message", "wall_s", "cpu_s")})
    summary["render_probe"] = {"engine": engine, "asked": device, "size": [w, h], "samples": spp, "refused": refused,
                               **parse_render(r.get("stdout", ""))}

    e2e_out = out / "e2e"
    base = ["e2e", "--preset", s["preset"], "--seed", a.seed, "--json"]
    if ref_path is None:
        # the volume preset: the cheapest multi-fruit scenes; the report's keys do not depend on the preset
        ph.run("cpu_reference", [*hw, "e2e", "--preset", "volume", "--seed", a.seed, "--json", "--out",
                                 out / "cpu-reference", "--device", "cpu", "--engine", "raster", "--scenes", 1,
                                 "--steps", 1, "--threads", 1])
        ref_path = out / "cpu-reference" / "report.json"
    smoke_args = ["--engine", "raster"] if smoke else []
    r = ph.run("e2e", [*hw, *base, "--out", e2e_out, "--device", dev, "--scenes", s["scenes"], "--steps", s["steps"],
                       "--threads", s["threads"], *smoke_args])
    rep = json.loads((e2e_out / "report.json").read_text()) if r["status"] == "ok" else {}
    summary["e2e_report"] = rep
    ref = json.loads(ref_path.read_text()) if ref_path.is_file() else None
    summary["keys"] = {"reference": str(ref_path), **(key_diff(rep, ref) if ref and rep else {})}

    summary["paper"] = run_paper(ph, hw, s, dev, e2e_out, out / "paper") if r["status"] == "ok" else {}
    if r["status"] != "ok":
        ph.skip("paper", "the e2e did not finish (its train and test sets are the paper phases' data)")
    summary["checks"] = checks(summary, dev, s, smoke)
    summary["phases"] = ph.public()
    summary["cpu_s"] = {k: v["cpu_s"] for k, v in summary["phases"].items() if "cpu_s" in v}
    summary["cpu_s"]["total"] = sum(summary["cpu_s"].values())
    summary["load_average"] = load.summary()
    summary["total_s"] = time.perf_counter() - ph.t0
    bad_phase = [v["message"] for v in ph.rec.values() if v["status"] != "ok"]
    code = EXIT_PHASE if bad_phase else EXIT_CHECK if not all(summary["checks"].values()) else EXIT_OK
    summary.update(ok=code == EXIT_OK, exit_code=code)
    text = json.dumps(summary, indent=1, default=float)
    (out / "summary.json").write_text(text)
    results = a.results or (None if smoke else str(REPO / "bench" / "results" / "gpu_proof.json"))
    if results:
        Path(results).parent.mkdir(parents=True, exist_ok=True)
        Path(results).write_text(text)
    print(table(summary, out))
    for msg in bad_phase:
        print(f"gpu_proof: {msg}", file=sys.stderr)
    return code


def pooled_adds(accuracy: dict) -> dict:
    """``eval poses``' per-class table -> {"ADD-S@10%" (percent, pooled over instances like the e2e's headline,
    not the mean of the class rates), "instances"}."""
    cls = [v for k, v in accuracy.items() if k != "mean"]
    n = sum(v["instances"] for v in cls)
    return {"ADD-S@10%": sum(v["ADD-S"] * v["instances"] for v in cls) / n if n else 0.0, "instances": n}


def run_paper(ph: Phases, hw: list, s: dict, dev: str, e2e_out: Path, run: Path) -> dict:
    """``train --preset paper`` on the e2e's training set, then ``predict`` and ``eval poses`` on its two test
    sets -> {device, network_input, train_images, held_out_images, epochs, steps, losses, test-single, test-multi}."""
    paper = {}
    r = ph.run("paper_train", [*hw, "train", e2e_out / "train", "--preset", "paper", "--input", "rgbd",
                               "--device", dev, "--long-side", s["long_side"], "--epochs", s["paper_epochs"],
                               "--budget-min", s["paper_budget_min"], "--threads", s["threads"], "--out", run])
    m = TRAINED.search(r.get("stdout", ""))
    if m:
        paper.update(device=m[1], train_images=int(m[2]), network_input=[int(m[3]), int(m[4])], input=m[5],
                     held_out_images=int(m[6] or 0))
    hist = json.loads((run / "history.json").read_text()) if (run / "history.json").is_file() else []
    if hist:
        paper.update(epochs=len(hist), steps=hist[-1]["step"], final_loss=hist[-1]["loss"],
                     val_loss=hist[-1].get("val_loss"))
    if r["status"] != "ok":
        ph.skip("paper_predict", "paper_train did not finish")
        return paper
    for part in ("single", "multi"):
        csv, data = run / f"test-{part}.csv", e2e_out / f"test-{part}"
        r = ph.run(f"paper_predict_{part}", [*hw, "predict", run, data, "--split", "test", "--out", csv, "--device",
                                             dev, "--threads", s["threads"]], "paper_predict")
        pm = PREDICTED.search(r.get("stdout", ""))
        cell = paper[f"test-{part}"] = {"detections": int(pm[1]), "images": int(pm[2]), "fps": float(pm[3])} if pm else {}
        if r["status"] != "ok":
            ph.skip(f"paper_eval_{part}", f"paper_predict_{part} did not finish")
            continue
        r = ph.run(f"paper_eval_{part}", [*hw, "eval", "poses", csv, "--dataset", data, "--split", "test", "--json",
                                          "--no-vsd"], "paper_eval")
        if r["status"] == "ok":
            ev = json.loads(r["stdout"])
            cell.update({**pooled_adds(ev["accuracy"]), "bop19": ev["bop19"],
                         "stem_axis_err_deg": ev["stem_axis_err_deg"], "t_err_mm": ev["t_err_mm"]})
    return paper


def checks(summary: dict, dev: str, s: dict, smoke: bool) -> dict:
    """What the proof asserts, each True / False (see docs/gpu.md)."""
    rep, keys, paper, probe = summary["e2e_report"], summary["keys"], summary["paper"], summary["render_probe"]
    c = {"torch_sees_cuda": bool(summary["machine"].get("cuda")) or smoke,
         "render_probe_device": probe.get("images", 0) > 0 and (
             smoke or probe.get("device", "").split(" ")[0] in ("OPTIX", "CUDA")),
         "e2e_device": rep.get("device") == dev, "e2e_steps": rep.get("steps") == s["steps"],
         "same_keys_as_cpu_report": bool(rep) and "missing" in keys and not keys["missing"] and not keys["extra"],
         "paper_device": paper.get("device") == dev,
         "paper_network_input": max(paper.get("network_input", [0])) == s["long_side"],
         "paper_eval": all("stem_axis_err_deg" in paper.get(f"test-{p}", {}) for p in ("single", "multi"))}
    return c


def _f(v, fmt="{:.1f}") -> str:
    return "-" if v is None else fmt.format(v)


def table(summary: dict, out: Path) -> str:
    """The summary as text: one row per phase, then the figures and the checks."""
    rows = [f"# gpu_proof ({summary['mode']}) — {describe(summary['machine'])}",
            f"{'phase':<22} {'status':<8} {'wall s':>8} {'CPU s':>8} {'limit s':>8}"]
    for k, v in summary["phases"].items():
        rows.append(f"{k:<22} {v['status']:<8} {_f(v.get('wall_s')):>8} {_f(v.get('cpu_s')):>8} {v['limit_s']:>8.0f}")
    rep, pr, pa = summary["e2e_report"], summary["render_probe"], summary["paper"]
    rows.append(f"render probe: {pr.get('images', 0)} images {pr['size'][0]}x{pr['size'][1]} {pr['samples']} spp on "
                f"{pr.get('device') or pr['engine']}, {_f(pr.get('s_per_image'), '{:.2f}')} s per image")
    if rep:
        st, te = rep.get("stem_axis_err_deg") or {}, rep.get("t_err_mm") or {}
        rows.append(f"e2e ({rep['preset']}, {rep['engine']}, {rep['device']}, {rep['steps']} steps): ADD-S@10% "
                    f"{rep['ADD-S@10%']:.1f}% of {rep['ADD-S@10%_instances']}, stem median {_f(st.get('median'))} deg, "
                    f"t median {_f(te.get('median'))} mm, recall {_f(rep.get('detection_recall'), '{:.3f}')}, "
                    f"cpu_s total {rep['cpu_s']['total']:.0f}")
    if pa:
        cells = "; ".join(f"{p}: ADD-S@10% {_f(c.get('ADD-S@10%'))}% of {c.get('instances', '-')}, stem median "
                          f"{_f((c.get('stem_axis_err_deg') or {}).get('median'))} deg, {_f(c.get('fps'))} FPS"
                          for p, c in pa.items() if p.startswith("test-"))
        rows.append(f"paper ({pa.get('device')}, input {pa.get('network_input')}, {pa.get('epochs')} epochs, "
                    f"{pa.get('steps')} steps): {cells}")
    k = summary["keys"]
    rows.append(f"keys against {k['reference']}: missing {k.get('missing', '?')}, extra {k.get('extra', '?')}")
    rows.append("checks: " + ", ".join(f"{n} {'ok' if v else 'FAILED'}" for n, v in summary["checks"].items()))
    rows.append(f"exit {summary['exit_code']}, {summary['total_s']:.0f} s wall -> {out / 'summary.json'}")
    return "\n".join(rows)


if __name__ == "__main__":
    sys.exit(main())
