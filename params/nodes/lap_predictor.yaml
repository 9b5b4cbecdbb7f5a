# ros2 run motorace lap_predictor --ros-args --params-file params/nodes/lap_predictor.yaml
lap_predictor:
  ros__parameters:
    vehicle: tt2018
    track: isle_of_man_tt
    power_limit_w: 0.0         # the planner's global power cap (0: none)
    initial_soc: 1.0           # start of the planned lap (as the planner's)
    initial_cell_temp_c: 25.0
    rate_hz: 1.0
    diagnostics_rate_hz: 1.0
    stale_after_s: 3.0
    # race-day conditions (as `--conditions` / `--air-temp` ...; .nan = not given: the
    # vehicle file's air density and 25 °C, as before)
    conditions_file: ''
    air_temp_c: .nan
    pressure_pa: .nan
    altitude_m: .nan
    wind_mps: .nan
    wind_from_deg: .nan
