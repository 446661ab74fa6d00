# The paper's attack 1 (section 4.2) on the static-exciter New England case (issue 13,
# offline_synthesis/offline_synthesis/case/README.md): high-gain static exciters, TGOV1-typical
# governors, IEEEST stabilizers tuned by phase compensation.  An 800 MW static load-altering
# attack split over buses 3, 4, 24 and 29 at t = 5 s, against this case's own robust mixed
# H2/Hinf gain, 30 s on the nonlinear ANDES plant (with PSS), then the same run with the
# defender disabled.  The defender and the observer refuse a gain made for another case
# (controller.case_check), so plant.case and controller.gain_file go together.
#
#     .venv/bin/evshield run scenarios/static_exciters_attack1.yaml
#
# Relative paths are relative to this file's folder.
name: static_exciters_attack1
description: 800 MW static attack on buses 3, 4, 24, 29 at t = 5 s; static-exciter case with PSS; its robust mixed H2/Hinf gain; ANDES plant
duration_s: 30.0
output_dir: runs
compare_no_mitigation: true
ros:
  domain_id: 44             # the launcher sets ROS_DOMAIN_ID and localhost-only discovery itself
  mode: lockstep
  startup_timeout_s: 180.0
plant:
  type: andes
  case: ../offline_synthesis/offline_synthesis/case/ieee39_static_exciters.xlsx
  model: ../offline_synthesis/offline_synthesis/case/ieee39_linear_static_exciters.npz
  pss: true
  frame_period_s: 0.01
controller:
  gain_file: ../offline_synthesis/offline_synthesis/gains/mixed_robust_static_exciters
  enabled: true
  case_check: true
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
