name: two-chargers-corrected
robots: 3
initial: working
states: [working, low, consensus, plugging, awaiting_plugged, charging, unplugging, queued]
channels: {plugged: broadcast, unplugged: broadcast, sync: broadcast}
transitions:
  - {from: working, event: battery_low, to: low}            # b : internal
  - {from: low, event: plug, to: consensus}                 # p : internal; the robot becomes a candidate in the queue
  - {from: plugging, send: plugged, to: charging}           # c!p : the leader sends the plugged and holds the round until it sends unplugged
  - {from: charging, event: full, to: unplugging}           # f : internal
  - {from: unplugging, send: unplugged, to: working}        # unplugged!u : the leader releases the round; every other robot receives
  - {from: queued, receive: unplugged, to: working}         # unplugged?u : the leader's release arrives
  - {from: consensus, send: sync, to: plugging}             # s!s : the head of the queue syncs and leads
  - {from: consensus, receive: sync, to: awaiting_plugged}  # s?s : a lower candidate yields and follows
  - {from: working, receive: sync, to: awaiting_plugged}    # s?s : joins the round as a follower
  - {from: low, receive: sync, to: awaiting_plugged}        # s?s : joins the round as a follower
  - {from: awaiting_plugged, receive: plugged, to: queued}  # c?p : the leader's plugged arrives
invariants:
  - {name: two-pads, at_most: 2, of: [plugging, charging]}
progress: [full]
# Consensus on the circular priority queue (Alg. 2): a robot that fires the trigger is a
# candidate; the head of the queue syncs and becomes the winner, every other robot follows
# and waits for the winner's message on the path channel; the head moves on with it.
# Held rounds: the round lasts until the winner sends unplugged, which every follower
# waits for where the path led it; a robot that restarts learns from the swarm what is held.
consensus: {trigger: plug, state: consensus, sync: sync, winner: plugging, follower: awaiting_plugged, path: plugged, release: unplugged}
