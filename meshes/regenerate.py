"""Regenerate the default meshes in this folder: python meshes/regenerate.py [--sizes]

``--sizes`` rebuilds only meshes/sizes/ (three sizes per class and classes.json) from meshes/models."""

import sys
from pathlib import Path

from hwangmod.mesh.assets import build, build_sizes

if __name__ == "__main__":
    here = Path(__file__).resolve().parent
    for p in (build_sizes(here) if "--sizes" in sys.argv[1:] else build(here)):
        print("wrote", p)
