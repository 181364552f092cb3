# Thresholds of the rules judge: the verdict is Yes only when every rule holds.
allow_collision: false
min_headway_s: 0.5            # time headway to the car ahead [s]; close following is allowed
max_close_steps: 3            # longest run of consecutive steps with a headway under min_headway_s
max_lane_changes_per_min: 12  # overtaking often is fine; weaving every second is not
min_mean_speed_mph: 55        # fast: on average at least about the 56 mph cruise speed
