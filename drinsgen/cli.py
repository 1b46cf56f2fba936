"""One error style for the commands ``drinsgen``, ``drinseval``, ``drinsgen-detect`` and
``drinsgen-verify``.

A user error stops with one line on stderr, ``<prog>: <field or file>: <what is wrong>;
allowed: …``, and exit status 2: a bad value, a missing or unreadable file, and Hydra's own
composition errors (a misspelt key, with the closest allowed one; a value of the wrong type;
a name outside a choice; an unknown preset), folded into that form here.  Ctrl-C (SIGINT)
stops with one line saying what was left behind, and exit status 130 (128 + SIGINT, the
shell's convention).  ``HYDRA_FULL_ERROR=1`` leaves everything to Hydra: the full traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import functools
import os
import re
import signal
import sys
import threading
import typing

#: what the commands report as one line; anything else is a bug and keeps its traceback
USER_ERRORS = (ValueError, FileNotFoundError, FileExistsError)  # DatasetError is a ValueError
#: the exit status of a user error (argparse's, and the commands' documented one)
USER_ERROR_STATUS = 2
#: the exit status after Ctrl-C: 128 + SIGINT, what a shell reports for a job it interrupted
INTERRUPTED_STATUS = 130


#: set by the SIGINT handler, cleared once the interrupt has been reported: a Ctrl-C raised
#: where Python swallows exceptions (a weakref or ``__del__`` callback prints "Exception
#: ignored" and goes on) is raised again at the next :func:`check_interrupt`
_interrupt_requested = False


def _on_sigint(signum, frame):
    global _interrupt_requested
    _interrupt_requested = True
    raise KeyboardInterrupt


def install_interrupt_handler() -> None:
    """Take SIGINT (Ctrl-C): record the request and raise ``KeyboardInterrupt`` at once, as
    Python's default handler does, so that :func:`check_interrupt` can raise it again if it
    was swallowed.  Only in the main thread (the only one that may set a handler)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _on_sigint)


def check_interrupt() -> None:
    """Raise ``KeyboardInterrupt`` once if a Ctrl-C arrived and has not been reported: a long
    loop calls this at each of its steps (the pipeline at each chunk)."""
    global _interrupt_requested
    if _interrupt_requested:
        _interrupt_requested = False
        raise KeyboardInterrupt


def full_error() -> bool:
    return os.environ.get("HYDRA_FULL_ERROR", "") not in ("", "0")


def fail(prog: str, message: str) -> typing.NoReturn:
    """Print ``prog: message`` as one line on stderr and exit with status 2."""
    message = " ".join(str(message).split())
    print(f"{prog}: {message}", file=sys.stderr, flush=True)
    sys.exit(USER_ERROR_STATUS)


def interrupted(prog: str, what: str = "") -> typing.NoReturn:
    """Print ``prog: interrupted (Ctrl-C)[; what]`` as one line on stderr and exit 130."""
    print(f"{prog}: interrupted (Ctrl-C){'; ' + what if what else ''}", file=sys.stderr, flush=True)
    sys.exit(INTERRUPTED_STATUS)


def is_user_error(ex: BaseException) -> bool:
    """A mistake in the command line or its files, not a bug: one of :data:`USER_ERRORS`, or an
    ``OSError`` that names its file (a permission, a full disk)."""
    return isinstance(ex, USER_ERRORS) or (isinstance(ex, OSError) and bool(ex.filename))


