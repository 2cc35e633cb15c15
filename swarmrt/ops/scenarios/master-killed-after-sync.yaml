name: master-killed-after-sync
about: >
  The winner of a round crashes right after it sent SYNC (when it enters path_finding), before it
  sends the path. The round has one master; the followers wait for it, and it completes when the
  master returns 3 s later and relays its path from its durable record.
swarm: {spec: robots/specs/paper_corrected.yaml, robots: 3, substrate: physical, duration: 30, seed: 12}
steps:
  - {id: kill-master, at: 2, when: {enters: path_finding}, do: kill, robot: $robot, for: 3}
checks: {live_within_s: 15, min_rounds: 2}
