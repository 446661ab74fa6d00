# EV fleet model of EV-Shield (offline_synthesis.fleet), New England 39-bus grid at 50 % EV
# penetration.  Source and derivation of every number: README.md next to this file.
#
# Hourly lists hold one value per 1-hour window of local time: index h is [h:00, h+1:00).
# A scalar instead of a list means "the same in every window".
# Units: EVs per hour per EVCS (arrival rates), hours (durations), kW (rate_kw).
# duration_mean_h / duration_std_h are the Gaussian's parameters BEFORE truncation to
# [duration_min_h, duration_max_h]; a duration is drawn for the window of the EV's arrival.

public:
  n_stations: 260387          # paper section 4: 1 public EVCS per 9.9 EVs (IEA)
  rate_kw: 24.0               # paper section 4: average public EVCS rate (IEA)
  sample_stations: null       # simulate every public EVCS
  arrival_rate_per_h: [0.0248, 0.0411, 0.0135, 0.0652, 0.0881, 0.0726,     # 00-05
                       0.145, 0.157, 0.211, 0.209, 0.249, 0.325,           # 06-11
                       0.405, 0.468, 0.471, 0.452, 0.382, 0.324,           # 12-17
                       0.248, 0.209, 0.18, 0.136, 0.0843, 0.0381]          # 18-23
  duration_mean_h: [3.0, 3.0, 3.0, 3.0, 3.0,                              # 00-04 overnight
                    4.0, 4.0, 4.0, 4.0,                                    # 05-08 commuters
                    2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0,                     # 09-15 daytime
                    2.0, 2.0, 2.0, 2.0,                                    # 16-19 evening
                    3.0, 3.0, 3.0, 3.0]                                    # 20-23 night
  duration_std_h: [2.0, 2.0, 2.0, 2.0, 2.0,
                   2.5, 2.5, 2.5, 2.5,
                   1.2, 1.2, 1.2, 1.2, 1.2, 1.2, 1.2,
                   1.5, 1.5, 1.5, 1.5,
                   2.0, 2.0, 2.0, 2.0]
  duration_min_h: 0.25
  duration_max_h: 12.0

private:
  n_stations: 2320056         # paper section 4: 9 private EVCS per 10 EVs (IEA), "over 2.3 million"
  rate_kw: 7.2                # assumption: Level 2 home charger, 240 V x 30 A
  sample_stations: 250000     # simulate a random sample, counts scaled by 2320056 / 250000
  arrival_rate_per_h: [0.0142, 0.0054, 0.00276, 0.0127, 0.0101, 0.00524,  # 00-05
                       0.00462, 0.00412, 0.00515, 0.00454, 0.00497, 0.0059, # 06-11
                       0.0066, 0.00783, 0.00969, 0.0134, 0.0283, 0.0589,    # 12-17
                       0.047, 0.0573, 0.0489, 0.0472, 0.0441, 0.0396]       # 18-23
  duration_mean_h: [2.5, 2.5, 2.5, 2.5, 2.5, 2.5,                         # 00-05 night
                    2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, # 06-16 daytime
                    3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0]                     # 17-23 after work
  duration_std_h: [1.2, 1.2, 1.2, 1.2, 1.2, 1.2,
                   1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0,
                   1.5, 1.5, 1.5, 1.5, 1.5, 1.5, 1.5]
  duration_min_h: 0.5
  duration_max_h: 10.0
