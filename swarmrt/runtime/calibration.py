"""The abstract environment as the world measured it (``profiles/world_env.yaml``).

``tools/calibrate_env.py`` runs the pymunk world in the simulator and writes,
per substrate, how long a robot takes to find the object (``locate``), to carry
it into the goal (``transported``), how long the world takes between two
objects (``object_gap_ms``) and how many sightings are the target (the
weights), with the command, seeds and commit that produced them.
:func:`calibrated_env` turns that into an :class:`EnvModel`, so a run of the
abstract environment can use timing the world showed instead of the default,
which was a modelling choice.  The default :class:`EnvModel` is left as it was:
changing it would change every seeded run and digest.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from swarmrt.core.errors import SpecError
from swarmrt.runtime.environment import EnvModel

__all__ = ["CALIBRATION", "calibrated_env", "load_calibration"]

CALIBRATION = Path(str(resources.files("swarmrt.runtime") / "profiles" / "world_env.yaml"))


def load_calibration(path: Path | None = None) -> dict[str, Any]:
    """The calibration document (per substrate ``env``, ``search``, ``mission``; and ``source``)."""
    where = path or CALIBRATION
    try:
        doc = yaml.safe_load(where.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as e:
        raise SpecError(f"cannot read the world calibration: {e}", file=str(where)) from None
    if not isinstance(doc, dict) or "source" not in doc:
        raise SpecError("expected a calibration written by tools/calibrate_env.py (with a 'source')", file=str(where))
    return doc


def calibrated_env(substrate: str, path: Path | None = None, speed: float = 1.0) -> EnvModel:
    """The abstract environment with the world's ``locate``, ``transported`` and object gap for ``substrate``."""
    doc = load_calibration(path)
    entry = doc.get(substrate)
    if not isinstance(entry, dict) or not isinstance(entry.get("env"), dict):
        raise SpecError(f"no calibration for substrate {substrate!r}", file=str(path or CALIBRATION))
    env = entry["env"]
    base = EnvModel(speed=speed)
    events = dict(base.events)
    for name in ("locate", "transported"):
        if name in env:
            events[name] = (float(env[name][0]), float(env[name][1]))
    weights = dict(base.weights)
    weights.update({str(k): float(v) for k, v in (env.get("weights") or {}).items()})
    gap = env.get("object_gap_ms")
    return EnvModel(
        events=events,
        weights=weights,
        object_gap_ms=(float(gap[0]), float(gap[1])) if gap else base.object_gap_ms,
        speed=speed,
    )
