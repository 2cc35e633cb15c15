"""``python -m robots --id N --spec SPEC ...``: one robot process (see :mod:`robots.process`)."""

import sys

from robots.process import main

sys.exit(main(sys.argv[1:]))
