# The abstract environment, calibrated from the pymunk world (tools/calibrate_env.py; do not edit by hand).
# env: what swarmrt.runtime.calibration.calibrated_env() hands the abstract environment (ms, mean and std);
# search / mission: what it was fitted from, and the races the world showed.
simulation:
  env:
    locate:
    - 7995.7
    - 10099.9
    transported:
    - 24873.9
    - 9695.5
    object_gap_ms:
    - 27717.1
    - 9724.2
    weights:
      detect: 1.0
      reject: 0.0
  search:
    robots_searching: 48
    not_found_within_s:
      count: 2
      duration_s: 90.0
    time_to_find:
      n: 46
      mean_ms: 7995.7
      std_ms: 10099.9
      median_ms: 2383.3
      q1_ms: 675.0
      q3_ms: 11816.7
    difference_between_robots:
      n: 44
      mean_ms: 10749.2
      std_ms: 9956.8
      median_ms: 9083.3
      q1_ms: 1233.3
      q3_ms: 18166.7
      same_camera_frame: 1
      pairs: 44
    identifications:
      detect: 46
      reject: 44
      target_share: 0.511
  mission:
    runs: 16
    runs_with_illegal: 2
    episodes: 48
    illegal_episodes: 2
    near_miss_episodes: 6
    contended_episodes: 14
    sighting_gap_to_leader:
      n: 25
      mean_ms: 8448.0
      std_ms: 9276.7
      median_ms: 7133.3
      q1_ms: 33.3
      q3_ms: 12833.3
    near_miss_margin:
      n: 7
      mean_ms: 12083.7
      std_ms: 11369.4
      median_ms: 7967.6
      q1_ms: 5452.4
      q3_ms: 14870.0
    first_finder_delay:
      n: 48
      mean_ms: 2625.7
      std_ms: 3122.6
      median_ms: 1083.3
      q1_ms: 533.3
      q3_ms: 3600.0
    transported:
      n: 108
      mean_ms: 24873.9
      std_ms: 9695.5
      median_ms: 23690.1
      q1_ms: 19294.2
      q3_ms: 29631.5
    object_gap:
      n: 37
      mean_ms: 27717.1
      std_ms: 9724.2
      median_ms: 26566.7
      q1_ms: 21466.7
      q3_ms: 31266.7
physical:
  env:
    locate:
    - 8692.0
    - 9833.6
    transported:
    - 19402.4
    - 6579.4
    object_gap_ms:
    - 23033.3
    - 6355.8
    weights:
      detect: 1.0
      reject: 0.0
  search:
    robots_searching: 48
    not_found_within_s:
      count: 2
      duration_s: 90.0
    time_to_find:
      n: 46
      mean_ms: 8692.0
      std_ms: 9833.6
      median_ms: 4933.3
      q1_ms: 1508.3
      q3_ms: 13400.0
    difference_between_robots:
      n: 44
      mean_ms: 10974.2
      std_ms: 10237.6
      median_ms: 8650.0
      q1_ms: 2583.3
      q3_ms: 16433.3
      same_camera_frame: 1
      pairs: 44
    identifications:
      detect: 46
      reject: 42
      target_share: 0.523
  mission:
    runs: 16
    runs_with_illegal: 0
    episodes: 53
    illegal_episodes: 0
    near_miss_episodes: 13
    contended_episodes: 19
    sighting_gap_to_leader:
      n: 25
      mean_ms: 982.7
      std_ms: 885.1
      median_ms: 666.7
      q1_ms: 266.7
      q3_ms: 1500.0
    near_miss_margin:
      n: 15
      mean_ms: 1052.4
      std_ms: 985.8
      median_ms: 851.8
      q1_ms: 360.3
      q3_ms: 1086.5
    first_finder_delay:
      n: 53
      mean_ms: 2958.5
      std_ms: 2944.1
      median_ms: 1933.3
      q1_ms: 1066.7
      q3_ms: 4133.3
    transported:
      n: 159
      mean_ms: 19402.4
      std_ms: 6579.4
      median_ms: 18469.9
      q1_ms: 14915.8
      q3_ms: 23761.8
    object_gap:
      n: 53
      mean_ms: 23033.3
      std_ms: 6355.8
      median_ms: 22533.3
      q1_ms: 18600.0
      q3_ms: 27133.3
source:
  command: python tools/calibrate_env.py --seeds 16 --duration 90 --search-duration 90
  seeds: 1..16
  commit: 30788f90961e3bff66262b62251c462f14ce0160
  date: '2026-12-22'
  wall_s: 409
