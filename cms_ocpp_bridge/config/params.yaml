cms_ocpp_bridge:
  ros__parameters:
    # ev_buses: [...]            # default: the case file's EV buses (offline_synthesis/case/new_england.yaml)
    clusters_per_bus: [4]        # one value for all buses, or one per bus
    # ev_capacity_mw: []           # [] = ev_fleet_mw spread by load (cluster limits)   (rcl cannot read empty lists: leave commented)
    # ev_capacity_mvar: []   (rcl cannot read empty lists: leave commented)
    ev_fleet_mw: 2064.0
    delay_mode: fixed            # 'fixed' or 'gaussian'
    delay_s: 0.0                 # fixed delay, s
    delay_mean_s: 0.005          # Gaussian delay, truncated to [0, delay_max_s], s
    delay_std_s: 0.0025
    delay_max_s: 0.01
    delay_per: bus               # 'bus' (P and Q together) or 'channel'
    uncertainty: 0.0             # multiplicative, half-width (0.05 = +/-5 %)
    uncertainty_per_frame: true
    resource_cap_mw: 0.0         # total |P| available, MW (0 = no cap)
    # baseline_p_mw: []            # set-point baseline per bus, MW ([] = 0)   (rcl cannot read empty lists: leave commented)
    cluster_evs: 0               # whole clusters of this many EVs (paper 5.4: 10); 0 = no quantization
    ev_rate_kw: 24.0             # charging / V2G rate per EV, kW (cluster unit = cluster_evs x this)
    seed: 0
    ocpp_mode: template          # 'template', 'dataclass' or 'off'
    validate_every: 0            # schema-validate every n-th batch (0 = templates only)
    diag_period_s: 1.0
    transport: none              # 'none' (modelled here) or 'websocket' (OCPP 2.1 CSMS, evcs_sim stations)
    stations_per_bus: 1          # websocket: one charging station per cluster
    security_profile: 2          # websocket: 1 plain ws (loopback only), 2 TLS + Basic auth, 3 mutual TLS
    pki_dir: ''                  # websocket, profiles 2 and 3: the run's PKI folder (cms_ocpp_bridge.pki)
    port: 0                      # websocket: TCP port on 127.0.0.1 (0 = any free port)
    answer_timeout_s: 0.25       # websocket: a round waits this long for the stations' reports, wall s
    stations_timeout_s: 30.0     # websocket: wait this long for every station to boot, s
    reject_hold_frames: 50       # websocket: frames a station that answered Rejected gets no share
    link_stats_file: ''          # websocket: link statistics (JSON) written here at exit
