name: loss-bursts
about: >
  Three bursts of 50 % message loss on every link, 3 s each, 6 s apart: consensus retransmits
  through them and never disagrees.
swarm: {spec: robots/specs/paper_corrected.yaml, robots: 3, substrate: physical, duration: 32, seed: 14}
steps:
  - {id: burst, at: 3, do: loss, p: 50%, for: 3, repeat: {every: 6, times: 3}}
checks: {live_within_s: 12, min_rounds: 2}
