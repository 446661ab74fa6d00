/**:
  ros__parameters:
    output: /work/main/reports/2026-12-22-link/d_mixed_0ms/bag
    case_hash: 04ecc2518be8f65f06da700663f038770aad2cb36faadc7fc9a703ccfc5917dc
