"""Storage and reading: the HDF5 shard format (:mod:`.storage`), the dataset reader
(:mod:`.data`) and the definitions every scorer shares (:mod:`.definitions`).

This room is what :mod:`drinsgen.evaluate` (and any user's scorer) depends on: the format,
not the generator.
"""
