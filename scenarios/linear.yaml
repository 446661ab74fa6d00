# The default scenario (scenarios/default.yaml) on the committed full-order linear model of
# the 39-bus case instead of the ANDES plant: the paper's attack 1 against the robust mixed
# controller, 30 s, compared with the same attack without mitigation.
#
#     .venv/bin/evshield run scenarios/linear.yaml
#
# Relative paths are relative to this file's folder.
name: linear
description: 800 MW static attack on buses 3, 4, 24, 29 at t = 5 s; robust mixed H2/Hinf mitigation; linear plant
duration_s: 30.0
output_dir: runs
compare_no_mitigation: true

ros:
  domain_id: 44             # the launcher sets ROS_DOMAIN_ID and localhost-only discovery itself
  mode: lockstep            # deterministic; as fast as the nodes go
  startup_timeout_s: 120.0

plant:
  type: linear              # the committed full-order linear model of the 39-bus case
  model: ../offline_synthesis/offline_synthesis/case/ieee39_linear.npz
  frame_period_s: 0.01

controller:
  gain_file: ../offline_synthesis/offline_synthesis/gains/mixed_robust
  enabled: true

attack:
  type: static
  start_s: 5.0
  magnitude_mw: 800.0
  buses: [3, 4, 24, 29]

delays:
  type: fixed
  mean_ms: 0.0

uncertainty:
  ev_response: 0.0
  seed: 1
