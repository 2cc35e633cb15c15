# A unicast result channel: the robot that finds a job hands it to exactly one
# helper, on a unicast channel, and works on it with that helper.  The race: two
# robots find the job at once and both become its leader.  Consensus needs every
# other robot to hear the winner's result, and a unicast message reaches one robot:
# repair refuses and names the channel (make the result a broadcast, as in
# recruiter.yaml, to have it repaired).
name: unicast-result
robots: 3
initial: idle
states: [idle, found, leading, helping]
channels: {job: unicast}
transitions:
  - {from: idle, event: find, to: found}
  - {from: found, event: take, to: leading}
  - {from: found, event: drop, to: idle}
  - {from: leading, send: job, to: helping}
  - {from: idle, receive: job, to: helping}
  - {from: helping, event: done, to: idle}
invariants:
  - {name: one-leader, at_most: 1, of: [leading]}
progress: [done]
