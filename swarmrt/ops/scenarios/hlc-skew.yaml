name: hlc-skew
about: >
  Robot 2's clock runs 400 ms ahead and robot 0's 300 ms behind, for 14 s. Hybrid logical clocks
  keep every message after its cause, so the supervisor orders the run correctly and finds no
  illegal meta-state that is not there.
swarm: {spec: robots/specs/paper_corrected.yaml, robots: 3, substrate: physical, duration: 28, seed: 16}
steps:
  - {id: ahead, at: 2, do: skew, robot: 2, ms: 400, for: 14}
  - {id: behind, at: 2, do: skew, robot: 0, ms: -300, for: 14}
checks: {live_within_s: 12, min_rounds: 2}
