"""The wire: the one versioned message envelope of swarmrt, sealed with HMAC-SHA256 and strictly decoded.

Every byte string a swarm process puts on the bus is a *frame*::

    frame   = mac (32 bytes) + payload                       at most MAX_FRAME = 65536 bytes
    mac     = HMAC-SHA256(key, b"swarmrt/1" + payload)
    payload = msgpack [VERSION, swarm, sender, receiver, kind, round, epoch, seq, hlc.wall, hlc.logical, body]

========  ====================================================================================
field     meaning
========  ====================================================================================
VERSION   1 (this format)
swarm     the swarm id: 1..64 characters of ``[A-Za-z0-9_-]``
sender    a robot ``0..robots-1``, :data:`SUPERVISOR` (-2) or :data:`OPERATOR` (-3)
receiver  a robot, :data:`BROADCAST` (-1), :data:`SUPERVISOR` or :data:`OPERATOR`
kind      a :class:`swarmrt.core.consensus.Kind`
round     the sender's consensus round; -1 when there is none
epoch     the sender's incarnation (u64, grows across restarts, e.g. its boot time in ns)
seq       a per-(sender, epoch) counter: 1, 2, 3, ...
hlc       the sender's hybrid logical timestamp (:class:`swarmrt.core.hlc.Hlc`), two non-negative int64
body      a map whose schema depends on ``kind`` (below)
========  ====================================================================================

Who may send what (anything else is ``bad-sender`` / ``bad-receiver``):

* consensus kinds and ``PLAIN``: robot -> robot or ``BROADCAST``;
* ``TRANSITION``, ``CLOCK`` and ``STATS``: robot -> ``SUPERVISOR`` or ``BROADCAST``;
* ``VERDICT``: ``SUPERVISOR`` -> anyone;
* ``FAULT``: ``OPERATOR`` or ``SUPERVISOR`` -> anyone.

Bodies are strict: exactly the listed keys, each of exactly the listed type
(a bool is not an int, a float is not an int), sizes bounded.  ``PATHVALUE`` is
nil, bool, int64, finite float, str (<= 256 chars) or an array of PATHVALUE, at
most 4 arrays deep and at most 4096 scalars in all.  Ints are int64; the ones
below that name a robot, a round or a ballot part may use -1 for "none".

* consensus kinds (SYNC .. STATUS):
  ``ballot: [int, int]``, ``master: int``, ``path: PATHVALUE``, ``extra_ballot: [int, int]``,
  ``last_round: int``, ``last_master: int``, ``restarted: bool``;
* ``PLAIN``: ``channel: str (1..64)``, ``data: PATHVALUE``;
* ``TRANSITION``: ``src, dst, label: str (1..64)``, ``master: int``, ``path: PATHVALUE``,
  ``restarts: int >= 0``, ``step: int >= 0``;
* ``CLOCK`` (on the robot's state key, while it has no transition to publish): ``restarts: int >= 0``,
  ``step: int >= 0``: the robot's incarnation and its transitions so far.  Its HLC is a watermark:
  every transition stamped before it has been published, so the supervisor need wait no longer for them;
* ``VERDICT``: ``verdict: str (1..64)``, ``text: str (<= 2048)``, ``robots: [int >= 0] (<= 1000)``,
  ``round: int``, ``start: [wall, logical]``, ``end: [wall, logical] | nil``;
* ``FAULT``: ``action: str (1..64)``, ``args: {str (1..64): nil|bool|int|float|str (<= 1024)}`` (<= 32);
* ``STATS`` (a robot's heartbeat, about once a second): ``state: str (1..64)``, ``restarts: int >= 0``,
  ``step: int >= 0``, ``sent, received, rejected: int >= 0``, ``skew_ms: float``,
  ``links: [[src: int >= 0, delivered: int >= 0, lost: int >= 0, faulted: int >= 0, delay_ms: float >= 0]]``
  (<= 1000; per sender, counted since the robot started; ``delay_ms`` is the mean emulated delay),
  ``faults: [[id: str (1..64), text: str (<= 1024), left_s: float >= 0 | nil]]`` (<= 32; the faults in force).

Every array decodes as a tuple, so decoded paths are hashable.

:class:`Opener` checks a frame in this order and raises :class:`Rejected` with
the first reason that applies (:data:`REASONS`):

``oversize``          longer than MAX_FRAME
``short``             no payload after the 32-byte MAC
``bad-mac``           the MAC does not match (checked before any parsing of the payload)
``malformed``         not bounded msgpack, not an 11-element array, a field of the wrong type or range
``bad-version``       the first element is an int other than VERSION
``wrong-swarm``       another swarm's message
``bad-sender``        not a known sender, or not one that may send this kind
``bad-receiver``      not a known receiver, or not one that may receive this kind
``unknown-kind``      not a :class:`~swarmrt.core.consensus.Kind`
``bad-body``          the body does not fit the kind's schema
``stale-epoch``       an epoch below the highest seen from that sender (a previous incarnation)
``replay``            a seq already seen in the sender's epoch, or older than the replay window, or an
                      HLC wall below the receiver's floor (the frame may predate its incarnation)
``future-timestamp``  the HLC wall is more than ``max_skew_ns`` ahead of the receiver's clock

Only a frame that passed every check is recorded in the replay window, so a
rejected frame never changes what is accepted later.  A higher epoch starts a
fresh window for that sender (it restarted).  :class:`Sealer` validates its own
input with the same rules and raises :class:`ValueError` naming the key path,
so it never emits a frame that a peer rejects as malformed.

**Across the receiver's own restart.**  The windows live in memory: a restarted
receiver knows no seq it accepted before.  Persisting them would cost a durable
write per frame; instead a receiver keeps one number durable, its *horizon*
``H``, and :meth:`Opener.resume` gives a new incarnation the rule:

* invariant: every frame any earlier incarnation accepted had an HLC wall ``< H``.
  It holds because a frame whose wall is ``>= H`` is accepted only after the
  ``reserve`` callback has made ``H' = wall + lease`` durable (it returns only
  then); so one durable write per ``lease`` of HLC time, not one per frame;
* rule: a new incarnation rejects (``replay``) every frame whose wall is
  ``< floor``, with ``floor >= H`` as loaded from the durable record.

So no frame accepted before a crash is accepted again after it, whatever the
clocks did: the wall is under the MAC, and the invariant is about the walls
themselves, not about time.  What the rule cannot refuse is a frame that no
earlier incarnation accepted (lost to it, or sent while it was down), with a
wall ``>= floor``: to the receiver that is a message delayed in the network, a
run the checker explores with pools (see :mod:`swarmrt.verify.asyncsem`).  The robot
also raises the floor to its boot time minus ``max_skew_ns``, which refuses such
delayed frames when they are older than any honest peer's clock can be, under
the same skew bound that ``future-timestamp`` assumes the other way.  The cost
is liveness, not safety: an honest frame stamped ``< floor`` is lost, as the
network may lose it, and the peer retransmits.  The floor is at most ``lease``
past the latest stamp accepted before the crash, so honest clocks pass it that
long after the crash (longer only if that stamp was ahead of time, by at most
``max_skew_ns``), and the time a new robot process takes to start counts
towards it.

The modules (all private; this package names the API):

* ``_envelope``  -- the frame's constants, :class:`Envelope` and :class:`Rejected`;
* ``_schema``    -- validation: the reference checks of every field and body, who may send and receive what;
* ``_fast``      -- fast checks: a short cut through the reference for the kinds on a consensus round's path;
* ``_consensus`` -- consensus helpers: a :class:`~swarmrt.core.consensus.Msg` as a body, and back;
* ``_sealing``   -- sealing (:class:`Sealer`, :func:`mac_template`);
* ``_opening``   -- opening (:class:`Opener`, and :func:`unseal` shared with the world's messages);
* ``_keys``      -- the swarm key (:func:`generate_key`, :func:`load_key`, :func:`write_key`).

Depends on :mod:`swarmrt.core` only.
"""

