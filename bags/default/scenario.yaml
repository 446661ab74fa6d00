name: default
description: 800 MW static attack on buses 3, 4, 24, 29 at t = 5 s; robust mixed H2/Hinf
  mitigation; ANDES plant
duration_s: 30.0
output_dir: runs
compare_no_mitigation: true
ros:
  domain_id: 42
  mode: lockstep
  startup_timeout_s: 180.0
  failure_grace_s: 2.0
plant:
  type: andes
  model: package://offline_synthesis/case/ieee39_linear.npz
  case: ''
  pss: true
  frame_period_s: 0.01
  input_timing: average
controller:
  gain_file: ../offline_synthesis/offline_synthesis/gains/mixed_robust
  enabled: true
  threshold_hz: 0.03
  always_engaged: false
  case_check: true
attack:
  type: static
  start_s: 5.0
  magnitude_mw: 800.0
  buses:
  - 3
  - 4
  - 24
  - 29
  stop_s: null
  freq_hz: 0.0
  model: ''
delays:
  type: fixed
  mean_ms: 0.0
  std_ms: 0.0
  max_ms: null
  per: bus
uncertainty:
  ev_response: 0.0
  per_frame: true
  seed: 1
ev:
  fleet_mw: 2064.0
  resource_cap_mw: 0.0
  cluster_evs: 0
  rate_kw: 24.0
  time_of_day_h: null
  include_private: false
ocpp:
  transport: none
  security_profile: 2
  stations_per_bus: 1
  processes: 1
  pki_dir: ''
  answer_timeout_s: 0.25
  validate_every: 0
  station_faults: []
faults:
  nan_frame_s: null
  seed: 0
  inject: []
metrics:
  window_start_s: null
nodes:
  grid_sim: {}
  observer: {}
  defender: {}
  cms_ocpp_bridge: {}
  attacker: {}
  recorder: {}
