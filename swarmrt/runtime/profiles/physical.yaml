# The physical substrate: the paper's real robots, talking TCP/IP over WiFi.
# swarmrt emulates the network at the application layer (swarmrt/substrate.py),
# seeded per robot, on the receiving side.  TCP means no message is ever lost,
# only late; every link is FIFO.
#
# Use it with `--profile physical`; copy this file to make your own profile and
# pass its path instead.  Single fields can be overridden on the command line as
# key=value (e.g. latency_s=0.01, stall_rate_hz=0, speed=4).
substrate: physical

link:
  # Base delay: lognormal with this median and standard deviation (seconds, one way).
  latency_s: 0.004
  jitter_s: 0.002
  # Heavy tail: with probability tail_prob a message also waits a classic Pareto
  # delay of scale tail_scale_s (its minimum) and shape tail_alpha (retransmissions, rate adaptation).
  tail_prob: 0.02
  tail_scale_s: 0.02
  tail_alpha: 2.5
  # Stalls (roaming, power save, a busy access point): they start as a Poisson process
  # of rate stall_rate_hz per link and last stall_s seconds; messages that would arrive
  # during a stall are held and delivered together when it ends.  Rate 0 turns them off.
  stall_rate_hz: 0.05
  stall_s: 0.3

# Time-lapse: every emulated duration (timing rows, link delays, stalls) is divided by speed.
speed: 1.0

# timing: the state-transition times come from the spec's `timing.physical` rows,
# Table I of the paper (Limsila, Sharma, Garcia), mean +/- delta in ms, e.g.
# object detection -> consensus 1588.60 +/- 1390.80, consensus -> path finding 98.90 +/- 57.70,
# path finding -> path following 116.10 +/- 56.50, detection -> idle 1698.10 +/- 1414.00,
# idle -> path following 79.00 +/- 26.70.  Rows given here, as
#   "from->to": [mean_ms, delta_ms]
# override the spec's rows of the same transition.
