"""Operators' tools: watching and breaking a running swarm.

* ``dashboard``       -- the dashboard's pure model and rendering; ``dash`` is its live adapter (``swarmrt dash``).
* ``inject``          -- ``swarmrt inject``: faults against a running swarm.
* ``scenario_runner`` -- ``swarmrt scenario FILE``: a swarm, a fault timeline played against it, a judgement.
* ``scenarios/``      -- the shipped fault scenarios (package data).

Depends on :mod:`swarmrt.core`, :mod:`swarmrt.wire`, :mod:`swarmrt.runtime` and :mod:`swarmrt.sim`.
"""
