"""The one error boundary of every ``python -m tinav.*`` command, and the checks run before any work starts.

Every entry point ends in :func:`run`::

    if __name__ == "__main__":
        cli.run(main, EvalConfig)

which parses the command line with tyro, checks every numeric flag against the bounds declared on
its field (:func:`check_flags`), calls ``main`` and, inside :func:`boundary`, turns a known error
into one line on stderr, ``error: <message>``, and exit status 2. Known errors are bad input:
:class:`tinav.errors.InputError` (a bad flag, file, field or episode), an ``OSError`` on a file,
and the one-line ``SystemExit("...")`` messages. Anything else is a bug and keeps its traceback.

A bound is declared where the flag is, so the field, its docstring and its limits read together::

    num_envs: Annotated[int, cli.at_least(1)] = 8
    lr: Annotated[float, cli.above(0.0)] = 2.5e-4
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import sys
import tempfile
import typing
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tinav.errors import InputError

EXIT_INPUT = 2  # as argparse and tyro exit on a bad command line


# ---------------------------------------------------------------------------------------------
# The boundary
# ---------------------------------------------------------------------------------------------
def one_line(message: object) -> str:
    """``message`` as a single line (a multi-line message is joined with ``; ``)."""
    lines = [line.strip() for line in str(message).splitlines() if line.strip()]
    return "; ".join(lines)


def _message(e: BaseException) -> str:
    if isinstance(e, OSError) and e.strerror:
        where = e.filename if e.filename is not None else ""
        return f"{where}: {e.strerror}" if where else e.strerror
    return one_line(e) or type(e).__name__


@contextlib.contextmanager
def boundary() -> Iterator[None]:
    """Print a known error as ``error: <message>`` (one line, stderr) and exit 2; let any other exception through.

    ``SystemExit`` with a status (``None``, 0, an int) passes unchanged: ``--help`` and tyro's own
    parse errors keep their output and status.
    """
    try:
        yield
    except SystemExit as e:
        if e.code is None or isinstance(e.code, int):
            raise
        _fail(one_line(e.code))
    except (InputError, OSError) as e:
        _fail(_message(e))


def _fail(message: str) -> typing.NoReturn:
    message = message.removeprefix("error: ")
    tqdm = sys.modules.get("tqdm")
    for bar in list(getattr(getattr(tqdm, "tqdm", None), "_instances", ())):
        bar.close()  # a progress bar left mid-line would swallow the start of the error line
    sys.stdout.flush()
    print(f"error: {message}", file=sys.stderr, flush=True)
    raise SystemExit(EXIT_INPUT) from None


PROG: str | None = None
"""The command's name in ``--help``, set by the ``tinav`` console script (``tinav eval``)."""


def prog() -> str | None:
    """The command as the user typed it: ``tinav eval`` or ``python -m tinav.eval`` (not the module's file path)."""
    if PROG:
        return PROG
    argv = getattr(sys, "orig_argv", [])
    if "-m" in argv[:-1]:
        return f"python -m {argv[argv.index('-m') + 1]}"
    return None


def run(
    main: Callable[[Any], Any],
    config: type | dict[str, type],
    argv: Sequence[str] | None = None,
    description: str | None = None,
    defaults: Callable[[list[str]], tuple[Any, list[str]]] | None = None,
):
    """Parse ``argv`` (default: the command line) into ``config``, check its flags, and call ``main`` with it, in the boundary.

    Args:
        main: the command, called with the parsed config.
        config: a tyro dataclass, or ``{subcommand name: dataclass}``.
        argv: the arguments (default: ``sys.argv[1:]``).
        description: the ``--help`` text of a subcommand CLI.
        defaults: reads a config file's flag (``--config FILE``) out of the arguments: the config it gives,
            whose values the other flags override, and the remaining arguments.

    Returns:
        What ``main`` returns.
    """
    import tyro  # lazy: importing tinav.cli stays cheap for library code

    args = None if argv is None else list(argv)
    with boundary():
        if isinstance(config, dict):
            cfg = tyro.extras.subcommand_cli_from_dict(config, args=args, description=description, prog=prog())
        else:
            default = None
            if defaults is not None:
                default, args = defaults(list(sys.argv[1:] if args is None else args))
            cfg = tyro.cli(config, args=args, description=description, prog=prog(), default=default)
        check_flags(cfg)
        return main(cfg)


