"""``python -m robots --id N --spec SPEC ...``: one robot process (see :mod:`robots.process`)."""

import os
import signal
import sys


def _early(signum: int, _frame: object) -> None:
    """A stop signal while the interpreter still imports: end at once and quietly (exit 128 + the signal).

    Nothing is open yet, so there is nothing to clean up; and raising SystemExit here could land in
    the middle of importing Zenoh's native module, whose half-started runtime can then hang the
    interpreter's shutdown.  ``os._exit`` ends the process without that shutdown.
    """
    os._exit(128 + signum)


for _sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
    signal.signal(_sig, _early)

from robots.process import main  # noqa: E402 - after the handlers: importing Zenoh takes a while

sys.exit(main(sys.argv[1:]))
