"""The paper's two designs, as the package data they ship in (``robots/specs/``).

One place names them, so that ``swarmrt paper``, ``swarmrt campaign`` and the tools find the
same files in a checkout and in an installed wheel.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["PAPER_CORRECTED", "PAPER_FLAWED", "SPECS_DIR"]

SPECS_DIR = Path(str(resources.files("robots") / "specs"))
PAPER_FLAWED = SPECS_DIR / "paper_flawed.yaml"
PAPER_CORRECTED = SPECS_DIR / "paper_corrected.yaml"
