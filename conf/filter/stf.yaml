# The strong tracking filter without the residual normalisation, with the RN-STF's
# other settings.
variant: stf
