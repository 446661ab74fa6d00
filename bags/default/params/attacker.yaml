/**:
  ros__parameters:
    strategy: static
    attack_buses:
    - 3
    - 4
    - 24
    - 29
    total_mw: 800.0
    start_s: 5.0
    stop_s: -1.0
    frame_period_s: 0.01
