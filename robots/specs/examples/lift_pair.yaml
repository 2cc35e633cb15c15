# Illegal states entered by a receive: a robot that spots a crate leads the lift,
# calls the others and waits; the first helper to arrive tells it so (unicast) and
# both lift.  A lift takes exactly two robots.  The race: two robots spot the crate
# and both lead; each gets a helper, and four robots lift at once.  The leaders
# enter {lifting} by a receive (the helper's "arrived") and the helpers by a send,
# each right after a communication (the leader's own call, the helper's receipt of
# it): no robot fired an internal event since its last communication, so there is
# no trigger (Alg. 1 counts only the internal events since a robot's last
# communication) and repair refuses, naming the invariant.  The design has a flaw
# besides the race, too: a leader whose helpers gave up (too_late) waits in
# waiting_helper until another robot arrives, and none may ever come.
name: lift-pair
robots: 4
initial: idle
states: [idle, spotted, leading, waiting_helper, coming, lifting]
channels: {call: broadcast, arrived: unicast}
transitions:
  - {from: idle, event: spot, to: spotted}
  - {from: spotted, event: lead, to: leading}
  - {from: spotted, event: lose_sight, to: idle}
  - {from: leading, send: call, to: waiting_helper}
  - {from: idle, receive: call, to: coming}
  - {from: spotted, receive: call, to: coming}
  - {from: coming, send: arrived, to: lifting}
  - {from: coming, event: too_late, to: idle}
  - {from: waiting_helper, receive: arrived, to: lifting}
  - {from: lifting, event: set_down, to: idle}
  - {from: leading, receive: call, to: leading}
  - {from: waiting_helper, receive: call, to: waiting_helper}
  - {from: coming, receive: call, to: coming}
  - {from: lifting, receive: call, to: lifting}
invariants:
  - {name: two-lifters, at_most: 2, of: [lifting]}
progress: [set_down]
