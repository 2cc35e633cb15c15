# Two racing events in sequence, and seven states: a robot approaches a crate (it
# may give up and go back), grabs it, tells the others it has it, carries it, puts
# it down and tells the others the crate is free again.  Both events race: two
# robots approach at once, and both grab.  Only the second, grab, enters the
# illegal states: repair puts consensus there (the approach leads into legal states
# only), and holds the round while the winner carries, until its "dropped".
name: crate-sequence
robots: 3
initial: roaming
states: [roaming, near, grabbing, carrying, putting_down, standing_by, done]
channels: {mine: broadcast, dropped: broadcast}
transitions:
  - {from: roaming, event: approach, to: near}
  - {from: near, event: give_up, to: roaming}
  - {from: near, event: grab, to: grabbing}
  - {from: grabbing, send: mine, to: carrying}
  - {from: carrying, event: arrive, to: putting_down}
  - {from: putting_down, send: dropped, to: done}
  - {from: done, event: rest, to: roaming}
  - {from: roaming, receive: mine, to: standing_by}
  - {from: near, receive: mine, to: standing_by}
  - {from: standing_by, receive: dropped, to: roaming}
invariants:
  - {name: one-carrier, at_most: 1, of: [grabbing, carrying]}
progress: [arrive]
