"""Logging that a flood cannot drown: the first few of each kind, then one line per hundred.

A forged-message flood must be counted and logged, but must not turn the log
into the attack's amplifier.  :class:`RateLog` logs the first ``first``
occurrences of each reason and then every ``every``-th, with the running count.
"""

from __future__ import annotations

import logging
from collections import Counter

__all__ = ["RateLog"]


class RateLog:
    """Per-reason counts of warnings, and the rule that decides which of them reach ``logger``.

    ``first`` occurrences of each reason are logged one by one; after that only every ``every``-th,
    with the count so far.
    """

    def __init__(self, logger: logging.Logger, first: int = 10, every: int = 100) -> None:
        self.logger = logger
        self.first = first
        self.every = every
        self.counts: Counter[str] = Counter()

    def warning(self, reason: str, msg: str, *args: object) -> bool:
        """Count one ``reason``; log it if it is among the first or a round hundredth.  True if logged."""
        self.counts[reason] += 1
        n = self.counts[reason]
        if n <= self.first or n % self.every == 0:
            suffix = "" if n <= self.first else f" ({n} so far)"
            self.logger.warning(msg + suffix, *args)
            return True
        return False
