"""Findings and the report: what ``hwangmod validate`` prints and returns.

A finding is ``severity  file  message``, ``file`` relative to the dataset root. ``error`` = the dataset
breaks a BOP rule or its annotations disagree with its images; ``warning`` = legal but suspicious;
``note`` = what was not checked and why (an optional file is absent), or what a tolerant rule for
another tool's dataset let pass. Only errors set the exit code.

A damaged file is listed once: :meth:`Sink.file_error` reports each file's integrity problems in one
finding (the tail check, the pixel checks and the full decode may each meet it; their diagnoses are
joined with "; ", a repeated one dropped).
:meth:`Sink.tally` counts an event per key over a scene (cheap to ship back from a worker); the runner
sums the tallies of a split into one finding each. Imports only the standard library and hwangmod.core.errors.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from hwangmod.core.errors import FormatError

ERROR, WARNING, NOTE = "error", "warning", "note"
DECODE_SAMPLE = 32  # images per split whose files are fully decoded by default (here: light for the CLI)


@dataclass(frozen=True, order=True)
class Finding:
    file: str
    severity: str
    message: str

    def line(self) -> str:
        return f"{self.severity:<8} {self.file}  {self.message}"


@dataclass
class Report:
    """Every finding of a run (sorted, unique) and how much was checked; ``seconds`` is wall time."""

    root: str
    splits: list[str]
    findings: list[Finding] = field(default_factory=list)
    scenes: int = 0
    images: int = 0
    images_checked: int = 0
    images_decoded: int = 0  # images whose files were fully decoded (--decode-sample / --deep)
    instances_checked: int = 0
    seconds: float = 0.0

    @property
    def errors(self) -> int:
        return sum(f.severity == ERROR for f in self.findings)

    @property
    def warnings(self) -> int:
        return sum(f.severity == WARNING for f in self.findings)

    @property
    def notes(self) -> int:
        return sum(f.severity == NOTE for f in self.findings)

    def summary_line(self) -> str:
        rate = self.images_checked / self.seconds if self.seconds > 0 else 0.0
        notes = f"; {self.notes} notes" if self.notes else ""
        return (f"{self.errors} errors, {self.warnings} warnings in {self.scenes} scenes, {self.images} images "
                f"({self.images_checked} checked, {self.images_decoded} fully decoded, in {self.seconds:.1f} s, "
                f"{rate:.0f} images/s) of {', '.join(self.splits)}{notes}")

    def to_json(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k != "findings"}
        d.update(errors=self.errors, warnings=self.warnings, notes=self.notes,
                 findings=[asdict(f) for f in self.findings])
        return d


class Sink:
    """Collects findings with paths relative to the dataset root."""

    def __init__(self, root: Path):
        self.root, self.items = Path(root), []
        self.broken: set[str] = set()  # files already reported as damaged (listed once)
        self.tallies: dict[str, list] = {}  # key -> [count, worst, where of the worst]

    def rel(self, path) -> str:
        try:
            return str(Path(path).relative_to(self.root))
        except ValueError:
            return str(path)

    def error(self, path, msg: str) -> None:
        self.items.append(Finding(self.rel(path), ERROR, msg))

    def warning(self, path, msg: str) -> None:
        self.items.append(Finding(self.rel(path), WARNING, msg))

    def note(self, path, msg: str) -> None:
        self.items.append(Finding(self.rel(path), NOTE, msg))

    def format_error(self, exc: FormatError) -> None:
        msg = exc.message if not exc.key else f"{exc.key}: {exc.message}"
        self.error(exc.path or self.root, msg)

    def file_error(self, path, msg: str) -> None:
        """An integrity problem of one file (unreadable, truncated, corrupt): one finding per file, later
        diagnoses of the same file (the tail check, the pixel checks, the full decode) joined to it."""
        rel = self.rel(path)
        if rel not in self.broken:
            self.broken.add(rel)
            self.items.append(Finding(rel, ERROR, msg))
            return
        for i, f in enumerate(self.items):
            if f.file == rel and f.severity == ERROR and f.message.split(" (full decode)")[0] != msg.split(" (full decode)")[0]:
                if msg not in f.message:
                    self.items[i] = Finding(rel, ERROR, f"{f.message}; {msg}")
                return

    def tally(self, key: str, count: float = 1, worst: float = 0.0, where: str = "") -> None:
        """Add ``count`` to counter ``key``, keeping the largest ``worst`` value seen and its ``where``."""
        t = self.tallies.setdefault(key, [0, worst, where])
        t[0] += count
        if worst > t[1]:
            t[1], t[2] = worst, where


def merge_tallies(into: dict, more: dict) -> None:
    """Add the tallies ``more`` (of :meth:`Sink.tally`) into ``into``."""
    for k, (n, worst, where) in more.items():
        t = into.setdefault(k, [0, worst, where])
        t[0] += n
        if worst > t[1]:
            t[1], t[2] = worst, where


def short(ids) -> str:
    """The first 8 ids, comma-separated, and how many more."""
    ids = list(ids)
    return ", ".join(map(str, ids[:8])) + (f" (+{len(ids) - 8} more)" if len(ids) > 8 else "")
