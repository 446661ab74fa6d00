attacker:
  ros__parameters:
    strategy: static             # 'none', 'static', 'switching', 'dynamic' (frequency feedback,
                                 #   paper attacks 3/4) or 'dynamic_estimator' (beyond the paper)
    # attack_buses: [...]        # default: the case file's attack_buses
    total_mw: 800.0              # paper attack 1: 800 MW ... (switching: on-level; dynamic*: saturation)
    start_s: 5.0                 # ... at t = 5 s
    stop_s: -1.0                 # < 0: never
    # weights: []                  # [] = equal split   (rcl cannot read empty lists: leave commented)
    frame_period_s: 0.01
    # switching
    freq_hz: 0.0                 # 0: find it by reconnaissance
    recon_start_s: 0.0
    recon_s: 60.0                # must end before start_s
    chirp_mw: 40.0
    chirp_f0_hz: 0.1
    chirp_f1_hz: 3.0
    # dynamic and dynamic_estimator
    linear_model_path: ""        # '' = the project's 39-bus linearization
    lambda_att: 0.3              # target region Re(s) > lambda_att, 1/s (attack 3: 0.3, attack 4: 0.5)
    kick_s: 0.1                  # opening kick duration, s ...
    kick_fraction: 0.1           # ... and size, fraction of the budget
    # dynamic only
    sensors: ["all"]             # generator frequencies fed back ('G30', 'df_G30_Hz', ...)
    target_modes: "inter-area"   # 'inter-area', 'all' or a count ("3")
    # dynamic_estimator only
    n_modes: 3
    drop_answer_seq: -1          # test hook: the first answer to this frame is lost (-1: off)
    diag_period_s: 1.0           # wall time between /diagnostics messages, s
