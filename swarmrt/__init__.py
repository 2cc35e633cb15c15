"""swarmrt: correct-by-design robot swarms.

General layout, lowest floor first; imports only run downward, and a module that imports
zenoh, pymunk, cv2 or rich is an adapter and holds no protocol logic:

* ``core``    -- the pure core: spec, FSM executor, consensus, clocks, HLC, faults, the transport port.
* ``wire``    -- the message envelope: validation, sealing, keys.
* ``verify``  -- the verification engine: csp and async semantics, checkers, cutoff, repair, exports.
* ``runtime`` -- robots and supervisor as processes: node, monitor, substrates, environment, Zenoh, launcher.
* ``sim``     -- the deterministic simulator, fault scenarios and fuzzing.
* ``lab``     -- the paper's experiment and trial campaigns, statistics, figures.
* ``ops``     -- the dashboard, fault injection, the scenario runner.
* ``cli``     -- the ``swarmrt`` command line.

``robots`` (the robot process) and ``world`` (the pymunk world server) sit beside this package.
"""

__version__ = "0.1.0"
