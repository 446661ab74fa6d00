# scenarios/attack3.yaml over a real OCPP 2.1 link: the CMS bridge runs a CSMS on 127.0.0.1
# (WebSocket + TLS, security profile 2: HTTP Basic auth, one password per station) and
# 19 charging stations (one per EV bus, evcs_sim) connect to it as OCPP clients. Each frame's
# set-points go out as SetChargingProfile requests; the power the stations report applying
# (in their answers, repeated in TransactionEvent meter values) is what the plant gets, with
# the measured request-to-answer time as the delay. The run makes its own CA and certificates in <run>/pki (keys 0600).
#
#     .venv/bin/evshield run scenarios/ocpp_attack3.yaml
#
# run.json ("ocpp") names refused stations; metrics.json ("ocpp_link") has the link delay per
# station (p50 / p99 / max). Relative paths are relative to this file's folder.
name: ocpp_attack3
description: paper attack 3 against robust mixed over a real OCPP 2.1 link (WebSocket + TLS, profile 2, 19 stations); ANDES plant
duration_s: 30.0
output_dir: runs
compare_no_mitigation: true

ros:
  domain_id: 45             # the launcher sets ROS_DOMAIN_ID and localhost-only discovery itself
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
  magnitude_mw: 800.0
  buses: [3, 4, 24, 29]

ocpp:
  transport: websocket
  security_profile: 2       # 1 plain ws (loopback only), 2 TLS + Basic auth, 3 mutual TLS
  stations_per_bus: 1
  processes: 1              # station processes: one (the CSMS has the other core); station
                            # round trip p50 1.5-1.7 ms against 1.8-2.0 ms with two
                            # (bench/bench_ocpp_link.py)
  answer_timeout_s: 0.25    # a round waits this long for its stations' reports (wall s)

nodes:
  attacker:
    lambda_att: 0.3
