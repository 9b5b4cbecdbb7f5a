# ros2 run motorace battery_estimator --ros-args --params-file params/nodes/battery_estimator.yaml
battery_estimator:
  ros__parameters:
    vehicle: tt2018
    initial_soc: -1.0          # < 0: from the first pack voltage, through R0 at its current
    initial_soc_std: 0.2
    power_horizon_s: 10.0      # available discharge/regen power over this horizon
    dropout_after_s: 0.5       # a longer gap between measurements is a current dropout
    estimate_rate_hz: 5.0      # /battery/estimate (resistance factor, RC current, 1σs)
    diagnostics_rate_hz: 1.0
    stale_after_s: 2.0
    # race-day conditions (as `--conditions` / `--air-temp` ...; .nan = not given: the
    # vehicle file's air density and 25 °C, as before)
    conditions_file: ''
    air_temp_c: .nan
    pressure_pa: .nan
    altitude_m: .nan
    wind_mps: .nan
    wind_from_deg: .nan