from __future__ import annotations

from swarmrt.wire._consensus import consensus_body, to_consensus
from swarmrt.wire._envelope import (
    BROADCAST,
    CONSENSUS_KINDS,
    MAC_BYTES,
    MAX_FRAME,
    OPERATOR,
    PATH_LEAVES_MAX,
    REASONS,
    SUPERVISOR,
    VERSION,
    Envelope,
    Rejected,
)
from swarmrt.wire._keys import KEY_BYTES, KEY_ENV, generate_key, load_key, write_key
from swarmrt.wire._opening import Decoded, Opener, no_ext, strict_pairs, unseal
from swarmrt.wire._schema import SchemaError, check_int, short_repr
from swarmrt.wire._sealing import Sealer, mac_template

__all__ = [
    "BROADCAST",
    "CONSENSUS_KINDS",
    "KEY_BYTES",
    "KEY_ENV",
    "MAC_BYTES",
    "MAX_FRAME",
    "OPERATOR",
    "PATH_LEAVES_MAX",
    "REASONS",
    "SUPERVISOR",
    "VERSION",
    "Decoded",
    "Envelope",
    "Opener",
    "Rejected",
    "SchemaError",
    "Sealer",
    "check_int",
    "consensus_body",
    "generate_key",
    "load_key",
    "mac_template",
    "no_ext",
    "short_repr",
    "strict_pairs",
    "to_consensus",
    "unseal",
    "write_key",
]
