# The NPCC 140-bus grid (ANDES's case library: PSS/E raw + full dynamic data): 27 GENROU machines
# with IEEEX1 exciters and TGOV1 governors, 21 classical machines (GENCLS), no stabilizers.
# Loaded by offline_synthesis.case_spec; the fix below is explained in README.md (NPCC).
name: npcc
description: NPCC 140-bus, 27 GENROU + 21 GENCLS machines, IEEEX1, TGOV1 (ANDES npcc.raw + npcc_full.dyr)
andes_case: andes:npcc/npcc.raw
dyr: andes:npcc/npcc_full.dyr
linear_model: npcc_linear.npz         # the full-order linear model (evshield model --case npcc --save ...)
pss: true                             # the case has no stabilizers: the switch changes nothing
changes:
  # the two machines at bus 23 share one bus voltage with no reactive-current compensation: their
  # difference (circulating-current) mode sees only each exciter's own loop, open-loop unstable
  # with KE < 0 (a real mode at +0.011 1/s); KE > 0 makes each exciter stable on its own
  - {model: IEEEX1, idx: IEEEX1_3, param: KE, value: 0.05, why: "was -0.05 (README.md, NPCC)"}
  - {model: IEEEX1, idx: IEEEX1_4, param: KE, value: 0.05, why: "was -0.05 (README.md, NPCC)"}
# Net active load per load bus, MW, as in the ANDES case (several PQ loads on one bus are summed;
# a negative load is net generation and carries no EVs). test_case_spec.py checks them.
loads_mw: {
  3: 9, 6: 320, 7: 329, 9: 158, 11: 680, 12: 274, 14: 248, 15: 309,
  16: 224, 17: 139, 18: 281, 19: 206, 20: 284, 30: 322, 31: 500, 34: 234,
  35: 522, 36: 9, 41: 700, 42: 177, 45: 256, 46: 23, 47: 528, 49: 208,
  51: 731, 53: 923, 54: 20, 55: 939, 56: 172, 57: 240, 58: 84, 59: 705,
  61: 237, 64: 143, 65: 91, 68: 211, 71: 371, 74: 102, 78: 2000, 80: 700,
  83: 80, 85: 18, 86: 50, 88: 110, 89: 100, 90: 115, 91: 1650, 92: 10,
  93: 125, 94: 95, 95: -100, 96: -40, 97: 910, 101: 350, 104: 200, 105: 325,
  106: 0, 107: 0, 108: 0, 109: 0, 110: 718, 111: 399, 113: 206, 114: 0,
  115: 100, 116: 200, 117: 400, 118: 280, 119: 750, 120: 946, 123: 63, 124: 370,
  125: 320, 126: 450, 127: 200, 128: 970, 129: 610, 130: 180, 131: 1160, 132: 210,
  135: 170, 136: 270, 138: 110}
# EVs at the 19 largest loads, as many EV buses as New England's: the robust mixed LMI grows with
# the EV channels, and with all 76 positive loads (152 channels) its solve needed more than the
# machine's 24 GB (README.md). 'all' puts EVs on every bus with a positive load.
ev_buses: [11, 31, 35, 41, 47, 51, 53, 55, 59, 78, 80, 91, 97, 110, 119, 120, 128, 129, 131]
fleet:
  total_mw: 5585.0                    # New England's share (2064 MW per 6150 MW of load) of these buses' load
  split: by_load
# attacks 1-3: 2000 MW (7.2 % of the net load) over the four attack buses. New England's 13 %
# (the paper's 800 MW) collapses this grid without mitigation: measured on the nonlinear plant, a
# step of 2800 MW on these buses loses synchronism within 10 s (README.md); 2000 MW is the largest
# tested step it rides through for 10 s (undefended, it loses a machine at 21 s)
attack_mw: 2000.0
# effort weight of the robust designs: at New England's 0.1 the gain (norm 343) destabilizes the
# observer loop on the full model through the modes order 30 leaves out (README.md, NPCC); 0.5
# passes every check
r_rel: 0.5
attack_buses: [78, 91, 131, 55]       # the four largest loads, four areas (3, 4, 6, 2)
