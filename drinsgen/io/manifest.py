"""Manifests of the named benchmark datasets, and their verification.

A benchmark split (``drinsgen benchmark=NAME split=SPLIT size=SIZE``) is a dataset with a
name; its manifest, kept in the repository (``datasets/manifests/NAME-vVERSION-SPLIT-SIZE.json``,
installed as ``drinsgen.manifests``), records what the dataset is: the name, version,
split and size, the drinsgen and data versions that made it, its config hash, and per
shard the number of runs, the file size and the content digest of every array
(:func:`drinsgen.io.digest.shard_digest`: sha256 of values, not of the HDF5 bytes, which
carry timestamps), with one digest over all of them.

``drinsgen-verify PATH`` checks a generated or downloaded copy against its manifest shard by
shard and names what differs::

    drinsgen-verify datasets/paper-test-mini                 # finds the manifest by the stored config
    drinsgen-verify datasets/paper-test-mini --manifest M.json
    python -m drinsgen.io.manifest --write datasets/paper-test-mini   # (re)make its manifest
"""

from __future__ import annotations

import argparse
import difflib
import glob
import hashlib
import json
import os
import re
import sys

from .digest import shard_digest

#: where the repository keeps the manifests (next to the package in a clone or an editable
#: install); an installed wheel has them as the package data of ``drinsgen.manifests``
REPO_MANIFESTS = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                              "datasets", "manifests")


def manifest_name(benchmark: dict) -> str:
    """``NAME-vVERSION-SPLIT-SIZE.json`` of a stored config's ``benchmark`` section.

    Parameters
    ----------
    benchmark : dict
        The section (or a manifest): ``name``, ``version``, ``split``, ``size``.
    """
    return f"{benchmark['name']}-v{benchmark['version']}-{benchmark['split']}-{benchmark['size']}.json"


def find_manifest(benchmark: dict) -> str:
    """The path of the shipped manifest of a benchmark split: in the repository's
    ``datasets/manifests``, else in the installed package data ``drinsgen.manifests``.

    Parameters
    ----------
    benchmark : dict
        A stored config's ``benchmark`` section (:func:`manifest_name`).

    Raises
    ------
    FileNotFoundError
        No such manifest, naming where it looked.
    """
    name = manifest_name(benchmark)
    places = [os.path.join(REPO_MANIFESTS, name)]
    try:
        from importlib.resources import files
        places.append(str(files("drinsgen.manifests") / name))
    except (ModuleNotFoundError, TypeError):
        pass
    for p in places:
        if os.path.exists(p):
            return p
    raise FileNotFoundError(f"no manifest {name} (looked in {', '.join(places)}); pass --manifest")


def _shards(path: str) -> list[str]:
    if os.path.isfile(path):
        return [path]
    if not os.path.isdir(path):
        raise FileNotFoundError(f"{path}: no such file or folder; allowed: a dataset folder "
                                "(shard-*.h5) or one shard")
    files = sorted(glob.glob(os.path.join(path, "shard-*.h5")))
    if not files:
        from .data import no_shards_error  # torch with it: only on this error's path
        raise no_shards_error(path)
    return files


def _open(path: str):
    """``h5py.File(path)``, or a ``ValueError`` naming the file (h5py's own message for a
    truncated file does not)."""
    import h5py
    try:
        return h5py.File(path, "r")
    except OSError as ex:
        raise ValueError(f"{path}: not a readable HDF5 file (truncated or foreign): "
                         f"{' '.join(str(ex).split())}") from None


def _digest(path: str) -> dict:
    """:func:`shard_digest` of a file that opens (:func:`_open`), naming it if reading fails."""
    with _open(path):
        pass
    try:
        return shard_digest(path)
    except (OSError, KeyError) as ex:  # a corrupt chunk inside a file whose header reads
        raise ValueError(f"{path}: unreadable array (corrupt file): {' '.join(str(ex).split())}") from None


