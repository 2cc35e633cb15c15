"""The deterministic simulator: the real robot, consensus and supervisor code on virtual time.

* ``localswarm``  -- a whole swarm in one process on the in-memory bus and a virtual clock.
* ``engine``      -- the discrete-event simulator (``Sim``, ``SimResult``), optionally with the pymunk world.
* ``scenario``    -- fault scenarios: timelines of faults, a seeded nemesis, checks.
* ``scenario_story`` -- what a scenario run tells as it goes: swarm-relative times, the heal, the recovery.
* ``fuzz``        -- nemesis fuzzing with shrinking; ``fuzz_runner`` is ``swarmrt fuzz``.

Depends on :mod:`swarmrt.core`, :mod:`swarmrt.wire` and :mod:`swarmrt.runtime`.
"""
