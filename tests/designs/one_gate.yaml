name: one-gate
description: A robot that reaches the gate opens it and tells the others it passed; two at the gate jam it.
robots: 3
initial: roaming
states: [roaming, at_gate]
channels: {passed: broadcast}
transitions:
  - {from: roaming, event: reach, to: at_gate}
  - {from: at_gate, send: passed, to: roaming}
  - {from: roaming, receive: passed, to: roaming}
invariants:
  - {name: one-at-the-gate, at_most: 1, of: [at_gate]}
progress: [passed]
