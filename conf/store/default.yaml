every_s: 60.0            # decimation of the (B, T, …) arrays; verdicts use the full rate
z_every_s: null          # interval of /observations/z (s); null: the same as every_s
reduce: sample           # sample (the value at each interval's end) | mean (the interval's mean)
truth: false             # also store the true error states /truth/x
compression: gzip        # gzip | lzf | none
compression_level: 4
chunk_trajectories: 64
chunk_samples: 256
