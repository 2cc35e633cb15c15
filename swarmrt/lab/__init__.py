"""The laboratory: the paper's experiment and trial campaigns, with their statistics and figures.

* ``designs``         -- where the paper's two designs ship.
* ``paper``           -- the paper's experiment end to end (``swarmrt paper``); ``paper_evidence`` and ``claims``
                         gather what it measured beyond its swarms and judge the paper's claims;
                         ``world_campaign`` runs the mission in the simulator's world, sized by Wilson interval.
* ``campaign``        -- many seeded trials per design x substrate; ``campaign_runner`` is ``swarmrt campaign``.
* ``stats``           -- Table I analogue, incidence with Wilson intervals.
* ``records``         -- dataclass rows to CSV and strict JSON, and back.
* ``plots``           -- the campaign's figures.

Depends on every subpackage below it (core, wire, verify, runtime, sim).
"""
