# At most 2 of n resources: two charging pads.  A robot with a low battery plugs in,
# announces it, charges and announces when it leaves; a robot that hears the
# announcement waits for the pad to be left, so plugging in concurrently is what
# fills the second pad.  The race: three robots with low batteries plug in at once,
# three on two pads (it shows from k=3 only).  Repair grants the pads by consensus,
# one robot at a time, held until the holder's "unplugged" is seen: more cautious
# than the two pads allow, and safe.
name: two-chargers
robots: 3
initial: working
states: [working, low, plugging, charging, unplugging, queued]
channels: {plugged: broadcast, unplugged: broadcast}
transitions:
  - {from: working, event: battery_low, to: low}
  - {from: low, event: plug, to: plugging}
  - {from: plugging, send: plugged, to: charging}
  - {from: charging, event: full, to: unplugging}
  - {from: unplugging, send: unplugged, to: working}
  - {from: working, receive: plugged, to: queued}
  - {from: low, receive: plugged, to: queued}
  - {from: queued, receive: unplugged, to: working}
invariants:
  - {name: two-pads, at_most: 2, of: [plugging, charging]}
progress: [full]
