# The default scenario, the README's main job: the paper's attack 1 (section 4.2), an 800 MW
# static load-altering attack split over buses 3, 4, 24 and 29 at t = 5 s, against the
# robust mixed H2/Hinf EV controller (section 4.5), 30 s on the nonlinear ANDES plant of the
# New England 39-bus grid (with PSS), then the same run with the defender disabled for the
# attack-impact reduction. From the repository root:
#
#     .venv/bin/evshield run scenarios/default.yaml
#
# Relative paths are relative to this file's folder. scenarios/linear.yaml is the same run on
# the committed full-order linear model.
name: default
description: 800 MW static attack on buses 3, 4, 24, 29 at t = 5 s; robust mixed H2/Hinf mitigation; ANDES plant
duration_s: 30.0
output_dir: runs
compare_no_mitigation: true
ros:
  domain_id: 42             # the launcher sets ROS_DOMAIN_ID and localhost-only discovery itself
  mode: lockstep            # deterministic; as fast as the nodes go
  startup_timeout_s: 180.0
plant:
  type: andes
  pss: true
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