def user_errors(prog: str, on_interrupt=None):
    """Decorate a Hydra task function: a user error becomes ``prog: message`` and exit 2,
    Ctrl-C one line and exit 130.

    Parameters
    ----------
    prog : str
        The command's name, the first word of each message.
    on_interrupt : callable, optional
        ``on_interrupt(cfg) -> str``: what the interrupted run left behind, said after
        "interrupted (Ctrl-C)"; called once the task has unwound (its cleanup has run).
    """
    def wrap(task):
        @functools.wraps(task)
        def run(cfg):
            global _interrupt_requested
            _release()
            install_interrupt_handler()
            if full_error():
                return task(cfg)
            try:
                return task(cfg)
            except KeyboardInterrupt:
                _interrupt_requested = False
                what = ""
                if on_interrupt is not None:
                    try:
                        what = on_interrupt(cfg)
                    except Exception:  # the note is a courtesy: never a traceback instead
                        what = ""
                interrupted(prog, what)
            except Exception as ex:
                if not is_user_error(ex):
                    raise
                fail(prog, str(ex).strip() or type(ex).__name__)
        return run
    return wrap


def check_keys(cfg, schema, prefix: str = "") -> None:
    """Refuse a key that the structured config ``schema`` does not declare (``+datset=x``
    appends past Hydra's schema check): ``ValueError`` with the closest allowed key.

    Parameters
    ----------
    cfg : DictConfig or dict
        The composed config (the task's, without the ``hydra`` node).
    schema : dataclass type
        Its structured config.
    prefix : str
        The dotted path of ``cfg`` in the whole config ("" at the top).
    """
    from omegaconf import DictConfig, OmegaConf

    if isinstance(cfg, DictConfig):
        cfg = OmegaConf.to_container(cfg, resolve=False, throw_on_missing=False)
    names = {f.name for f in dataclasses.fields(schema)}
    hints = typing.get_type_hints(schema)
    for key, value in cfg.items():
        dotted = f"{prefix}{key}"
        if key not in names:
            raise ValueError(unknown_key(dotted, schema))
        if dataclasses.is_dataclass(hints.get(key)) and isinstance(value, dict):
            check_keys(value, hints[key], dotted + ".")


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


def comma_choices(allowed, plural: str):
    """An argparse ``type`` for a comma-separated list drawn from ``allowed``: the names as a
    tuple (blanks around them dropped); an unknown name, or none, is refused naming
    ``allowed`` ("harbour: the tiers are paper, sweep, realistic")."""
    def parse(text: str) -> tuple:
        names = tuple(t.strip() for t in text.split(",") if t.strip())
        unknown = [t for t in names if t not in allowed]
        if unknown or not names:
            raise argparse.ArgumentTypeError(
                f"{', '.join(unknown) or 'none given'}: the {plural} are {', '.join(allowed)}")
        return names
    return parse


def one_line(text: str) -> str:
    """Hydra's multi-line composition error as one line."""
    parts, options = [], []
    for line in text.splitlines():
        if line.startswith("Config search path"):
            break  # where Hydra looked: not needed to fix the command line
        if not line.strip() or "HYDRA_FULL_ERROR" in line or line.startswith("To append to your config"):
            continue  # the '+key' advice is wrong for a misspelt key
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


def unknown_key(key: str, node) -> str:
    """``key: unknown key; [did you mean …? ]allowed: …`` for a dotted ``key`` whose last
    part is not a field of the structured config class ``node``."""
    *path, leaf = key.split(".")
    names = sorted(f.name for f in dataclasses.fields(node))
    close = difflib.get_close_matches(leaf, names, n=1)
    hint = f"did you mean {'.'.join([*path, close[0]])}? " if close else ""
    return f"{key}: unknown key; {hint}allowed: {', '.join(names)}"


def unknown_key_message(ex) -> str | None:
    """For OmegaConf's "Key 'k' not in 'ImuSchema'": the field and the keys allowed there."""
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError
    node = getattr(ex, "object_type", None)
    if not (isinstance(ex, (ConfigKeyError, ConfigAttributeError))
            and dataclasses.is_dataclass(node)):
        return None
    return unknown_key(ex.full_key, node)


def unknown_override(text: str, schema) -> str | None:
    """For Hydra's "Could not override 'k'. … Key '…' not in '…'" (a misspelt key on the
    command line): the key, the closest allowed one and every key allowed there, from the
    structured config ``schema``; None for any other error, or a key the schema cannot place."""
    m = re.search(r"Could not override '([\w.]+)'", text)
    if schema is None or not m or "not in" not in text:
        return None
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


