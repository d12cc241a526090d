"""User-facing errors. Every ordinary mistake (bad file, bad option) is a HwangmodError.

The CLI prints ``str(err)`` as one line and exits with ``err.exit_code`` (2 = could not run).
"""

from __future__ import annotations

from pathlib import Path


class HwangmodError(Exception):
    """A failure the user can fix; printed as one line ``path: message``."""

    exit_code = 2

    def __init__(self, message: str, path: str | Path | None = None, key: str | None = None):
        self.message = message
        self.path = None if path is None else str(path)
        self.key = key
        super().__init__(self.__str__())

    def __str__(self) -> str:
        where = self.path or ""
        if self.key:
            where = f"{where} [{self.key}]" if where else f"[{self.key}]"
        return f"{where}: {self.message}" if where else self.message


class FormatError(HwangmodError):
    """A file exists but its content does not follow the format."""


class SpecError(HwangmodError):
    """A job spec or scene preset is invalid (unknown key, wrong type, impossible range)."""


class MeshError(HwangmodError):
    """A mesh cannot be read or repaired."""


class MissingExtra(HwangmodError):
    """An optional dependency group is not installed."""

    def __init__(self, extra: str, module: str):
        super().__init__(f"this command needs the '{module}' module: install hwangmod[{extra}]")


def require(module: str, extra: str):
    """Import ``module`` or raise MissingExtra naming the extra that provides it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise MissingExtra(extra, module) from exc
