name: flawed-race
about: >
  The paper's flawed design (no consensus) on the physical substrate, with a little delay and
  jitter on the links. Two robots identify the same object within one path-finding time of each
  other (seed 15: 0.87 s in), both become path finders, and the supervisor catches the illegal
  meta-state (exit 1). Run it with --spec robots/specs/paper_corrected.yaml to see the fix hold.
swarm: {spec: robots/specs/paper_flawed.yaml, robots: 3, substrate: physical, duration: 12, seed: 15}
steps:
  - {id: jitter, at: 0.5, do: delay, ms: "5±5", for: 8}
checks: {live_within_s: 10}
