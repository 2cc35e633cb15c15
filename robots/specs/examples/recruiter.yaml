# A unique one-shot role, the paper's shape: a forager that spots prey decides to
# recruit, calls every idle forager and hunts with them.  The race: two foragers
# spot prey at once and both decide to recruit, two recruiters calling the swarm.
# The role ends with the call (the recruiter hunts with the others), so consensus
# on the decision, with the call as the winner's result, is enough.
name: recruiter
robots: 3
initial: foraging
states: [foraging, spotted, recruiting, hunting]
channels: {call: broadcast}
transitions:
  - {from: foraging, event: spot_prey, to: spotted}
  - {from: spotted, event: recruit, to: recruiting}
  - {from: spotted, event: lose_track, to: foraging}
  - {from: recruiting, send: call, to: hunting}
  - {from: foraging, receive: call, to: hunting}
  - {from: hunting, event: caught, to: foraging}
invariants:
  - {name: one-recruiter, at_most: 1, of: [recruiting]}
progress: [caught]
