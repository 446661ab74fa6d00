/**:
  ros__parameters:
    plant: andes
    pss: true
    case_path: ''
    linear_model_path: ''
    frame_period_s: 0.01
    input_timing: average
    end_time_s: 30.0
    realtime: false
    attack_buses:
    - 3
    - 4
    - 24
    - 29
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
    inject_nan_seq: -1
    wait_for_start: true
    min_subscribers: 5
    exit_on_finish: true
    status_period_s: 0.25
    faults: '[]'
    faults_seed: 0
