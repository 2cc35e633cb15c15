name: crate-sequence-corrected
robots: 3
initial: roaming
states: [roaming, near, consensus, grabbing, awaiting_mine, carrying, putting_down, standing_by, done]
channels: {mine: broadcast, dropped: broadcast, sync: broadcast}
transitions:
  - {from: roaming, event: approach, to: near}             # a : internal
  - {from: near, event: give_up, to: roaming}              # g : internal
  - {from: near, event: grab, to: consensus}               # gr : internal; the robot becomes a candidate in the queue
  - {from: grabbing, send: mine, to: carrying}             # c!m : the leader sends the mine and holds the round until it sends dropped
  - {from: carrying, event: arrive, to: putting_down}      # ar : internal
  - {from: putting_down, send: dropped, to: done}          # dropped!d : the leader releases the round; every other robot receives
  - {from: done, event: rest, to: roaming}                 # r : internal
  - {from: standing_by, receive: dropped, to: roaming}     # dropped?d : the leader's release arrives
  - {from: consensus, send: sync, to: grabbing}            # s!s : the head of the queue syncs and leads
  - {from: consensus, receive: sync, to: awaiting_mine}    # s?s : a lower candidate yields and follows
  - {from: roaming, receive: sync, to: awaiting_mine}      # s?s : joins the round as a follower
  - {from: near, receive: sync, to: awaiting_mine}         # s?s : joins the round as a follower
  - {from: awaiting_mine, receive: mine, to: standing_by}  # c?m : the leader's mine arrives
invariants:
  - {name: one-carrier, at_most: 1, of: [grabbing, carrying]}
progress: [arrive]
# Consensus on the circular priority queue (Alg. 2): a robot that fires the trigger is a
# candidate; the head of the queue syncs and becomes the winner, every other robot follows
# and waits for the winner's message on the path channel; the head moves on with it.
# Held rounds: the round lasts until the winner sends dropped, which every follower
# waits for where the path led it; a robot that restarts learns from the swarm what is held.
consensus: {trigger: grab, state: consensus, sync: sync, winner: grabbing, follower: awaiting_mine, path: mine, release: dropped}
