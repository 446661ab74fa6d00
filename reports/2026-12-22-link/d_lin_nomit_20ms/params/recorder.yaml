/**:
  ros__parameters:
    output: /work/main/reports/2026-12-22-link/d_lin_nomit_20ms/bag
