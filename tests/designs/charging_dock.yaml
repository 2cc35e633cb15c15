name: charging-dock
description: A robot whose battery runs low claims the one dock, announces it, charges, and announces when it leaves.
robots: 3
initial: working
states: [working, low_battery, claiming, charging, dock_busy, leaving]
channels: {dock: broadcast, free: broadcast}
transitions:
  - {from: working, event: battery_low, to: low_battery}
  - {from: low_battery, event: claim, to: claiming}
  - {from: claiming, send: dock, to: charging}
  - {from: working, receive: dock, to: dock_busy}
  - {from: low_battery, receive: dock, to: dock_busy}
  - {from: charging, event: charged, to: leaving}
  - {from: leaving, send: free, to: working}
  - {from: dock_busy, receive: free, to: working}
invariants:
  - {name: one-at-the-dock, at_most: 1, of: [claiming, charging]}
progress: [charged]
