#!/usr/bin/env python3
"""Set up swarmrt in ./.venv and run its main job or its tests (the README's two commands).

Needs only python3.  Idempotent: the venv is created once and reinstalled only
when pyproject.toml changes.  ``test`` also installs SPIN (Debian package
``spin``) when it is missing and this user may run apt-get.

    python3 tools/dev.py run     # the paper's experiment, end to end
    python3 tools/dev.py test    # ruff, mypy, the whole test suite, and the designs' verdicts
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
STAMP = VENV / ".swarmrt-installed"


def sh(*cmd: str | Path, check: bool = True) -> int:
    print("+", " ".join(str(c) for c in cmd), flush=True)
    return subprocess.run([str(c) for c in cmd], cwd=ROOT, check=check).returncode


def setup() -> None:
    if not (BIN / "python").exists():
        sh(sys.executable, "-m", "venv", VENV)
    want = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if not STAMP.exists() or STAMP.read_text().strip() != want:
        sh(BIN / "python", "-m", "pip", "install", "-q", "--upgrade", "pip")
        sh(BIN / "python", "-m", "pip", "install", "-q", "-e", ".[dev]")
        STAMP.write_text(want)


def ensure_spin() -> None:
    if shutil.which("spin"):
        return
    if hasattr(os, "geteuid") and os.geteuid() == 0 and shutil.which("apt-get"):
        sh("apt-get", "update", "-qq")
        sh("apt-get", "install", "-y", "-qq", "spin")
    else:
        print("note: SPIN is not installed (Debian: apt-get install spin); the SPIN tests will be skipped", flush=True)


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("run", "test"):
        print(__doc__)
        return 2
    setup()
    if argv[0] == "run":
        return sh(BIN / "swarmrt", "paper", *argv[1:], check=False)
    ensure_spin()
    checks: tuple[tuple[str | Path, ...], ...] = (
        (BIN / "ruff", "check", "."),
        (BIN / "mypy",),
        (BIN / "python", "-m", "pytest", "-q", *argv[1:]),
        (BIN / "python", "tools/verify_designs.py"),
    )
    for cmd in checks:
        code = sh(*cmd, check=False)
        if code:
            return code
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
