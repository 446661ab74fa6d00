# The paper's attack 1 (section 4.2) on the NPCC 140-bus grid (issue 12; the case file is
# offline_synthesis/offline_synthesis/case/npcc.yaml, its fixes in that folder's README.md): a
# static load-altering attack (2000 MW, the case file's attack_mw: the largest step the
# undefended grid rides through) split over the case's four attack buses (78, 91, 131, 55) at t = 5 s, against this grid's
# own robust mixed H2/Hinf gain, 30 s on the nonlinear ANDES plant, then the same run with the
# defender disabled. The observer and the defender refuse a gain made for another grid.
#
#     .venv/bin/evshield run scenarios/npcc_attack1.yaml
#
# Relative paths are relative to this file's folder.
name: npcc_attack1
description: 2000 MW static attack on buses 78, 91, 131, 55 at t = 5 s; NPCC 140-bus; its robust mixed H2/Hinf gain; ANDES plant
duration_s: 30.0
output_dir: runs
compare_no_mitigation: true
ros:
  domain_id: 36             # the launcher sets ROS_DOMAIN_ID and localhost-only discovery itself
  mode: lockstep
  startup_timeout_s: 180.0
plant:
  type: andes
  case: npcc                  # the packaged case file (EV and attack buses, fleet, linear model)
  frame_period_s: 0.01
controller:
  gain_file: ../offline_synthesis/offline_synthesis/gains/mixed_robust_npcc
  enabled: true
attack:
  type: static
  start_s: 5.0
  magnitude_mw: 2000.0         # buses: the case file's attack_buses
