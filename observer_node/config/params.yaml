observer:
  ros__parameters:
    gain_file: ""                # required: gain file with K, L and the reduced model
    expected_case_hash: ""       # '' = accept any case
    frame_period_s: 0.01         # must match the gain file, s
    # ev_buses: [...]            # default: the case file's EV buses (offline_synthesis/case/new_england.yaml)
    f_min_hz: 55.0               # frames with a frequency outside [f_min_hz, f_max_hz] are rejected
    f_max_hz: 65.0
    input_wait_s: 0.05           # wall time a frame waits for the previous command, s
    diag_period_s: 1.0
