# A cautious rider as the thesis describes Pikes Peak 2019 (ch. 6.4.2): a cold track and no
# warm-up lap (apex speeds matched the model only after ~3 km), lifting off earlier and
# braking more gently than optimal (after a brake-failure crash the year before), and a
# correlation that deteriorates over the climb (fitness, altitude). The thesis gives no
# numbers for these: the values below are chosen to be mid-range of motorace.model.rider's
# documented ranges, not fitted. Fit your own with `motorace diagnose --extend`.
corner_utilisation: 0.92
slow_corner_utilisation: 0.88       # hairpins (envelope speed < 25 m/s): more margin
slow_corner_speed_mps: 25.0
brake_utilisation: 0.8
liftoff_s: 0.8
throttle_pickup_s: 0.4
warmup_distance_m: 3000.0
warmup_utilisation: 0.9
fatigue_per_km: 0.002
