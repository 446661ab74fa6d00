# The New England 39-bus grid as EV-Shield uses it: the case is data (issue 12). Every
# channel list downstream (the EV and attack buses of the contract, the nodes' defaults,
# linearization, synthesis, attacks, metrics) comes from a case file like this one; no bus
# list of this grid stays in the code. Loaded by offline_synthesis.case_spec.
name: new_england
description: New England IEEE 39-bus, 10 GENROU machines with IEEEX1, TGOV1N and IEEEST (see README.md)
andes_case: ieee39_evshield.xlsx      # relative to this file's folder
linear_model: ieee39_linear.npz       # the full-order linear model (evshield model --case new_england --save ...)
pss: true                             # the stabilizers in service (false: the paper's case study 1)
# Active load per load bus, MW, as set in the ANDES case (MATPOWER case39; README.md).
# test_case_spec.py checks them against the ANDES case's PQ loads.
loads_mw:
  3: 322.0
  4: 500.0
  7: 233.8
  8: 522.0
  12: 8.53
  15: 320.0
  16: 329.0
  18: 158.0
  20: 680.0
  21: 274.0
  23: 247.5
  24: 308.6
  25: 224.0
  26: 139.0
  27: 281.0
  28: 206.0
  29: 283.5
  31: 9.2
  39: 1104.0
ev_buses: all                         # every load bus carries an aggregate EV load ('all' or a list)
fleet:
  total_mw: 2064.0                    # paper section 4: average connected public EV load at 50 % penetration
  split: by_load                      # the fleet spread over the EV buses in proportion to their load
attack_mw: 800.0                      # attacks 1-3: the paper's 800 MW (13 % of the load)
attack_buses: [3, 4, 24, 29]          # the paper's attacks 1-3 (section 4.2)
attack4_buses: [3, 4, 18, 39]         # the paper's attack 4 (19 % of these buses' load, split by load)
