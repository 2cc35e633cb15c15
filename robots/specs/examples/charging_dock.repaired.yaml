name: charging-dock-corrected
robots: 3
initial: working
states: [working, low, consensus, claimed, awaiting_taken, charging, leaving, waiting]
channels: {taken: broadcast, free: broadcast, sync: broadcast}
transitions:
  - {from: working, event: battery_low, to: low}          # b : internal
  - {from: low, event: claim, to: consensus}              # cl : internal; the robot becomes a candidate in the queue
  - {from: claimed, send: taken, to: charging}            # c!t : the leader sends the taken and holds the round until it sends free
  - {from: charging, event: charged, to: leaving}         # ch : internal
  - {from: leaving, send: free, to: working}              # free!f : the leader releases the round; every other robot receives
  - {from: waiting, receive: free, to: working}           # free?f : the leader's release arrives
  - {from: consensus, send: sync, to: claimed}            # s!s : the head of the queue syncs and leads
  - {from: consensus, receive: sync, to: awaiting_taken}  # s?s : a lower candidate yields and follows
  - {from: working, receive: sync, to: awaiting_taken}    # s?s : joins the round as a follower
  - {from: low, receive: sync, to: awaiting_taken}        # s?s : joins the round as a follower
  - {from: awaiting_taken, receive: taken, to: waiting}   # c?t : the leader's taken arrives
invariants:
  - {name: one-at-the-dock, at_most: 1, of: [claimed, charging]}
progress: [charged]
# Consensus on the circular priority queue (Alg. 2): a robot that fires the trigger is a
# candidate; the head of the queue syncs and becomes the winner, every other robot follows
# and waits for the winner's message on the path channel; the head moves on with it.
# Held rounds: the round lasts until the winner sends free, which every follower
# waits for where the path led it; a robot that restarts learns from the swarm what is held.
consensus: {trigger: claim, state: consensus, sync: sync, winner: claimed, follower: awaiting_taken, path: taken, release: free}
