# eMoto race bike: its CAN frames (params/can/emoto.dbc) -> the motorace input topics.
# Used by `motorace log import --format can --map emoto` (candump .log, Vector .asc, .blf),
# by the can_bridge node (parameter `mapping: emoto`) and, behind its text-frame reader, by
# `--format emoto`. Schema and rules: README, "Bring your own bike".
#
# Assembly rule: a topic publishes one sample per usable frame of its `trigger` message(s),
# stamped with that frame's time. A field from another CAN id is either
#   hold    (default): that id's last usable frame received before the trigger (NaN before
#           the first one), or
#   nearest: that id's usable frame nearest in time to the trigger within +- window_s
#           (the same controller cycle; a tie goes to the earlier frame; NaN if none).
#           The sample waits until a frame later than trigger + window_s has arrived.
# `unit` is the signal's unit as the DBC states it (checked); it is converted to the
# field's SI unit (rpm -> rad/s, ...). `scale` multiplies after that (-1: a sign flip).
dbc: emoto.dbc
window_s: 0.1
# Bike-specific repairs a DBC cannot state (the eMoto BMS's mis-assembled frames, glitch
# cells: motorace/io/canchecks.py).
checks: emoto
topics:
  /battery/measured:
    trigger: CTRL_DC
    fields:
      voltage_v: {signal: CTRL_DC.bus_voltage, unit: V}
      # BatteryState: negative while discharging; the controller's is positive.
      current_a: {signal: CTRL_DC.battery_current, unit: A, scale: -1}
      temperature_c:  # the hottest pack sensor
        signals: ['BMS_TEMPS.temperature_{1..3}']
        unit: degC
        reduce: max
      cell_voltage_v:  # 29 cells in series: 5 + 6 + 6 + 6 + 6
        signals: ['BMS_CELLS_1.cell_{1..5}', 'BMS_CELLS_{2..5}.cell_{1..6}']
        unit: V
  /motor/state:
    trigger: CTRL_SPEED
    fields:
      velocity: {signal: CTRL_SPEED.motor_speed, unit: rpm}
      effort: {signal: CTRL_DC.torque, unit: Nm, pair: nearest}
  /emoto/controller:
    trigger: CTRL_SPEED
    fields:
      target_id_a: {signal: CTRL_CURRENTS.target_id, unit: A}
      target_iq_a: {signal: CTRL_CURRENTS.target_iq, unit: A}
      id_a: {signal: CTRL_CURRENTS.id, unit: A}
      iq_a: {signal: CTRL_CURRENTS.iq, unit: A}
      ud_v: {signal: CTRL_VOLTAGES.ud, unit: V}
      uq_v: {signal: CTRL_VOLTAGES.uq, unit: V}
      modulation_pct: {signal: CTRL_VOLTAGES.modulation, unit: '%'}
      ac_voltage_v: {signal: CTRL_VOLTAGES.ac_voltage, unit: V}
      ac_current_raw: CTRL_STATUS.ac_current
      max_iq_raw: CTRL_STATUS.max_iq
      motor_temperature_c: {signal: CTRL_STATUS.motor_temperature, unit: degC}
      battery_voltage_v: {signal: CTRL_STATUS.battery_voltage, unit: V}
      bus_voltage_v: {signal: CTRL_DC.bus_voltage, unit: V}
      heatsink_temperature_c: {signal: CTRL_DC.heatsink_temperature, unit: degC}
      battery_current_a: {signal: CTRL_DC.battery_current, unit: A}
      torque_nm: {signal: CTRL_DC.torque, unit: Nm}
      motor_speed_rpm: {signal: CTRL_SPEED.motor_speed, unit: rpm}
      throttle_v: {signal: CTRL_SPEED.throttle_voltage, unit: V}
      throttle: CTRL_SPEED.throttle
  /emoto/bms:
    trigger: [BMS_PACKS, 'BMS_CELLS_{1..5}', BMS_TEMPS]
    fields:
      pack1_v: {signal: BMS_PACKS.pack_1, unit: V}
      pack2_v: {signal: BMS_PACKS.pack_2, unit: V}
      pack3_v: {signal: BMS_PACKS.pack_3, unit: V}
      pack4_v: {signal: BMS_PACKS.pack_4, unit: V}
      pack5_v: {signal: BMS_PACKS.pack_5, unit: V}
      total_v: {signal: BMS_PACKS.total, unit: V}
      pack_temperature1_c: {signal: BMS_TEMPS.temperature_1, unit: degC}
      pack_temperature2_c: {signal: BMS_TEMPS.temperature_2, unit: degC}
      pack_temperature3_c: {signal: BMS_TEMPS.temperature_3, unit: degC}
