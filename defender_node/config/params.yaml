defender:
  ros__parameters:
    gain_file: ""                # required
    expected_case_hash: ""       # mismatch => disarmed (zeros, HOLD flag); '' = accept any
    frame_period_s: 0.01
    # ev_buses: [...]            # default: the case file's EV buses (offline_synthesis/case/new_england.yaml)
    threshold_hz: 0.03           # engage when any |freq_dev_hz| exceeds this, Hz
    release_hz: -1.0             # release below this, Hz (< 0: threshold_hz / 2)
    always_engaged: false        # true: engaged from the first frame (paper sections 4.3-4.8)
    release_command_mw: 5.0      # ... and every |K x_hat| channel below this, MW/Mvar
    hold_time_s: 2.0             # release conditions must last this long, s
    ramp_time_s: 1.0             # ramp to zero over this, s
    hold_frames: 10              # bad/missing input: hold this many frames, then ramp
    stale_frames: 3              # no estimate for more frames than this: answer from PMU alone
    max_age_frames: 3            # ignore estimates older than this many frames
    # ev_capacity_mw: []           # [] = ev_fleet_mw spread by load   (rcl cannot read empty lists: leave commented)
    # ev_capacity_mvar: []         # [] = same as ev_capacity_mw   (rcl cannot read empty lists: leave commented)
    ev_fleet_mw: 2064.0          # paper section 4: average connected EV load
    f_min_hz: 55.0
    f_max_hz: 65.0
    diag_period_s: 1.0
