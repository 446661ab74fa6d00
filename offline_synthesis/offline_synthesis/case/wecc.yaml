# The WECC 179-bus grid (ANDES's case library: PSS/E raw + full dynamic data): 29 GENROU machines
# with IEEEG1 governors, ESDC2A / EXST1 / ESST3A exciters, IEEEST and ST2CUT stabilizers.
# Loaded by offline_synthesis.case_spec; the fix below is explained in README.md (WECC).
name: wecc
description: WECC 179-bus, 29 GENROU machines, IEEEG1, ESDC2A/EXST1/ESST3A, IEEEST/ST2CUT (ANDES wecc.raw + wecc_full.dyr)
andes_case: andes:wecc/wecc.raw
dyr: andes:wecc/wecc_full.dyr
linear_model: wecc_linear.npz         # the full-order linear model (evshield model --case wecc --save ...)
pss: true                             # the stabilizers in service
changes:
  # as in the New England case: IEEEST's filter with A1 = A2 = 0 has zero-time-constant states
  # (spurious unstable eigenvalues at +1.0 1/s); a critically damped double pole at 100 rad/s
  - {model: IEEEST, idx: all, param: A1, value: 0.02, why: "was 0 (README.md, WECC)"}
  - {model: IEEEST, idx: all, param: A2, value: 1.0e-4, why: "was 0 (README.md, WECC)"}
# Net active load per load bus, MW, as in the ANDES case (a negative load is net generation and
# carries no EVs). test_case_spec.py checks them.
loads_mw: {
  1: 1750, 3: 100, 4: 2350, 5: 100, 7: 239, 8: 100, 9: 139.7, 10: 100,
  11: 90, 12: 100, 14: 100, 15: 793.4, 16: 840, 17: 100, 18: 617, 29: 100,
  30: 4400, 33: 3600, 34: 100, 35: 100, 36: -1862, 39: 100, 40: 135, 42: 100,
  43: 2053, 44: 100, 45: -72.8, 46: 100, 47: 121, 49: 320, 50: 237.2, 53: 138,
  54: 807.8, 56: 117, 57: 121, 58: 887.7, 59: -2771, 60: 401, 61: 205.2, 62: -129,
  64: 100, 65: 1700, 66: 160, 67: -67.5, 68: -44.2, 69: 100, 70: 3137, 72: -1525,
  74: 2584, 75: 3200, 76: 100, 77: 3500, 78: 100, 79: 5000, 81: -66.6, 82: -339,
  84: 610, 99: -43.3, 100: 210.4, 101: 50, 102: 100, 103: 305, 104: 27.5, 105: 8.01,
  106: 265, 107: 55.6, 108: 777.6, 109: 40, 110: -189, 111: 100, 112: 148, 114: -0.7,
  115: 100, 116: 884, 117: 100, 118: 5661, 135: 856, 136: 175, 137: 100, 138: 902.3,
  139: 100, 140: 3191, 141: 204.2, 142: 377.4, 143: 100, 144: 3098, 147: 100, 148: 100,
  149: 3118, 150: 1230, 151: 406, 153: 1066, 154: 457.7, 155: 33.9, 156: 148, 157: 116.1,
  158: 100, 159: -62, 160: 255, 161: 100, 163: 31.6, 164: 141.2, 165: 379, 166: 185}
# EVs at the 19 largest loads, as many EV buses as New England's: the robust mixed LMI grows with
# the EV channels, and with all 91 positive loads (182 channels) its solve needed more than the
# machine's 24 GB (README.md). 'all' puts EVs on every bus with a positive load.
ev_buses: [1, 4, 30, 33, 43, 58, 65, 70, 74, 75, 77, 79, 118, 138, 140, 144, 149, 150, 153]
fleet:
  total_mw: 17595.0                    # New England's share (2064 MW per 6150 MW of load) of these buses' load
  split: by_load
# attacks 1-3: 2200 MW (3.6 % of the net load) over the four attack buses. New England's 13 %
# (the paper's 800 MW) collapses this grid without mitigation: measured on the nonlinear plant, a
# step of 3000 MW on these buses loses synchronism within 10 s (README.md); 2200 MW is the largest
# tested step it rides through
attack_mw: 2200.0
attack_buses: [118, 79, 140, 30]      # the largest loads: areas 3, 1, 2 and the next of area 1
