"""The pure core: what a robot is and does, with no I/O.

* ``errors``    -- the exception root ``SwarmError`` and its subclasses.
* ``spec``      -- the spec contract: one robot FSM in YAML, loaded into frozen values (``load_spec``, ``Spec``).
* ``consensus`` -- consensus on the circular priority queue: the sans-IO protocol core (``Core``, ``Msg``, ``Durable``);
  its values and the layers of ``Core`` are in ``_consensus_values``, ``_consensus_ballots``, ``_consensus_rounds``.
* ``variants``  -- the deliberately broken protocols (``Variant``): where each deviates from the correct one.
* ``executor``  -- one robot as a value: its FSM state plus its consensus core; what every engine runs.
* ``clock``     -- the clock port (``now``, ``call_later``) and its wall-clock and virtual adapters.
* ``hlc``       -- hybrid logical clocks.
* ``transport`` -- the transport port, the key layout, and the in-memory adapter.
* ``faults``    -- injected network and clock faults as pure values.
* ``ratelog``   -- logging that a flood cannot drown.
* ``heartbeat`` -- a line every so many seconds of a long run of units (seeds, trials), off a terminal too.
* ``units``     -- the units port: independent units of work run somewhere, their results as they come.

Nothing here imports another subpackage of swarmrt.
"""
