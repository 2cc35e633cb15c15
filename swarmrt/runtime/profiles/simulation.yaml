# The simulation substrate: the paper's Webots swarm, whose robots talk over
# point-to-point infrared.  swarmrt emulates the link at the application layer
# (swarmrt/substrate.py), seeded per robot, on the receiving side.
#
# Use it with `--profile simulation`; copy this file to make your own profile and
# pass its path instead.  Single fields can be overridden on the command line as
# key=value (e.g. loss=0.1, speed=4, timing.detection->idle=100,5).
substrate: simulation

link:
  # Geometry (used once the world server supplies poses; without poses every
  # robot counts as in range and unoccluded).
  range_m: 3.0            # metres: a receiver farther than this from the sender hears nothing
  cone_deg: 360.0         # full aperture of the emitter around the sender's heading, degrees; 360 = omnidirectional ring
  # Delay: a frame of n bytes takes base_latency_s + n * 10 / baud seconds (8N1 serial framing).
  baud: 115200            # bits per second of the IR UART
  base_latency_s: 0.0005  # seconds added to every frame (modulation, receiver wake-up)
  # Loss, drawn per message and per receiver (a broadcast can reach some robots and not others).
  loss: 0.0               # Bernoulli loss probability, independent per message
  # Gilbert-Elliott bursty loss: a two-state chain per link (good/bad), stepped once per message.
  # Long-run loss = pi_bad * ge_loss_bad + pi_good * ge_loss_good, pi_bad = p_good_bad / (p_good_bad + p_bad_good);
  # the mean burst (time in the bad state) is 1 / ge_p_bad_good messages.  p_good_bad = 0 turns it off.
  ge_p_good_bad: 0.0      # P(good -> bad) per message
  ge_p_bad_good: 1.0      # P(bad -> good) per message
  ge_loss_good: 0.0       # loss probability in the good state
  ge_loss_bad: 1.0        # loss probability in the bad state

# Time-lapse: every emulated duration (timing rows and link delays) is divided by speed.
speed: 1.0

# timing: the state-transition times come from the spec's `timing.simulation` rows,
# Table I of the paper (Limsila, Sharma, Garcia), mean +/- delta in ms, e.g.
# object detection -> consensus 0.07 +/- 0.02, consensus -> path finding 160.19 +/- 4.50,
# path finding -> path following 31.16 +/- 1.66, detection -> idle 129.04 +/- 2.99,
# idle -> path following 37.48 +/- 1.90.  Rows given here, as
#   "from->to": [mean_ms, delta_ms]
# override the spec's rows of the same transition.
