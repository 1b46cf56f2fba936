# StoreSettings' defaults (drinsgen/io/storage.py): the (B, T, …) arrays every 60 s as the
# value at each interval's end, the observations at the same interval, HDF5's shuffle and
# deflate filters (each chunk deflated by ISA-L at level 1);
# verdicts always use the full filter rate.
