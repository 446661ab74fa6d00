/**:
  ros__parameters:
    output: /work/main/reports/2026-12-22-link/d_lin_mixed_rt_20ms/bag