_KINDS = {"Integer": "an integer", "Float": "a number", "Boolean": "true or false",
          "String": "a string"}


def wrong_value(text: str) -> str | None:
    """Hydra's "Error merging override k=v" (a value of the wrong type, or a name outside a
    choice) as ``k: 'v' is not …; allowed: …``; None for any other error."""
    m = re.search(r"Error merging override ([^=\s]+)=(.*)", text)
    if not m:
        return None
    key, value = m.group(1).lstrip("+~"), m.group(2).strip()
    conv = re.search(r"Value '(.*)' of type '\w+' could not be converted to (\w+)", text)
    if conv:
        kind = _KINDS.get(conv.group(2), conv.group(2))
        return f"{key}: {conv.group(1)!r} is not {kind}; allowed: {kind}"
    choice = re.search(r"Invalid value '(.*)', expected one of \[(.*)\]", text)
    if choice:
        return f"{key}: {choice.group(1)!r} is not one of the choices; allowed: {choice.group(2)}"
    return None


def unknown_preset(text: str) -> str | None:
    """Hydra's "Could not find 'group/name'" (an unknown preset) as ``group: unknown preset
    'name' (no conf/group/name.yaml); allowed: …``; None for any other error."""
    m = re.search(r"Could not find '([\w/]+)/([^'/]+)'", text)
    if not m:
        return None
    group, name = m.groups()
    options = []
    if f"Available options in '{group}':" in text:
        listed = text.split(f"Available options in '{group}':", 1)[1].split("Config search path", 1)[0]
        options = [line.strip() for line in listed.splitlines() if line.startswith("\t")]
    close = difflib.get_close_matches(name, options, n=1)
    hint = f"did you mean {group}={close[0]}? " if close else ""
    return (f"{group}: unknown preset {name!r} (no conf/{group}/{name}.yaml); {hint}"
            f"allowed: {', '.join(options) or 'none'}")


def composition_error(text: str, schema=None) -> str:
    """What Hydra printed for a failed composition, as the commands' one line."""
    return (unknown_override(text, schema) or wrong_value(text) or unknown_preset(text)
            or one_line(text))


def run_hydra(prog: str, hydra_main, schema=None) -> None:
    """Run a ``@hydra.main`` function; a composition error is printed as one line (an
    unknown key with the closest and all allowed ones, from the structured config
    ``schema``) and exits with status 2; Ctrl-C before the task starts exits 130."""
    global _held
    if full_error():
        return hydra_main()
    if {"-m", "--multirun"} & set(sys.argv[1:]):
        # a sweep's jobs may run in other processes: nothing would release stderr here
        try:
            return hydra_main()
        except KeyboardInterrupt:
            interrupted(prog, "the shards completed before it are kept; re-run the sweep to make the rest")
    real = sys.stderr
    _held = _HeldStderr(real)
    sys.stderr = _held
    try:
        hydra_main()
    except KeyboardInterrupt:  # while Hydra composed, or before the task caught it
        _release()
        sys.stderr = real
        interrupted(prog)
    except SystemExit as ex:
        if not _held.released and ex.code not in (0, None):
            sys.stderr = real
            _held.released = True
            text = "".join(_held.held)
            if "Traceback" in text:  # not a composition error: keep what Hydra printed
                real.write(text)
                raise
            print(f"{prog}: {composition_error(text, schema)}", file=real, flush=True)
            raise SystemExit(USER_ERROR_STATUS) from None
        raise
    finally:
        _release()
        sys.stderr = real


__all__ = ["USER_ERRORS", "USER_ERROR_STATUS", "INTERRUPTED_STATUS", "full_error", "fail",
           "interrupted", "is_user_error", "user_errors", "check_keys", "comma_choices", "one_line", "unknown_key",
           "unknown_key_message", "unknown_override", "wrong_value", "unknown_preset",
           "composition_error", "run_hydra"]
