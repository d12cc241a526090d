"""Lazy package exports (PEP 562): a package's public names are imported on first use, so importing the
package (e.g. for its cli.py: ``hwangmod --help`` imports every package's cli.py) stays cheap."""

from __future__ import annotations

import importlib


def lazy_exports(package: str, names: dict[str, str]):
    """-> (``__getattr__``, ``__dir__``) for ``package``, where ``names`` maps a public name to the submodule
    that defines it, e.g. ``{"Sort": "sort"}`` for ``hwangmod.track.sort.Sort``."""

    def __getattr__(name):
        if name in names:
            return getattr(importlib.import_module(f"{package}.{names[name]}"), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(set(names) | {"__doc__", "__name__", "__path__"})

    return __getattr__, __dir__
