# ros2 run motorace can_bridge --ros-args --params-file params/nodes/can_bridge.yaml -p channel:=can0 -p interface:=socketcan
can_bridge:
  ros__parameters:
    interface: virtual        # python-can interface: socketcan, virtual, slcan, pcan, ...
    channel: vcan0
    bitrate: 500000           # bit/s; 0: the interface's default (socketcan: set by ip link)
    mapping: emoto            # params/can/<name>.yaml or a mapping YAML path
    dbc: ''                   # empty: the mapping's dbc:
    stamp: bus                # bus: the frame timestamp; receive: this node's clock
    reconnect_s: 1.0          # wait before reopening a failed bus
    diagnostics_rate_hz: 1.0
    stale_after_s: 2.0        # bus silence that is STALE
