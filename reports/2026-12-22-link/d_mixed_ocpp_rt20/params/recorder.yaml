/**:
  ros__parameters:
    output: /work/main/reports/2026-12-22-link/d_mixed_ocpp_rt20/bag
