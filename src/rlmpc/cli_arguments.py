"""The command line's argument types and its one-line errors: what ``rlmpc.cli`` parses with.

Every type refuses a bad argument with an ``argparse.ArgumentTypeError`` naming the value and
what is allowed; ``Parser`` turns argparse's usage errors into a ``UsageError`` that the
command line prints as one line (``one_line``)."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from . import limits
from ._checks import show

__all__ = ["MAX_ERROR_LINE", "Parser", "UsageError", "file", "folder", "integer", "number",
           "one_line", "output_file"]

MAX_ERROR_LINE = 400  # characters of the one error line on stderr (values are abbreviated)


class UsageError(Exception):
    """A command line argparse refused; ``main`` prints it as one line and returns 2."""


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line ``rlmpc: error: ...`` (no usage block).

    ``--help`` and ``--version`` still print and exit 0; subcommand parsers are of this
    class too (argparse makes them of the parent's class).
    """

    def error(self, message: str) -> None:  # type: ignore[override]
        command = self.prog.removeprefix("rlmpc").strip()
        where = f"{command}: " if command else ""
        raise UsageError(f"{where}{message}; see 'rlmpc {command + ' ' if command else ''}"
                          "--help'")


def integer(text: str) -> int:
    """An integer argument; read without Python's 4300-digit conversion and its error."""
    stripped = text.strip()
    if len(stripped) > 30 or not re.fullmatch(r"[+-]?[0-9]+(?:_[0-9]+)*", stripped):
        raise argparse.ArgumentTypeError(f"invalid integer {show(text)}; allowed: an integer "
                                         "of at most 30 digits, e.g. 100")
    return int(stripped)


def number(text: str) -> float:
    """A number argument (range checks are the library's, with the key in the message)."""
    try:
        if len(text) > 100:
            raise ValueError
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid number {show(text)}; allowed: a number "
                                         "such as 0.01 or 1e-5") from None


def folder(text: str) -> Path:
    """An output folder: never empty, since Path("") is the current folder."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"empty output folder {show(text)} would write into "
                                         "the current folder; give a folder, e.g. --out results")
    return Path(text)


def output_file(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError(f"empty output file {show(text)}; give a file, e.g. "
                                         "--out scenario.schema.json")
    return Path(text)


def file(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError(f"empty scenario path {show(text)}; give a .toml or "
                                         ".yaml file, or none for the paper's scenario")
    return Path(text)


def one_line(message: str) -> str:
    """The error line: no line breaks or control characters, quoted values abbreviated.

    Messages abbreviate their values already; this also bounds argparse's own, which quote
    the argument in full (e.g. "invalid choice: '...'"), and paths from the OS.
    """
    line = "".join(c if c.isprintable() else repr(c)[1:-1] for c in " ".join(message.split()))
    limit = limits.SHOWN_CHARACTERS
    line = re.sub(r"'([^']{%d})[^']+'" % limit, r"'\1...'", line)
    if len(line) > MAX_ERROR_LINE:
        line = line[:MAX_ERROR_LINE] + f"... ({len(line)} characters)"
    return line
