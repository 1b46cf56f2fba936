every_s: 60.0            # decimation of the (B, T, …) arrays; verdicts use the full rate
truth: false             # also store the true error states /truth/x
compression: gzip        # gzip | lzf | none
compression_level: 4
chunk_trajectories: 64
chunk_samples: 256
