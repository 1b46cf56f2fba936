# No error source outside the paper's model: the truth and the filter share one model
# (ErrorSources' default: no source).
