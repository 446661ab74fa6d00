grid_sim:
  ros__parameters:
    plant: andes                 # 'andes' (nonlinear GridCase) or 'linear' (full-order LinearModel, exact ZOH)
    pss: true                    # keep the power system stabilizers (andes)
    case_path: ""                # '' = the project's ieee39_evshield.xlsx
    linear_model_path: ""        # LinearModel .npz for plant 'linear'
    frame_period_s: 0.01         # PMU frame period, s
    end_time_s: 30.0             # time of the last frame, s
    deadline_s: 0.5              # lock-step: wall time to wait for a frame's answers, s
    recorder_max_lag_frames: 500 # lock-step: wait while a recorder is more than this many PMU messages
                                 #   behind (its reliable queue keeps 1000); 0 = never
    resend_limit: 1              # lock-step: times a frame is sent again before going on without answers
    realtime: false              # pace to the wall clock instead of lock-step
    expect_ev: true              # lock-step waits for /evshield/ev_applied
    expect_attack: true          # lock-step waits for /evshield/attack
    # ev_buses: [...]            # default: the case file's EV buses (offline_synthesis/case/new_england.yaml)
    # attack_buses: [...]        # default: the case file's attack_buses
    effect_quantum_s: 0.001      # effect times rounded up to this sub-step, s (divides frame_period_s)
    input_timing: average        # inside a frame: 'average' (one step per frame, inputs time-averaged;
                                 #   error < 1e-4 of the peak) or 'exact' (split at each effect time)
    inject_nan_seq: -1           # test hook: frame whose frequencies are NaN (-1: off)
    inject_nan_invalid: false    # test hook: also flag that frame invalid in STAT
    wait_for_start: true         # wait for 'start' on /evshield/run_control
    min_subscribers: 2           # PMU subscribers required before frame 0
    start_settle_s: 0.2          # wall time between graph ready and frame 0, s
    start_timeout_s: 0.0         # 0 = wait forever
    exit_on_finish: true         # exit 0 after the last frame
    finish_linger_s: 0.5         # wall time between 'finished' and exit, s
    finish_drain_s: 15.0         # ... and at most this long while a recorder has not got every PMU
                                 #   message (its unread messages die with the plant); 0 = never
    status_period_s: 1.0         # sim time between run_status messages, s
    diag_period_s: 1.0           # wall time between /diagnostics messages, s
    trip_band_hz: [57.5, 61.5]   # the run ends at the first frame outside this band, Hz (paper's 2.5 %;
                                 #   [0.0, 0.0]: never)
