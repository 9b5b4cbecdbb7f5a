# eMoto bike, fitted from kiro_4.mcap by motorace diagnose
name: emoto
description: 'eMoto kart-circuit bike (29S, ~118 V), fitted by motorace diagnose --fit-vehicle
  on the first 20% of kiro_4.mcap; assumed: {''rear_rolling_radius_m'': 0.3, ''pole_pairs'':
  5, ''mass_kg'': 220.0, ''cell_mass_kg'': 0.07, ''cells_parallel'': 1}'
chassis:
  mass_kg: 220.0
  wheelbase_m: 1.42
  l_cg_m: 0.7057
  h_cg_m: 0.612
  front_wheel_inertia_kgm2: 0.4532
  rear_wheel_inertia_kgm2: 0.9
  gravity_mps2: 9.81
aero:
  cd_a_m2: 0.335
  cl_a_m2: 0.0
  l_b_m: 0.758
  h_b_m: 0.612
  winglet_cl_a_m2: 0.0
  winglet_cd_a_m2: 0.0
  winglet_l_m: 0.3
  winglet_h_m: 1.0
  air_density_kgpm3: 1.2
tyres:
  front_set: mf_120_70_17
  rear_set: mf_180_55_17
  lambda_mu_x_front: 0.8
  lambda_mu_y_front: 0.9
  lambda_mu_x_rear: 0.8
  lambda_mu_y_rear: 0.9
  front_rolling_radius_m: 0.3
  rear_rolling_radius_m: 0.3
driveline:
  motor_sprocket_teeth: 17
  wheel_sprocket_teeth: 95
  rotor_inertia_kgm2: 0.0233
  layout: rear
  regen_torque_fraction: 0.2
  chain_pitch_m: 0.015875
  chain_link_mass_kg: 0.0168
  chain_joint_radius_m: 0.003
  chain_joint_friction: 0.1
motor:
  pole_pairs: 5
  turns: 1
  reference_turns: 1
  stator_resistance_ohm: 0.0001
  psi_e_poly_wb:
  - 0.0
  - 0.0
  - 0.010219113206150578
  l_d_poly_h:
  - 0.0
  - 0.0
  - 0.0
  - 1.622523753916433e-05
  l_q_poly_h:
  - 0.0
  - 0.0
  - 0.0
  - 3.29372082718864e-05
  rotor_type: ipm
  max_speed_rpm: 5416.006200000002
  current_limit_a: 823.2
  modulation_index: 0.95
  demand_speed_rpm:
  - 0.0
  - 615.4552500000001
  - 1230.9105000000002
  - 1846.3657500000004
  - 2461.8210000000004
  - 3077.2762500000003
  - 3692.731500000001
  - 4308.186750000001
  - 5416.006200000002
  demand_torque_nm:
  - 94.9
  - 94.9
  - 94.9
  - 94.9
  - 94.9
  - 94.9
  - 94.9
  - 94.9
  - 0.0
  copper_alpha_per_k: 0.00393
  resistance_reference_c: 20.0
  mech_k_windage: 9.86e-09
  mech_k_bearing: 0.007
  mech_k_seal_nm: 0.0
  bearing_friction: 0.0012
  bearing_bore_m: 0.05
  iron_b_full_t: 1.8
  iron_b_no_load_t: 1.4
  iron_full_load_current_a: 784.0
  iron_k_h: 0.4722
  iron_k_e: 0.0006
  iron_beta: 1.6045
inverter:
  device: igbt
  switching_frequency_hz: 12000.0
  devices_parallel: 2
  u_ce0_v: 0.8
  u_d0_v: 0.8
  r_c_ohm: 0.0027
  r_d_ohm: 0.002
  e_on_j: 0.0404
  e_off_j: 0.0567
  e_d_on_j: 0.0395
  v_ref_v: 600.0
  i_ref_a: 450.0
  max_dc_voltage_v: 150.0
  dc_current_limit_a: 535.6
  dc_power_limit_w: 54400.0
battery:
  cells_series: 29
  cells_parallel: 1
  cell_capacity_ah: 327.5376899316798
  cell_mass_kg: 2.0300000000000002
  cell_cp_jpkgk: 1449.3687253998494
  r_dc_ohm: 0.0
  hysteresis_m0_v: 0.0
  hysteresis_m1_v: 0.0
  hysteresis_gamma: 10.0
  r0_coeffs:
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  - 0.0
  - 0.0
  - 0.0010668138271771655
  - 0.0
  r1_coeffs:
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  - 0.0
  - 0.0
  - 0.0005758990715189429
  - 0.0
  tau1_coeffs:
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  - 0.0
  - 0.0
  - 64.10717086077423
  - 0.0
  r2_coeffs:
  - 0.0008
  - 0.03
  - 0.0
  - 1.0
  - 0.0
  - 0.0
  - 0.0005
  - 0.0
  tau2_coeffs:
  - 150.0
  - 0.01
  - 0.0
  - 1.0
  - 0.0
  - 0.0
  - 60.0
  - 0.0
  r_fixed_ohm: 0.0016427128986961086
  cell_table: nmc_power_pouch
  thermal:
    cell_area_m2: 0.005
    h_conv_wpm2k: 0.5000050445866132
    emissivity: 0.9
    wire_conductance_wpk: 0.02
  duct:
    enabled: false
    width_m: 0.006
    height_m: 0.04
    length_m: 0.4
    channels: 57
    speed_ratio: 1.0
    max_speed_mps: 100.0
  max_cell_temperature_c: 73.0
sensors:
  imu:
    lever_arm_m:
    - -0.3
    - 0.0
    - 0.2
    mount_rpy_rad:
    - 0.0
    - 0.0
    - 0.0
    rate_hz: 100.0
    gyro_noise_radps: 0.01
    accel_noise_mps2: 0.2
    gyro_bias_walk_radps2: 0.0001
    derivative_window_s: 0.2
  gps:
    rate_hz: 5.0
    latency_s: 0.25
    position_noise_m: 3.0
    speed_noise_mps: 0.1
  crown_radius_m: 0.09
rider:
  corner_utilisation: 1.0
  slow_corner_utilisation: null
  slow_corner_speed_mps: 25.0
  brake_utilisation: 1.0
  liftoff_s: 0.0
  throttle_pickup_s: 0.0
  warmup_distance_m: 0.0
  warmup_utilisation: 1.0
  fatigue_per_km: 0.0
