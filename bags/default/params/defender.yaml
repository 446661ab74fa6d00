/**:
  ros__parameters:
    gain_file: /work/main/offline_synthesis/offline_synthesis/gains/mixed_robust
    frame_period_s: 0.01
    ev_fleet_mw: 2064.0
    faults: '[]'
    faults_seed: 0
    expected_case_hash: 04ecc2518be8f65f06da700663f038770aad2cb36faadc7fc9a703ccfc5917dc
    threshold_hz: 0.03
    always_engaged: false
