/**:
  ros__parameters:
    strategy: dynamic
    attack_buses:
    - 3
    - 4
    - 24
    - 29
    total_mw: 800.0
    start_s: 5.0
    stop_s: -1.0
    frame_period_s: 0.01
    linear_model_path: /work/main/.venv/lib/python3.12/site-packages/offline_synthesis/case/ieee39_linear.npz
    lambda_att: 0.3
