# An exclusive resource held for a while: one charging dock.  A robot whose battery
# runs low claims the dock, announces it has it, charges, and announces when it leaves.
# The race: two robots with low batteries claim the dock at once, and both are in
# {claimed, charging} together.  The illegal states extend past the decision: the
# winner stays at the dock after it announces, so consensus must guard the whole stay,
# until the holder's "free" is seen.
name: charging-dock
robots: 3
initial: working
states: [working, low, claimed, charging, leaving, waiting]
channels: {taken: broadcast, free: broadcast}
transitions:
  - {from: working, event: battery_low, to: low}
  - {from: low, event: claim, to: claimed}
  - {from: claimed, send: taken, to: charging}
  - {from: charging, event: charged, to: leaving}
  - {from: leaving, send: free, to: working}
  - {from: working, receive: taken, to: waiting}
  - {from: low, receive: taken, to: waiting}
  - {from: waiting, receive: free, to: working}
invariants:
  - {name: one-at-the-dock, at_most: 1, of: [claimed, charging]}
progress: [charged]
