# StoreSettings' defaults (drinsgen/io/storage.py): the (B, T, …) arrays every 60 s as the
# value at each interval's end, the observations at the same interval, gzip level 4;
# verdicts always use the full filter rate.
