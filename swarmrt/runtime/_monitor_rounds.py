"""The monitor's rounds and consensus: each robot's view of the circular queue, and each round's master.

For specs with a consensus block: one robot enters the winner state per round (``two-masters``);
a follower takes the path its round's master sent (``foreign-path``; ``unconfirmed-path`` when
that path never shows up within the grace period); a robot's round never decreases
(``queue-regression``); and every round below one a robot reports had a master that sent its
path within the grace period (``round-without-master``).  :mod:`swarmrt.runtime.monitor` says
how rounds are judged across a restart.  Part of :class:`swarmrt.runtime.monitor.Monitor`.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass

from swarmrt.core.spec import Spec
from swarmrt.runtime._monitor_records import (
    BOOT,
    PSEUDO,
    RESYNC,
    Event,
    Findings,
    fmt_hlc,
    ms,
    same,
    short,
)

__all__ = ["PathCheck", "RoundCheck", "Rounds"]


@dataclass
class PathCheck:
    """A path receive (``event``) whose round's master or path was not known when it was applied."""

    event: Event
    done: bool = False  # judged already (its path showed up, or the check expired)


@dataclass
class RoundCheck:
    """A robot reported ``round`` (at ``event``) while an earlier round had no master's path yet."""

    round: int
    event: Event


