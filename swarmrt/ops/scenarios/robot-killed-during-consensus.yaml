name: robot-killed-during-consensus
about: >
  A robot crashes (SIGKILL) the moment it becomes a candidate of a round, twice, and each time
  comes back 3 s later from its durable record. The others must still agree on one master per
  round, and the returning robot must re-synchronise its view of the queue.
swarm: {spec: robots/specs/paper_corrected.yaml, robots: 3, substrate: physical, duration: 32, seed: 11}
steps:
  - {id: kill-candidate, at: 2, when: {enters: consensus}, do: kill, robot: $robot, for: 3}
  - {id: kill-candidate-again, at: 14, when: {enters: consensus}, do: kill, robot: $robot, for: 3}
checks: {live_within_s: 15, min_rounds: 2}
