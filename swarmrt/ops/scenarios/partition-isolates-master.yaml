name: partition-isolates-master
about: >
  The moment a robot becomes master, a partition cuts it off from the other two for 8 s: it cannot
  send its path, and the majority must not elect a second master for that round. After the heal
  the round completes and rounds go on.
swarm: {spec: robots/specs/paper_corrected.yaml, robots: 3, substrate: physical, duration: 34, seed: 13}
steps:
  - {id: isolate-master, at: 2, when: {enters: path_finding}, do: partition, isolate: $robot, for: 8}
checks: {live_within_s: 15, min_rounds: 2}
