"""One-line errors for the ``drinsgen`` and ``drinseval`` commands.

A bad value stops with one line on stderr, ``<prog>: <field>: <what is wrong>; allowed: …``,
and exit status 2; Hydra's own composition errors (an unknown key, an unknown preset) are
folded into one line too (exit status 1, as Hydra gives). ``HYDRA_FULL_ERROR=1`` leaves
everything to Hydra: the full traceback.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import re
import sys
import typing

#: what the commands report as one line; anything else is a bug and keeps its traceback
USER_ERRORS = (ValueError, FileNotFoundError, FileExistsError)  # DatasetError is a ValueError


def full_error() -> bool:
    return os.environ.get("HYDRA_FULL_ERROR", "") not in ("", "0")


def user_errors(prog: str):
    """Decorate a Hydra task function: a user error becomes ``prog: message`` and exit 2."""
    def wrap(task):
        @functools.wraps(task)
        def run(cfg):
            _release()
            if full_error():
                return task(cfg)
            try:
                return task(cfg)
            except USER_ERRORS as ex:
                message = str(ex).strip() or type(ex).__name__
                print(f"{prog}: {' '.join(message.split())}", file=sys.stderr, flush=True)
                sys.exit(2)
        return run
    return wrap


class _HeldStderr:
    """Holds what is written to stderr before the job starts (Hydra composes the config and
    reports its errors there); once released it writes straight through."""

    def __init__(self, real):
        self.real = real
        self.held: list[str] = []
        self.released = False

    def write(self, s):
        if self.released:
            return self.real.write(s)
        self.held.append(s)
        return len(s)

    def flush(self):
        if self.released:
            self.real.flush()

    def __getattr__(self, name):
        return getattr(self.real, name)


_held: _HeldStderr | None = None


def _release() -> None:
    """The job has started: put the real stderr back and pass on what was held."""
    global _held
    if _held is not None and not _held.released:
        _held.released = True
        sys.stderr = _held.real
        sys.stderr.write("".join(_held.held))
        sys.stderr.flush()


def one_line(text: str) -> str:
    """Hydra's multi-line composition error as one line."""
    parts, options = [], []
    for line in text.splitlines():
        if line.startswith("Config search path"):
            break  # where Hydra looked: not needed to fix the command line
        if not line.strip() or "HYDRA_FULL_ERROR" in line:
            continue
        if line.startswith("\t"):  # 'Available options in ...:' are tab-indented
            options.append(line.strip())
        elif line.startswith(" ") and ("full_key:" in line or "object_type=" in line):
            continue  # OmegaConf's detail lines
        else:
            parts.append(line.strip())
    out = " ".join(parts)
    if options:
        out += " " + ", ".join(options)
    return out


def unknown_override(text: str, schema) -> str | None:
    """For Hydra's "Could not override 'k'. … Key '…' not in '…'" (a misspelt key on the
    command line): the key, the closest allowed one and every key allowed there, from the
    structured config ``schema``; None for any other error, or a key the schema cannot place."""
    m = re.search(r"Could not override '([\w.]+)'", text)
    if schema is None or not m or "not in" not in text:
        return None
    from .schema import unknown_key
    key = m.group(1)
    node = schema
    for part in key.split(".")[:-1]:
        try:
            node = typing.get_type_hints(node).get(part)
        except Exception:  # a type the hints cannot resolve: leave the message to Hydra
            return None
        if not dataclasses.is_dataclass(node):
            return None
    return unknown_key(key, node)


def run_hydra(prog: str, hydra_main, schema=None) -> None:
    """Run a ``@hydra.main`` function; a composition error is printed as one line (an
    unknown key with the allowed ones, from the structured config ``schema``)."""
    global _held
    if full_error() or {"-m", "--multirun"} & set(sys.argv[1:]):
        # a sweep's jobs may run in other processes: nothing would release stderr here
        return hydra_main()
    real = sys.stderr
    _held = _HeldStderr(real)
    sys.stderr = _held
    try:
        hydra_main()
    except SystemExit as ex:
        if not _held.released and ex.code not in (0, None):
            sys.stderr = real
            _held.released = True
            text = "".join(_held.held)
            if "Traceback" in text:  # not a composition error: keep what Hydra printed
                real.write(text)
            else:
                print(f"{prog}: {unknown_override(text, schema) or one_line(text)}", file=real, flush=True)
            raise
        raise
    finally:
        _release()
        sys.stderr = real
