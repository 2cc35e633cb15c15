"""The runtime: robots, supervisor and their adapters, as real processes.

* ``substrate``       -- the paper's two testbeds as seeded link and timing models (profiles in ``profiles/``).
* ``environment``     -- the abstract environment: a seeded stochastic world for runs without physics.
* ``node``            -- one robot at run time: FSM and consensus driven by a clock and a transport.
* ``durable``         -- a robot's durable record (what survives a crash) and the stores that keep it.
* ``monitor``         -- the supervisor's pure core: judging a running swarm's transitions.
* ``supervisor``      -- the supervisor process over Zenoh.
* ``recording``       -- durable MCAP recordings.
* ``trace``           -- a robot's trace: every input its executor took and every message it sent.
* ``conform``         -- trace validation: a finished run's recordings replayed against the model.
* ``zenoh_transport`` -- the Zenoh adapter of the transport port.
* ``router``, ``certs`` -- a Zenoh router in one process; a private CA and TLS certificates.
* ``launch``          -- ``swarmrt up``: a supervisor and K robot processes, started, watched and stopped.
* ``summary``         -- what a run leaves: ``summary.json`` as a typed record.
* ``run_info``        -- what a run is: ``run.json`` (processes, endpoints, TLS) as a typed record.
* ``judge``           -- the rules that judge a run: safety, liveness, exit codes.
* ``cluster``         -- the Dask adapter of the units port: a local cluster or a running scheduler's workers.

Depends on :mod:`swarmrt.core` and :mod:`swarmrt.wire`.
"""
