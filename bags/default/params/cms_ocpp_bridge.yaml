/**:
  ros__parameters:
    delay_mode: fixed
    delay_s: 0.0
    delay_mean_s: 0.0
    delay_std_s: 0.0
    delay_max_s: 0.0
    delay_per: bus
    uncertainty: 0.0
    uncertainty_per_frame: true
    seed: 1
    ev_fleet_mw: 2064.0
    resource_cap_mw: 0.0
    cluster_evs: 0
    ev_rate_kw: 24.0
