# The default scenario (paper attack 1, robust mixed H2/Hinf mitigation) on the nonlinear
# ANDES plant of the 39-bus case, with its power-system stabilizers.
name: nonlinear
description: 800 MW static attack on buses 3, 4, 24, 29 at t = 5 s on the ANDES plant
duration_s: 30.0
output_dir: runs
compare_no_mitigation: true
ros:
  domain_id: 43
  mode: lockstep
  startup_timeout_s: 180.0
plant:
  type: andes
  pss: true
  frame_period_s: 0.01
controller:
  gain_file: ../offline_synthesis/offline_synthesis/gains/mixed_robust
attack:
  type: static
  start_s: 5.0
  magnitude_mw: 800.0
  buses: [3, 4, 24, 29]