def read_manifest(path: str) -> dict:
    """The manifest in JSON file ``path``; ``ValueError`` naming it when it is not one.

    Parameters
    ----------
    path : str
        A manifest, as written by ``drinsgen-verify --write``.
    """
    try:
        with open(path) as fh:
            manifest = json.load(fh)
    except IsADirectoryError:
        raise ValueError(f"{path}: a folder; allowed: a manifest file (JSON)") from None
    except UnicodeDecodeError as ex:
        raise ValueError(f"{path}: not a manifest (not text: {ex.reason}); allowed: a JSON file "
                         "written by drinsgen-verify --write") from None
    except json.JSONDecodeError as ex:
        raise ValueError(f"{path}: not a manifest (not JSON: {ex.msg} at line {ex.lineno}); allowed: "
                         "a JSON file written by drinsgen-verify --write") from None
    missing = [k for k in ("shards", "config_hash") if not isinstance(manifest, dict) or k not in manifest]
    if missing:
        raise ValueError(f"{path}: not a manifest (no {missing[0]!r}); allowed: a JSON file written by "
                         "drinsgen-verify --write")
    return manifest


def _combined(shards: dict) -> str:
    h = hashlib.sha256(json.dumps({k: v["arrays"] for k, v in shards.items()}, sort_keys=True).encode())
    return h.hexdigest()


def make_manifest(path: str) -> dict:
    """The manifest of the dataset at ``path``: its benchmark's name, version, split and
    size, the versions and config hash, and per shard its runs, bytes and array digests
    (:func:`~drinsgen.io.digest.shard_digest`), with their combined content digest.

    Parameters
    ----------
    path : str
        A folder of shards, or one shard.

    Returns
    -------
    dict: the manifest, as ``drinsgen-verify --write`` stores it.
    """
    import yaml
    files = _shards(path)
    with _open(files[0]) as f:
        attrs = dict(f.attrs)
    config = yaml.safe_load(attrs["config"])
    bench = config.get("benchmark") or {}
    from .. import DATA_VERSION
    shards = {}
    for p in files:
        with _open(p) as f:
            n = int(f.attrs["n_trajectories"])
        shards[os.path.basename(p)] = {"n_runs": n, "bytes": os.path.getsize(p), "arrays": _digest(p)}
    return {"name": bench.get("name"), "version": bench.get("version"), "split": bench.get("split"),
            "size": bench.get("size"), "drinsgen_version": str(attrs["drinsgen_version"]),
            "data_version": DATA_VERSION, "config_hash": str(attrs["config_hash"]),
            "n_runs": sum(s["n_runs"] for s in shards.values()),
            "content_digest": _combined(shards), "shards": shards}


def verify(path: str, manifest: dict) -> list[str]:
    """What differs between the dataset at ``path`` and ``manifest``: one line per
    differing shard, array or config hash (empty: the copy is the manifest's).

    Parameters
    ----------
    path : str
        A folder of shards, or one shard.
    manifest : dict
        The manifest to check against (:func:`read_manifest`).

    Returns
    -------
    list of str: the differences (a shard missing or extra, incomplete, of another config
    hash; an array missing, extra or with another digest).
    """
    out = []
    files = {os.path.basename(p): p for p in _shards(path)}
    want = manifest["shards"]
    for name in sorted(set(files) - set(want)):
        out.append(f"{name}: not in the manifest")
    for name in sorted(set(want) - set(files)):
        out.append(f"{name}: missing")
    for name in sorted(set(files) & set(want)):
        with _open(files[name]) as f:
            have_hash = str(f.attrs.get("config_hash", "none"))
            if have_hash != manifest["config_hash"]:
                out.append(f"{name}: config hash {have_hash} (manifest: {manifest['config_hash']})")
            if not f.attrs.get("complete", False):
                out.append(f"{name}: not complete")
        have = _digest(files[name])
        for array in sorted(set(have) | set(want[name]["arrays"])):
            if array not in have:
                out.append(f"{name}: {array}: missing")
            elif array not in want[name]["arrays"]:
                out.append(f"{name}: {array}: not in the manifest")
            elif have[array] != want[name]["arrays"][array]:
                out.append(f"{name}: {array}: differs")
    return out


