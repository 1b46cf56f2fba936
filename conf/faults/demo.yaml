# paper_mc squeezed into the default 3 h run: onsets in [1 h, 2 h], a quarter fault-free.
defaults:
  - paper_mc
  - _self_
onset_window_h: [1.0, 2.0]
fault_fraction: 0.75
