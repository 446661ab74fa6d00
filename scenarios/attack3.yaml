# The paper's attack 3 (case study 4): a dynamic frequency-feedback attack, w = sat(-K_att df),
# 800 MW on buses 3, 4, 24 and 29 from t = 5 s, designed to move the undefended grid's three
# inter-area modes to Re(s) = +0.3 1/s; against the robust mixed H2/Hinf controller, defender
# always engaged (as the paper ran sections 4.3-4.8), 30 s on the nonlinear ANDES plant,
# compared with the same attack without mitigation.  bags/attack3/ was recorded from it.
#
#     .venv/bin/evshield run scenarios/attack3.yaml
#
# Relative paths are relative to this file's folder.
name: attack3
description: dynamic frequency-feedback attack (paper attack 3) on buses 3, 4, 24, 29 at t = 5 s; robust mixed H2/Hinf mitigation, always engaged; ANDES plant
duration_s: 30.0
output_dir: runs
compare_no_mitigation: true

ros:
  domain_id: 43             # the launcher sets ROS_DOMAIN_ID and localhost-only discovery itself
  mode: lockstep
  startup_timeout_s: 180.0

plant:
  type: andes
  pss: true
  frame_period_s: 0.01

controller:
  gain_file: ../offline_synthesis/offline_synthesis/gains/mixed_robust
  enabled: true
  always_engaged: true

attack:
  type: dynamic
  start_s: 5.0
  magnitude_mw: 800.0       # saturation of the feedback, MW, split over the buses
  buses: [3, 4, 24, 29]

nodes:
  attacker:
    lambda_att: 0.3         # target region Re(s) > 0.3 1/s (attack 4: 0.5)
