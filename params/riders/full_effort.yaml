# The full-effort rider of the thesis' lap simulation: the whole envelope everywhere
# (what a vehicle file without a rider: section gets). motorace.model.rider.
corner_utilisation: 1.0
brake_utilisation: 1.0
liftoff_s: 0.0
throttle_pickup_s: 0.0
warmup_distance_m: 0.0
warmup_utilisation: 1.0
fatigue_per_km: 0.0
