# A flaw that is not a race: a robot that starts a job asks for help and waits for
# an answer that no state ever sends.  Every robot that asks is stuck (a deadlock
# for every k), and no invariant is broken (the design forbids no meeting of
# robots): there is no racing event to put consensus on, so repair refuses and
# says why.
name: not-a-race
robots: 3
initial: idle
states: [idle, working, waiting]
channels: {answer: broadcast}
transitions:
  - {from: idle, event: start, to: working}
  - {from: working, event: finish, to: idle}
  - {from: working, event: ask, to: waiting}
  - {from: waiting, receive: answer, to: idle}
progress: [finish]
