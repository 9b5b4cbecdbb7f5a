# ros2 run motorace deployment_planner --ros-args --params-file params/nodes/deployment_planner.yaml
deployment_planner:
  ros__parameters:
    vehicle: tt2018
    track: isle_of_man_tt
    strategy: energy           # global, energy, temperature or combined
    energy_kwh: 0.0            # energy target per lap (0: none, the pack must not run empty)
    max_cell_temp_c: 0.0       # 0: the vehicle's battery.max_cell_temperature_c
    power_limit_w: -1.0        # < 0: strategy default (120 kW, none for energy); 0: none
    initial_soc: 1.0
    initial_cell_temp_c: 25.0
    workers: 1                 # processes for the start-up plan
    soc_tolerance: 0.01        # SOC drift from the plan that triggers a re-plan
    temperature_tolerance_c: 2.0
    min_replan_interval_s: 2.0
    race_laps: 0               # > 0: the lap's SOC floor shares the race budget (reserve_soc)
    reserve_soc: 0.0           # SOC to keep at the finish
    k_sigma: 1.0               # plan to the limits minus k σ (estimator covariances)
    plan_file: ''              # persisted current plan (limits YAML): a restart republishes it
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