def _benchmark_of(path: str) -> dict:
    import yaml
    first = _shards(path)[0]
    with _open(first) as f:
        if "config" not in f.attrs:
            raise ValueError(f"{first}: not a drinsgen shard (no 'config' attribute)")
        bench = (yaml.safe_load(f.attrs["config"]) or {}).get("benchmark") or {}
    if not bench:
        raise ValueError(f"{path}: not a benchmark dataset (its config has no benchmark section); "
                         "pass --manifest")
    return bench


class _Parser(argparse.ArgumentParser):
    """argparse with the commands' one-line errors: ``drinsgen-verify: --manfest: unknown
    option; did you mean --manifest? allowed: …`` and exit status 2 (argparse's own status),
    without the usage lines."""

    def error(self, message):
        options = sorted(o for a in self._actions for o in a.option_strings if o.startswith("--"))
        m = re.match(r"unrecognized arguments: (.*)", message)
        if m:
            arg = m.group(1).split()[0]
            if arg.startswith("-"):
                close = difflib.get_close_matches(arg.split("=", 1)[0], options, n=1)
                hint = f"did you mean {close[0]}? " if close else ""
                message = f"{arg}: unknown option; {hint}allowed: {', '.join(options)}"
            else:
                message = f"{arg}: one path only; allowed: PATH [{' | '.join(options)}]"
        elif "required" in message:
            message = f"{message}; allowed: drinsgen-verify PATH [--manifest FILE] [--write]"
        print(f"{self.prog}: {message}", file=sys.stderr, flush=True)
        sys.exit(2)


def main(argv=None) -> int:
    """``drinsgen-verify PATH [--manifest FILE] [--write]``: check a dataset against its
    manifest (the shipped one of its benchmark split by default), or write its manifest.

    Parameters
    ----------
    argv : list of str, optional
        The arguments; default ``sys.argv[1:]``.

    Returns
    -------
    int: the exit status, 0 the copy matches (or the manifest was written), 1 it differs,
    2 bad input, 130 interrupted.
    """
    ap = _Parser(prog="drinsgen-verify", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Exit status: 0 the copy matches, 1 it differs, 2 bad input.")
    ap.add_argument("path", help="a dataset folder (shard-*.h5) or one shard")
    ap.add_argument("--manifest", help="the manifest to check against (default: the shipped "
                                       "one named by the dataset's benchmark, split and size)")
    ap.add_argument("--write", action="store_true", help="write the dataset's manifest instead "
                                                         "(to --manifest or datasets/manifests/)")
    a = ap.parse_args(argv)
    try:
        if a.write:
            m = make_manifest(a.path)
            target = a.manifest or os.path.join(REPO_MANIFESTS, manifest_name(m))
            os.makedirs(os.path.dirname(os.path.abspath(target)), exist_ok=True)
            with open(target, "w") as fh:
                json.dump(m, fh, indent=1, sort_keys=True)
                fh.write("\n")
            print(f"{target}: {len(m['shards'])} shard(s), {m['n_runs']} runs, content {m['content_digest'][:16]}")
            return 0
        target = a.manifest or find_manifest(_benchmark_of(a.path))
        if not os.path.exists(target):
            raise FileNotFoundError(f"{target}: no such manifest file")
        manifest = read_manifest(target)
        diff = verify(a.path, manifest)
    except (FileNotFoundError, ValueError, OSError) as ex:
        print(f"drinsgen-verify: {' '.join(str(ex).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("drinsgen-verify: interrupted (Ctrl-C); nothing was written", file=sys.stderr)
        return 130
    label = f"{manifest.get('name')}-v{manifest.get('version')}-{manifest.get('split')}-{manifest.get('size')}"
    if diff:
        print(f"{a.path}: differs from {label} ({target}):")
        print("\n".join(f"  {line}" for line in diff))
        return 1
    print(f"{a.path}: matches {label}: {len(manifest['shards'])} shard(s), {manifest['n_runs']} runs, "
          f"content {manifest['content_digest'][:16]}")
    return 0


__all__ = ["REPO_MANIFESTS", "manifest_name", "find_manifest", "read_manifest", "make_manifest",
           "verify", "main"]


if __name__ == "__main__":
    sys.exit(main())
