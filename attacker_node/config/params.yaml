attacker:
  ros__parameters:
    strategy: static             # 'none', 'static', 'switching' or 'dynamic'
    attack_buses: [3, 4, 24, 29]
    total_mw: 800.0              # paper attack 1: 800 MW ...
    start_s: 5.0                 # ... at t = 5 s
    stop_s: -1.0                 # < 0: never
    # weights: []                  # [] = equal split   (rcl cannot read empty lists: leave commented)
    frame_period_s: 0.01
    drop_answer_seq: -1          # test hook: the first answer to this frame is lost (-1: off)
