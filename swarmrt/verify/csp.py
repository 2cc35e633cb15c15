"""The robot FSM in CSP: equations as the paper prints them, and a CSPm script for FDR4.

Both views are pure functions of a :class:`~swarmrt.core.spec.Spec`; nothing here does I/O.

:func:`csp_equations` -- the paper's notation (Sec. II, Eq. (2))
    Each state is a process.  From one state, the robot's own ``event:`` transitions
    are an internal choice ``⊓``; sends ``c!x`` and receives ``c?x`` are offered to
    the other robots, so the internal group and every communication are combined by
    external choice ``□``.  Events are printed, as in Eq. (2), but a legend line says
    they are internal: hidden (``\\``) in the CSP view.  ``c`` is the channel's name
    and ``x`` the first letter of the spec's channel name (``path!p``, ``path?p``).
    The internal group comes first, then the communications in document order; a
    state with no transitions is ``STOP``.  Top-level alternatives are each put in
    parentheses, inlined bodies as a whole (``→`` binds tighter than ``⊓`` and ``□``).

    *Inlining*: a state gets no equation of its own, and its body is written in
    parentheses where it is entered, iff it is not the initial state, is not named
    in ``process_names``, has exactly one incoming transition, which is an
    ``event:`` from another state, and offers no send or receive itself (a state
    with a communication is a state of the CSP view).  Where such states form a
    cycle, the first one in ``states`` order keeps its equation.  (So ``detection``
    of the paper's flawed design lives inside ``R`` and ``path_finding``, which
    sends, is ``P``, as in Eq. (2).)

    *Names*: ``process_names`` / ``event_names`` / ``channel_names`` override; any
    state left is named, in order initial first then ``states`` order, by the first
    free one of: ``R`` (initial state only: the robot process, as in the paper); the
    first letter of its first ``_``-word; the first letter of each later word; the
    initials of all words; 2, 3, ... leading letters; first letter + 2, 3, ...
    Events are abbreviated the same way in lower case (without the ``R``).

    *Consensus*: with a ``consensus:`` block the candidate state's send of the sync
    is guarded, ``(m & sync!s → P)``, and a legend line says what ``m`` means: the
    robot is at the head of the circular priority queue among the candidates, and
    the queue rotates after each path sent by the winner (the csp semantics of
    :mod:`swarmrt.verify.semantics`).  The follower state is named ``C_s`` after the
    candidate ``C`` and the sync message ``s`` (unless ``process_names`` names it
    or it is the initial state); the guard is ``master``, ``m2``, ... when an
    event or a channel's message is already ``m``.

:func:`to_cspm` -- a script for FDR4 (the encoding is explained in its header; a
    consensus block adds a process QUEUE(h) for the queue, explained there too).
"""

from __future__ import annotations

from swarmrt.verify._csp_equations import csp_equations, inlined_states
from swarmrt.verify._cspm import to_cspm

__all__ = ["csp_equations", "inlined_states", "to_cspm"]