# ---------------------------------------------------------------------------------------------
# Flag bounds
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Bound:
    """Limits of a numeric flag, declared as ``Annotated[int, Bound(...)]`` metadata; ``None`` values are not checked."""

    low: float | None = None
    high: float | None = None
    strict: bool = False
    """The value must be above ``low``, not equal to it."""

    def problem(self, value: float) -> str | None:
        """Why ``value`` is out of bounds, or None."""
        if isinstance(value, float) and not math.isfinite(value):
            return f"must be a finite number, got {value}"
        if self.low is not None and self.strict and not value > self.low:
            return f"must be > {self.low}, got {value}"
        if self.low is not None and not self.strict and not value >= self.low:
            return f"must be >= {self.low}, got {value}"
        if self.high is not None and not value <= self.high:
            return f"must be <= {self.high}, got {value}"
        return None


def at_least(low: float, high: float | None = None) -> Bound:
    """A flag that must be ``>= low`` (and ``<= high``, if given)."""
    return Bound(low, high)


def above(low: float) -> Bound:
    """A flag that must be ``> low`` (and finite)."""
    return Bound(low, strict=True)


def flag_name(field: str) -> str:
    """The command-line spelling of a config field (tyro's): ``num_envs`` is ``--num-envs``."""
    return "--" + field.replace("_", "-")


def check_flags(cfg: Any) -> None:
    """Check every field of the dataclass ``cfg`` (and of nested ones) against its declared :class:`Bound`.

    Raises:
        InputError: one line naming the first flag out of bounds, e.g. ``--threads must be >= 1, got 0``.
    """
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        return
    hints = typing.get_type_hints(type(cfg), include_extras=True)
    for f in dataclasses.fields(cfg):
        if not f.init:
            continue
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            check_flags(value)
            continue
        bounds = [m for m in getattr(hints.get(f.name), "__metadata__", ()) if isinstance(m, Bound)]
        values = value if isinstance(value, tuple | list) else (value,)  # a tuple flag: each of its values
        for v in values:
            if v is None or isinstance(v, bool) or not isinstance(v, int | float):
                continue
            for b in bounds:
                why = b.problem(v)
                if why is not None:
                    raise InputError(f"{flag_name(f.name)} {why}")


# ---------------------------------------------------------------------------------------------
# Output paths, checked before any work
# ---------------------------------------------------------------------------------------------
def _existing_ancestor(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _probe(folder: Path, flag: str, path: Path) -> None:
    """Create and remove a temporary file in ``folder``, the way the output will be written."""
    if not folder.is_dir():
        raise InputError(f"{flag} {path}: cannot be written, {folder} is not a folder")
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".tinav-probe.", suffix=".tmp"):
            pass
    except OSError as e:
        raise InputError(f"{flag} {path}: cannot be written, folder {folder} is not writable ({e.strerror})") from None


def check_output_file(path: Path, flag: str = "--out", parents: bool = True) -> None:
    """Refuse an output file that cannot be written: an existing folder, or one under a file or a read-only folder.

    Nothing is left behind: missing parent folders are created only when the output is written.

    Args:
        path: the output file.
        flag: its flag, for the message.
        parents: whether the writer creates missing parent folders (else the folder must exist).

    Raises:
        InputError: one line naming ``flag`` and ``path``.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise InputError(f"{flag} {path}: is a folder, not an output file")
    if path.exists() and not path.is_file():
        raise InputError(f"{flag} {path}: is not a regular file")
    if not parents and not parent.is_dir():
        raise InputError(f"{flag} {path}: cannot be written, its folder {parent} does not exist")
    _probe(_existing_ancestor(parent), flag, path)


def check_output_folder(path: Path, flag: str = "--out") -> None:
    """Refuse an output folder that cannot be written: an existing file, or one under a read-only folder.

    Raises:
        InputError: one line naming ``flag`` and ``path``.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{flag} {path}: is a file, not a folder")
    _probe(_existing_ancestor(path), flag, path)


def check_input_file(path: Path | None, flag: str) -> None:
    """Refuse a named input file that does not exist (before any work, not when it is first read).

    Raises:
        InputError: one line naming ``flag`` and ``path``.
    """
    if path is not None and not Path(path).is_file():
        raise InputError(f"{flag} {path}: no such file")
