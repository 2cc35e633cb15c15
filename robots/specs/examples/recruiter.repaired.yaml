name: recruiter-corrected
robots: 3
initial: foraging
states: [foraging, spotted, consensus, recruiting, awaiting_call, hunting]
channels: {call: broadcast, sync: broadcast}
transitions:
  - {from: foraging, event: spot_prey, to: spotted}      # p : internal
  - {from: spotted, event: recruit, to: consensus}       # r : internal; the robot becomes a candidate in the queue
  - {from: spotted, event: lose_track, to: foraging}     # l : internal
  - {from: recruiting, send: call, to: hunting}          # c!c : the leader sends the call; the queue's head moves on
  - {from: hunting, event: caught, to: foraging}         # ca : internal
  - {from: consensus, send: sync, to: recruiting}        # s!s : the head of the queue syncs and leads
  - {from: consensus, receive: sync, to: awaiting_call}  # s?s : a lower candidate yields and follows
  - {from: foraging, receive: sync, to: awaiting_call}   # s?s : joins the round as a follower
  - {from: awaiting_call, receive: call, to: hunting}    # c?c : the leader's call arrives
invariants:
  - {name: one-recruiter, at_most: 1, of: [recruiting]}
progress: [caught]
# Consensus on the circular priority queue (Alg. 2): a robot that fires the trigger is a
# candidate; the head of the queue syncs and becomes the winner, every other robot follows
# and waits for the winner's message on the path channel; the head moves on with it.
consensus: {trigger: recruit, state: consensus, sync: sync, winner: recruiting, follower: awaiting_call, path: call}
