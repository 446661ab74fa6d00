evshield_recorder:
  ros__parameters:
    output: bag                 # bag folder (created; must not hold a bag already)
    topics: [""]                # only these topics; [""] records every topic
    exclude: ["/parameter_events"]
    discovery_period_s: 0.1     # graph poll period, s
    flush_period_s: 0.5         # longest time a message stays in memory, s (SIGKILL loses at most this)
    chunk_size: 262144          # bytes; a chunk is also closed when it grows past this
    depth: 1000                 # subscription queue depth
    compression: zstd           # zstd | lz4 | none
    diag_period_s: 1.0          # wall time between /diagnostics messages (its match counts), s
