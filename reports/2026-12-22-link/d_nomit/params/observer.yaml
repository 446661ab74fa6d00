/**:
  ros__parameters:
    gain_file: /work/main/.venv/lib/python3.12/site-packages/offline_synthesis/gains/mixed_robust
    frame_period_s: 0.01
    ev_buses:
    - 3
    - 4
    - 7
    - 8
    - 12
    - 15
    - 16
    - 18
    - 20
    - 21
    - 23
    - 24
    - 25
    - 26
    - 27
    - 28
    - 29
    - 31
    - 39
