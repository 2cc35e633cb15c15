"""``python -m world --robots K ...``: the world server (see :mod:`world.server`)."""

from __future__ import annotations

import sys

from world.server import main

sys.exit(main(sys.argv[1:]))
