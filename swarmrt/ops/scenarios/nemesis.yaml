name: nemesis
about: >
  A seeded random nemesis in the manner of Jepsen: loss, delay, duplication, reordering,
  partitions, crashes, freezes and clock skew, one after another for 24 s, each healed after at
  most 4 s; then the network is fair again and rounds must go on. --seed changes the swarm, the
  nemesis seed below changes the schedule.
swarm: {spec: robots/specs/paper_corrected.yaml, robots: 3, substrate: physical, duration: 42, seed: 17}
nemesis: {seed: 1, start: 3, until: 27, gap: [1, 3], max_for: 4}
checks: {live_within_s: 14, min_rounds: 2}
