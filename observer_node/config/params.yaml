observer:
  ros__parameters:
    gain_file: ""                # required: gain file with K, L and the reduced model
    expected_case_hash: ""       # '' = accept any case
    frame_period_s: 0.01         # must match the gain file, s
    ev_buses: [3, 4, 7, 8, 12, 15, 16, 18, 20, 21, 23, 24, 25, 26, 27, 28, 29, 31, 39]
    f_min_hz: 55.0               # frames with a frequency outside [f_min_hz, f_max_hz] are rejected
    f_max_hz: 65.0
    input_wait_s: 0.05           # wall time a frame waits for the previous command, s
    diag_period_s: 1.0
