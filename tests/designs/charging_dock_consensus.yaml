name: charging-dock-consensus
description: "The charging dock with consensus on claim, as repair wrote it before critical sections: clean under csp, yet a crash lets a second robot claim the dock while the first still charges."
robots: 3
initial: working
states: [working, low_battery, consensus, claiming, awaiting_dock, charging, dock_busy, leaving]
channels: {dock: broadcast, free: broadcast, sync: broadcast}
transitions:
  - {from: working, event: battery_low, to: low_battery}   # b : internal
  - {from: low_battery, event: claim, to: consensus}       # cl : internal; the robot becomes a candidate in the queue
  - {from: claiming, send: dock, to: charging}             # c!d : the leader sends the dock; the queue's head moves on
  - {from: charging, event: charged, to: leaving}          # ch : internal
  - {from: leaving, send: free, to: working}               # free!f : every other robot receives
  - {from: dock_busy, receive: free, to: working}          # free?f : from a broadcast
  - {from: consensus, send: sync, to: claiming}            # s!s : the head of the queue syncs and leads
  - {from: consensus, receive: sync, to: awaiting_dock}    # s?s : a lower candidate yields and follows
  - {from: working, receive: sync, to: awaiting_dock}      # s?s : joins the round as a follower
  - {from: low_battery, receive: sync, to: awaiting_dock}  # s?s : joins the round as a follower
  - {from: awaiting_dock, receive: dock, to: dock_busy}    # c?d : the leader's dock arrives
invariants:
  - {name: one-at-the-dock, at_most: 1, of: [claiming, charging]}
progress: [charged]
# Consensus on the circular priority queue (Alg. 2): a robot that fires the trigger is a
# candidate; the head of the queue syncs and becomes the winner, every other robot follows
# and waits for the winner's message on the path channel; the head moves on with it.
consensus: {trigger: claim, state: consensus, sync: sync, winner: claiming, follower: awaiting_dock, path: dock}
