name: frozen-robot
about: >
  Robot 1 freezes (SIGSTOP) for 5 s -- it holds its links open and answers nothing until its
  lease runs out, then it is seen down -- and continues (SIGCONT) as if nothing happened.
swarm: {spec: robots/specs/paper_corrected.yaml, robots: 3, substrate: physical, duration: 28, seed: 15}
steps:
  - {id: freeze, at: 6, do: stop, robot: 1, for: 5}
checks: {live_within_s: 12, min_rounds: 2}
