defaults:
  - rnstf
  - _self_
variant: stf
