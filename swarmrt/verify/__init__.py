"""The verification engine: composing k robots and searching what they can do.

* ``semantics``  -- csp semantics of k composed robots (concrete and counting systems).
* ``checker``    -- breadth-first search; deadlock, invariant and livelock verdicts, shortest counterexamples.
* ``cutoff``     -- verdicts for every k where a sound argument settles them.
* ``asyncsem``   -- asynchronous, lossy semantics running the real consensus core: links, pools, faults.
* ``asynccheck`` -- verdicts under async semantics and their timelines with messages in flight.
* ``covering``   -- covering search for systems whose message pools only ever help.
* ``shares``     -- a pooled crash search split into one search per way of sharing the crashes out.
* ``repair``     -- Alg. 1 (find the racing event) and Alg. 2 (insert consensus).
* ``csp``        -- the robot's CSP view in the paper's notation; CSPm export for FDR4.
* ``promela``    -- Promela export and a SPIN runner, the independent checker.
* ``timeline``   -- counterexamples as per-robot timelines.
* ``progress``   -- progress lines of a long search.

The private modules hold the parts of the three largest: ``_async_*`` those of ``asyncsem``
(state values, shared steps, links, pools, covering bits, folding, symmetry), ``_repair_*``
those of ``repair`` (Alg. 1, Alg. 2, the YAML writer), ``_csp_equations`` and ``_cspm`` those
of ``csp``; import from the public modules.

Depends on :mod:`swarmrt.core` only.
"""
