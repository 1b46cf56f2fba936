# Every unmodelled error source of a navigation-grade marine DRINS pair, at the values of
# docs/error_sources.md (residuals after calibration; 1-sigma of per-run constants unless
# said), which are ErrorSources' defaults (drinsgen/model/realism.py). The filter keeps the
# paper's model. One source at a time: realism.sources=[flexure].
sources: [scale_factor, misalignment, gimbal, thermal, flicker, flexure, data]
