"""``python -m robots --id N --spec SPEC ...``: one robot process (see :mod:`robots.process`)."""

import signal
import sys


def _early(signum: int, _frame: object) -> None:
    """A stop signal while the interpreter still imports: end quietly (no KeyboardInterrupt traceback)."""
    raise SystemExit(128 + signum)


for _sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
    signal.signal(_sig, _early)

from robots.process import main  # noqa: E402 - after the handlers: importing Zenoh takes a while

sys.exit(main(sys.argv[1:]))