class Rounds:
    """Rounds and consensus of ``spec``'s swarm of ``robots``; findings go to ``findings``.

    A check that has to wait for the grace period ``grace_ns`` is handed to ``schedule``, with
    its deadline (HLC wall ns), to be run (:meth:`expire_path_check`, :meth:`run_round_check`)
    after every transition stamped up to it.
    """

    def __init__(
        self,
        spec: Spec,
        robots: int,
        findings: Findings,
        grace_ns: int,
        schedule: Callable[[int, PathCheck | RoundCheck], None],
    ) -> None:
        self.cons = spec.consensus
        self._findings = findings
        self._grace_ns = grace_ns
        self._schedule = schedule
        self._channel = spec.consensus.path if spec.consensus else "path"  # the spec's word, in verdict texts
        self._round: list[int | None] = [None] * robots  # last round of the current incarnation
        self._before: list[int | None] = [None] * robots  # last round reached by earlier incarnations
        self._winners: dict[int, int] = {}  # round -> first robot to enter the winner state
        self._flagged_masters: set[tuple[int, int]] = set()
        self._paths: dict[int, tuple[int, Hashable]] = {}  # round -> (master, path) of the first path send
        self._max_completed = -1
        self._pending_paths: dict[int, list[PathCheck]] = {}
        self._round_checks: set[int] = set()  # rounds already under a round-without-master check
        self._excused_below = 0  # rounds below this one were reported missing already
        self._finding_states = frozenset(s for inv in spec.invariants for s in inv.of)
        self._episodes_done = 0  # completed path-finding episodes (specs without consensus)

    # ------------------------------------------------------------------ views

    def swarm_round(self) -> int:
        """The swarm's round: one past the highest completed (-1 without consensus)."""
        return self._max_completed + 1 if self.cons is not None else -1

    def round_or(self, robot: int) -> int:
        """The round ``robot`` last reported in this incarnation (-1: none)."""
        r = self._round[robot]
        return r if r is not None else -1

    def completed(self) -> int:
        """How many rounds had a master's path (without consensus: how many path-finding episodes ended)."""
        return len(self._paths) if self.cons is not None else self._episodes_done

    def masters(self) -> dict[int, int]:
        """Each round's master, by round: the first to enter the winner state, else its path's sender."""
        masters = dict(self._winners)
        for r, (m, _p) in self._paths.items():
            masters.setdefault(r, m)
        return {r: masters[r] for r in sorted(masters)}

    # ------------------------------------------------------------------ the queue's view

    def episode(self, e: Event) -> None:
        """Count the path-finding episode that transition ``e`` (not a pseudo one) ends, if it ends one."""
        if e.src in self._finding_states and e.dst != e.src:
            self._episodes_done += 1

    def new_incarnation(self, r: int) -> None:
        """Robot ``r`` restarted: its round so far counts as reached before the restart."""
        last = self._round[r]
        if last is not None:
            before = self._before[r]
            self._before[r] = last if before is None else max(before, last)
        self._round[r] = None

    def check_round(self, e: Event) -> None:
        """Report a robot's round going back at event ``e``."""
        r = e.robot
        if e.label == BOOT:  # the durable round may lag the rounds completed as a follower
            self._round[r] = e.round
            return
        base = self._round[r]
        what = "in this incarnation"
        if e.label == RESYNC:
            before = self._before[r]
            if before is not None and (base is None or before > base):
                base, what = before, "before it restarted"
            self._before[r] = None
        if base is not None and e.round < base:
            self._findings.emit(
                "queue-regression",
                f"robot {r}: round went back from {base} ({what}) to {e.round} at {e.label} (hlc {fmt_hlc(e.hlc)})",
                (r,),
                e.round,
                e.hlc,
            )
        self._round[r] = e.round

    def check_consensus(self, e: Event) -> None:
        """Judge event ``e`` against its round's master and path, and schedule the checks that must wait."""
        cons = self.cons
        assert cons is not None
        r, rnd = e.robot, e.round
        if e.label not in PSEUDO and e.dst == cons.winner and e.src != cons.winner:
            self._master_claim(r, rnd, e.hlc, f"entered {cons.winner}")
        if e.label == f"{cons.path}!":
            self._path_sent(e)
        elif e.label == f"{cons.path}?":
            self._path_taken(e)
        # not on boot: a restarted robot's clock starts afresh, so its boot may be stamped before the very path
        # it learnt its round from (a peer's clock may run ahead); its resync, after hearing peers, is checked
        if e.label != BOOT and rnd > self._complete_prefix() and rnd not in self._round_checks:
            self._round_checks.add(rnd)
            self._schedule(e.hlc[0] + self._grace_ns, RoundCheck(rnd, e))

    def _master_claim(self, r: int, rnd: int, at: tuple[int, int], how: str) -> None:
        first = self._winners.setdefault(rnd, r)
        if first == r or (rnd, r) in self._flagged_masters:
            return
        self._flagged_masters.add((rnd, r))
        self._findings.emit(
            "two-masters",
            f"round {rnd}: robot {r} {how} while robot {first} is already its master (hlc {fmt_hlc(at)})",
            (first, r),
            rnd,
            at,
        )

    def _path_sent(self, e: Event) -> None:
        rnd = e.round
        self._master_claim(e.robot, rnd, e.hlc, f"sent a {self._channel}")
        if rnd in self._paths:
            return
        self._paths[rnd] = (e.robot, e.path)
        self._max_completed = max(self._max_completed, rnd)
        for check in self._pending_paths.pop(rnd, []):
            check.done = True
            self._judge_path(check.event)

    def _path_taken(self, e: Event) -> None:
        rnd = e.round
        known = self._paths.get(rnd)
        master = known[0] if known is not None else self._winners.get(rnd)
        if known is not None or (master is not None and e.master != master):
            self._judge_path(e)
            return
        check = PathCheck(e)
        self._pending_paths.setdefault(rnd, []).append(check)
        self._schedule(e.hlc[0] + self._grace_ns, check)

    def _judge_path(self, e: Event) -> None:
        rnd = e.round
        known = self._paths.get(rnd)
        master = known[0] if known is not None else self._winners.get(rnd)
        if master is not None and e.master != master:
            why = f"follows robot {e.master}, but round {rnd}'s master is robot {master}"
        elif known is not None and not same(e.path, known[1]):
            why = f"took {self._channel} {short(e.path)}, but master {known[0]} sent {short(known[1])}"
        else:
            return
        robots = tuple(sorted({e.robot, e.master} | ({master} if master is not None and master >= 0 else set())))
        self._findings.emit(
            "foreign-path", f"round {rnd}: robot {e.robot} {why} (hlc {fmt_hlc(e.hlc)})", robots, rnd, e.hlc
        )

    def expire_path_check(self, check: PathCheck) -> None:
        """The grace period of ``check`` is over: report its path unconfirmed if it is still pending."""
        if check.done:
            return
        check.done = True
        e = check.event
        pending = self._pending_paths.get(e.round, [])
        if check in pending:
            pending.remove(check)
        self._findings.emit(
            "unconfirmed-path",
            f"round {e.round}: robot {e.robot} follows robot {e.master}'s {self._channel}, but no master's "
            f"{self._channel} of that round "
            f"was seen within {ms(self._grace_ns):.0f} ms (hlc {fmt_hlc(e.hlc)})",
            (e.robot,),
            e.round,
            e.hlc,
        )

    def _complete_prefix(self) -> int:
        """The lowest round that has no master's path yet (or was not reported missing already)."""
        q = self._excused_below
        while q in self._paths:
            q += 1
        self._excused_below = q  # rounds below are complete: nothing to recheck there
        return q

    def run_round_check(self, check: RoundCheck) -> None:
        """The grace period of ``check`` is over: report the rounds below it that still have no master's path."""
        self._round_checks.discard(check.round)
        lo = self._complete_prefix()
        hi = check.round
        if hi <= lo:
            return
        missing = [q for q in range(lo, min(hi, lo + 6)) if q not in self._paths]
        n_missing = (hi - lo) - sum(1 for q in self._paths if lo <= q < hi)
        self._excused_below = hi
        if n_missing <= 0:
            return
        e = check.event
        shown = ", ".join(str(q) for q in missing[:5]) + (", ..." if n_missing > 5 else "")
        self._findings.emit(
            "round-without-master",
            f"robot {e.robot} reports round {hi}, but round(s) {shown} had no master's {self._channel} within "
            f"{ms(self._grace_ns):.0f} ms (hlc {fmt_hlc(e.hlc)})",
            (e.robot,),
            missing[0] if missing else lo,
            e.hlc,
        )
