# A frequency-feedback dynamic attack (the paper's attack 3, section 4.2) on the WECC 179-bus grid
# (issue 12): from t = 5 s the attacker feeds the measured generator frequencies back into
# 2200.0 MW of load on the case's four attack buses, with the gain that moves this grid's most
# cheaply moved swing mode to Re(s) = +0.3 1/s (target_modes 1: with the inter-area modes as
# targets the design pulls an untargeted mode unstable and refuses). Against this grid's own
# robust mixed H2/Hinf gain, 30 s on the nonlinear ANDES plant, then without mitigation.
#
#     .venv/bin/evshield run scenarios/wecc_attack3.yaml
name: wecc_attack3
description: 2200.0 MW frequency-feedback attack from t = 5 s; WECC 179-bus; its robust mixed H2/Hinf gain; ANDES plant
duration_s: 30.0
output_dir: runs
compare_no_mitigation: true
ros:
  domain_id: 39             # the launcher sets ROS_DOMAIN_ID and localhost-only discovery itself
  mode: lockstep
  startup_timeout_s: 180.0
plant:
  type: andes
  case: wecc                  # the packaged case file; the attacker's model is its linear_model
  frame_period_s: 0.01
controller:
  gain_file: ../offline_synthesis/offline_synthesis/gains/mixed_robust_wecc
  enabled: true
attack:
  type: dynamic
  start_s: 5.0
  magnitude_mw: 2200.0
nodes:
  attacker: {lambda_att: 0.3, target_modes: "1"}
