defaults:
  - rnstf
  - _self_
variant: kf
