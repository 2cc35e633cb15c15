# Illegal states entered by a receive: a robot that spots a crate leads the lift,
# calls the others and waits; the first helper to arrive tells it so (unicast) and
# both lift.  A lift takes exactly two robots.  The race: two robots spot the crate
# and both lead; each gets a helper, and four robots lift at once.  The leaders
# enter {lifting} by a receive (the helper's "arrived"): Alg. 1 takes their last
# internal event before it, lead, as the trigger.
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
