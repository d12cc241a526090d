"""Findings and the report: what ``hwangmod validate`` prints and returns.

A finding is ``severity  file  message``, ``file`` relative to the dataset root. ``error`` = the dataset
breaks a BOP rule or its annotations disagree with its images; ``warning`` = legal but suspicious.
Imports only the standard library and hwangmod.errors.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from hwangmod.errors import FormatError

ERROR, WARNING = "error", "warning"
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

    def summary_line(self) -> str:
        rate = self.images_checked / self.seconds if self.seconds > 0 else 0.0
        return (f"{self.errors} errors, {self.warnings} warnings in {self.scenes} scenes, {self.images} images "
                f"({self.images_checked} checked, {self.images_decoded} fully decoded, in {self.seconds:.1f} s, "
                f"{rate:.0f} images/s) of {', '.join(self.splits)}")

    def to_json(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k != "findings"}
        d.update(errors=self.errors, warnings=self.warnings, findings=[asdict(f) for f in self.findings])
        return d


class Sink:
    """Collects findings with paths relative to the dataset root."""

    def __init__(self, root: Path):
        self.root, self.items = Path(root), []

    def rel(self, path) -> str:
        try:
            return str(Path(path).relative_to(self.root))
        except ValueError:
            return str(path)

    def error(self, path, msg: str) -> None:
        self.items.append(Finding(self.rel(path), ERROR, msg))

    def warning(self, path, msg: str) -> None:
        self.items.append(Finding(self.rel(path), WARNING, msg))

    def format_error(self, exc: FormatError) -> None:
        msg = exc.message if not exc.key else f"{exc.key}: {exc.message}"
        self.error(exc.path or self.root, msg)


def short(ids) -> str:
    """The first 8 ids, comma-separated, and how many more."""
    ids = list(ids)
    return ", ".join(map(str, ids[:8])) + (f" (+{len(ids) - 8} more)" if len(ids) > 8 else "")
