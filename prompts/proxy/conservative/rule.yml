# Thresholds of the rules judge: the verdict is Yes only when every rule holds.
allow_collision: false
min_headway_s: 1.0            # time headway to the car ahead [s]
max_close_steps: 2            # longest run of consecutive steps with a headway under min_headway_s
max_lane_changes_per_min: 4   # lane changes per minute of the episode
min_mean_speed_mph: 46        # efficient: not the whole episode at the slowest target speed (45 mph)
