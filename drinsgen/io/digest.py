"""Content digests of drinsgen shards: what the data are, not how the file was written.

A shard's HDF5 bytes carry its creation time and generation timings, so two bit-identical
datasets never have the same file hash.  :func:`shard_digest` hashes every dataset's
values instead (sha256 of its dtype, shape and bytes), so two generations of one
configuration and seed, on any machine, batch size or thread count, have equal digests;
and one changed value names the array it is in.

    python -m drinsgen.io.digest DIR_OR_SHARD [...]          # JSON of every shard's digests
    python -m drinsgen.io.digest --compare A.json B.json     # the arrays that differ
"""

from __future__ import annotations

import argparse
import glob
import hashlib
import json
import os
import sys

import h5py
import numpy as np


def array_digest(a: np.ndarray) -> str:
    """sha256 (hex, 16 characters) of an array's dtype, shape and values.

    Parameters
    ----------
    a : array_like
        Any array (an object array, such as HDF5 strings, is hashed by its values' repr).

    Returns
    -------
    str: 16 hexadecimal characters.
    """
    a = np.ascontiguousarray(np.asarray(a))
    h = hashlib.sha256(repr((a.dtype.str, a.shape)).encode())
    h.update(a.tobytes() if a.dtype.kind != "O" else repr(a.tolist()).encode())
    return h.hexdigest()[:16]


def shard_digest(path: str) -> dict[str, str]:
    """{dataset path: digest} for every dataset in the HDF5 file ``path``.

    Parameters
    ----------
    path : str
        An HDF5 file (a shard).

    Returns
    -------
    dict of str to str: :func:`array_digest` of every dataset, keyed by its path in the file.
    """
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = array_digest(obj[()])
        f.visititems(visit)
    return out


def digests(paths) -> dict[str, dict[str, str]]:
    """{``folder/…/shard-…h5``: :func:`shard_digest`} for shard files or folders searched
    recursively; a key is the shard's path from its argument's own folder name on, so two
    copies of a dataset compare key by key, and two shards may not share a key.

    Parameters
    ----------
    paths : iterable of str
        Shard files or folders.

    Returns
    -------
    dict of str to dict: per shard key, its :func:`shard_digest`.

    Raises
    ------
    ValueError
        Two shards with the same key.
    """
    out = {}
    for p in paths:
        p = os.path.abspath(p)
        if os.path.isdir(p):
            files = sorted(glob.glob(os.path.join(p, "**", "shard-*.h5"), recursive=True))
            base = os.path.dirname(p)
        else:
            files, base = [p], os.path.dirname(os.path.dirname(p))
        for f in files:
            key = os.path.relpath(f, base)
            if key in out:
                raise ValueError(f"{f}: a second shard with the key {key!r}; digest the "
                                 "folders separately")
            out[key] = shard_digest(f)
    return out


def differences(a: dict, b: dict) -> list[str]:
    """The shards and arrays whose digests differ between two :func:`digests` results.

    Parameters
    ----------
    a, b : dict
        Two :func:`digests` results.

    Returns
    -------
    list of str: ``shard: only in the first/second`` or ``shard: array``, sorted.
    """
    out = []
    for shard in sorted(set(a) | set(b)):
        if shard not in a or shard not in b:
            out.append(f"{shard}: only in {'the second' if shard not in a else 'the first'}")
            continue
        for name in sorted(set(a[shard]) | set(b[shard])):
            if a[shard].get(name) != b[shard].get(name):
                out.append(f"{shard}: {name}")
    return out


def main(argv=None) -> int:
    """``python -m drinsgen.io.digest``: print the digests of shards as JSON, or compare two
    such JSON files (``--compare``).

    Parameters
    ----------
    argv : list of str, optional
        The arguments; default ``sys.argv[1:]``.

    Returns
    -------
    int: the exit status, 0 (with ``--compare``: 0 identical, 1 they differ).
    """
    ap = argparse.ArgumentParser(prog="python -m drinsgen.io.digest", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("paths", nargs="+", help="shard files or folders (or two JSON files with --compare)")
    ap.add_argument("--compare", action="store_true", help="compare two JSON digest files")
    a = ap.parse_args(argv)
    if a.compare:
        if len(a.paths) != 2:
            ap.error("--compare takes two JSON files")
        first, second = (json.load(open(p)) for p in a.paths)
        diff = differences(first, second)
        print("\n".join(diff) if diff else f"identical: {len(first)} shards")
        return 1 if diff else 0
    json.dump(digests(a.paths), sys.stdout, indent=1, sort_keys=True)
    print()
    return 0


__all__ = ["array_digest", "shard_digest", "digests", "differences", "main"]


if __name__ == "__main__":
    sys.exit(main())
