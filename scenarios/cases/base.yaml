# Common scenario of `evshield study cases` (paper sections 4.2-4.5, 4.9): the nonlinear
# ANDES plant with PSS, 30 s, attacks at t = 5 s, robust mixed controller always engaged
# (the paper's 0.03 Hz threshold enters only in section 4.9). Each row of the
# study overrides parts of it (see evshield/evshield/studies.py: case_list()).
name: case
duration_s: 30.0
output_dir: ../../runs
compare_no_mitigation: false
ros:
  domain_id: 52
  mode: lockstep
  startup_timeout_s: 180.0
plant:
  type: andes
  pss: true
  frame_period_s: 0.01
controller:
  gain_file: package://offline_synthesis/gains/mixed_robust
  enabled: true
  always_engaged: true      # the paper's sections 4.3-4.8 and 5; section 4.9 rows set false
attack:
  type: static
  start_s: 5.0
  magnitude_mw: 800.0
  buses: [3, 4, 24, 29]
