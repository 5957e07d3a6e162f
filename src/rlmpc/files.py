"""Writing output files safely: only regular files are replaced, each through a temporary
file beside it, and every target is checked before any work starts.

- :func:`check_target` refuses a target that exists and is not a regular file: a device node
  (``/dev/null``, ``/dev/full``), a FIFO, a socket, a folder, or a symbolic link to one of
  these or to nothing (``/dev/stdout`` on a terminal or a pipe). Replacing such a name by a
  regular file would break what it stands for (run as root, ``/dev/null`` for the whole
  machine), and opening a FIFO to write blocks.
- :func:`check_folder` checks an output folder and the names to be written into it, before
  the work that produces them.
- :func:`write_atomically` writes through a temporary file in the target's folder, fsyncs
  it, re-checks the target and renames the file into place (``os.replace``), then fsyncs the
  folder: the name always holds its old content or the complete new one.
- :func:`move_into` puts a finished file (written into a staging folder beside the targets)
  into place by the same rules.

Invariants: a temporary name is :data:`TEMPORARY_PREFIX` + 8 random hexadecimal digits +
``.tmp`` (19 characters whatever the target's name, so a target whose name is at the file
system's limit still has room beside it); a symbolic link to a regular file is written
through (the link stays, the file it names gets the content), never replaced.
"""

from __future__ import annotations

import os
import re
import secrets
import shutil
import stat
from collections.abc import Callable, Iterable
from pathlib import Path

from .errors import OutputPathError
from .limits import SHOWN_CHARACTERS

__all__ = ["TEMPORARY", "TEMPORARY_PREFIX", "check_folder", "check_name", "check_target",
           "create_temporary", "fsync_dir", "fsync_file", "move_into", "show_path", "staging_name",
           "write_atomically", "write_text"]

TEMPORARY_PREFIX = ".rlmpc-"
TEMPORARY = re.compile(r"^\.rlmpc-[0-9a-f]{8}\.tmp$")  # the names of staging_name, only those
_NAME_MAX = 255  # bytes of one name, when the file system does not say (POSIX: at least 14)
_PATH_MAX = 4096  # bytes of a whole path, when the file system does not say


def show_path(path: Path | str) -> str:
    """A path for a message: whole, or its end (the names that tell files apart)."""
    text = str(path)
    if len(text) <= SHOWN_CHARACTERS:
        return repr(text)
    return repr("..." + text[3 - SHOWN_CHARACTERS:]) + f" ({len(text)} characters)"


def _kind(mode: int) -> str:
    """What a file is, for the message."""
    for test, name in ((stat.S_ISREG, "a file"), (stat.S_ISLNK, "a symbolic link"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISDIR, "a folder")):
        if test(mode):
            return name
    return "neither a file nor a folder"


def _limit(folder: Path, name: str, default: int) -> int:
    try:
        return int(os.pathconf(folder, name))
    except (OSError, ValueError, AttributeError):
        return default


def _nearest_existing(path: Path) -> Path:
    current = path
    while not os.path.lexists(current) and current.parent != current:
        current = current.parent
    return current


def check_name(path: Path | str, what: str) -> None:
    """Refuse a path no file system call could take: a NUL character, a name longer than the
    file system's NAME_MAX or a path past its PATH_MAX (``what`` names it in the message).

    Raises:
        OutputPathError: naming ``what``, the path and the limit.
    """
    text = os.fspath(path)
    if "\0" in text:
        raise OutputPathError(f"{what} {show_path(text)} contains a NUL character, which no "
                              "file name can hold; give another name")
    base = _nearest_existing(Path(os.path.abspath(text)))
    name_max = _limit(base if base.is_dir() else base.parent, "PC_NAME_MAX", _NAME_MAX)
    path_max = _limit(base if base.is_dir() else base.parent, "PC_PATH_MAX", _PATH_MAX)
    for part in Path(text).parts:
        size = len(os.fsencode(part))
        if size > name_max and part != os.sep:
            raise OutputPathError(
                f"{what} {show_path(text)}: the name {show_path(part)} is {size} bytes; this "
                f"file system holds names of at most {name_max} bytes; give a shorter name")
    size = len(os.fsencode(os.path.abspath(text)))
    if size >= path_max:
        raise OutputPathError(f"{what} {show_path(text)} is {size} bytes as an absolute path; "
                              f"this system takes paths of fewer than {path_max} bytes; "
                              "give a shorter path")


_DESCRIPTOR = re.compile(r"^/(?:proc/(?:self|thread-self|\d+)(?:/task/\d+)?|dev)/fd/\d+$")


def _descriptor_link(path: Path) -> str | None:
    """The ``/proc/self/fd/N`` or ``/dev/fd/N`` on the chain of links from ``path``, if any
    (``/dev/stdout`` is one: a process's open file, whatever file that is)."""
    current = os.path.abspath(path)
    for _ in range(40):  # the kernel's own bound on a chain of links
        if _DESCRIPTOR.match(current):
            return current
        try:
            target = os.readlink(current)
        except OSError:  # not a link (any more): the end of the chain
            return None
        current = os.path.normpath(os.path.join(os.path.dirname(current), target))
    return None


def _resolve(path: Path, what: str) -> Path | None:
    """The regular file ``path`` names (a link followed), or None if nothing is there.

    Raises:
        OutputPathError: something is there that is not a regular file, or a link leads to
            nothing (it would be written through into a name nobody asked for).
    """
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        raise OutputPathError(f"{what} {show_path(path)}: a part of the path before its last "
                              "name is not a folder; give a path in a folder") from None
    if stat.S_ISREG(mode):
        return path
    fix = ("rlmpc writes only regular files and never replaces anything else; give the name "
           "of a new file or of an existing regular file")
    if not stat.S_ISLNK(mode):
        raise OutputPathError(f"{what} {show_path(path)} is {_kind(mode)}, not a regular "
                              f"file; {fix}")
    descriptor = _descriptor_link(path)
    if descriptor is not None:  # /dev/stdout: replacing the file behind it cuts the stream
        raise OutputPathError(f"{what} {show_path(path)} is a link to the open file descriptor "
                              f"{show_path(descriptor)}, not a file; {fix} (to print, leave "
                              f"{what} out where the command allows it)")
    real = Path(os.path.realpath(path))
    try:
        target = os.stat(real).st_mode
    except OSError:
        raise OutputPathError(f"{what} {show_path(path)} is a symbolic link to "
                              f"{show_path(real)}, which does not exist; {fix}") from None
    if not stat.S_ISREG(target):
        raise OutputPathError(f"{what} {show_path(path)} is a symbolic link to "
                              f"{show_path(real)}, which is {_kind(target)}; {fix}")
    return real


def check_target(path: Path | str, what: str = "the output file") -> Path:
    """``path`` if a file may be written there: the path itself, or the regular file a link
    at ``path`` names. Nothing is created.

    Raises:
        OutputPathError: the target exists and is not a regular file (module docstring), or
            its name or path is longer than the file system holds; ``what`` names it (e.g.
            ``"--out"``).
    """
    path = Path(path)
    check_name(path, what)
    real = _resolve(path, what)
    return path if real is None else real


def check_folder(folder: Path | str, names: Iterable[str] = (), what: str = "--out") -> Path:
    """``folder`` if an output folder can be made or used there and ``names`` written into
    it: an existing folder (or a link to one) that is writable, or a path whose nearest
    existing ancestor is a writable folder. Nothing is created.

    Raises:
        OutputPathError: naming ``what``, the path and the fix.
    """
    folder = Path(folder)
    check_name(folder, what)
    base = _nearest_existing(folder)
    try:
        mode = os.stat(base).st_mode
    except OSError:  # a link that leads to nothing
        raise OutputPathError(f"{what} {show_path(folder)}: {show_path(base)} is a symbolic "
                              "link to nothing; give another folder") from None
    if not stat.S_ISDIR(mode):
        where = "is" if base == folder else f"cannot be created: {show_path(base)} is"
        raise OutputPathError(f"cannot write results: {what} {show_path(folder)} {where} "
                              f"{_kind(mode)}, not a folder; give a folder (it is created if "
                              "missing)")
    if not os.access(base, os.W_OK | os.X_OK):
        where = "is not writable" if base == folder else (
            f"cannot be created: {show_path(base)} is not writable")
        raise OutputPathError(f"cannot write results: {what} {show_path(folder)} {where}; "
                              "give a folder you can write")
    for name in names:
        check_target(folder / name, f"{what} {show_path(folder)}: its file")
    return folder


def staging_name(folder: Path) -> Path:
    """A fresh temporary name in ``folder`` (:data:`TEMPORARY`), short whatever the target."""
    return folder / f"{TEMPORARY_PREFIX}{secrets.token_hex(4)}.tmp"


def fsync_dir(path: Path) -> None:
    """Make the names in ``path`` (a rename, a new file or folder) durable; no-op on Windows."""
    if not hasattr(os, "O_DIRECTORY"):  # pragma: no cover - Windows has no folder fsync
        return
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_file(path: Path) -> None:
    """Make a file's content durable."""
    fd = os.open(path, os.O_RDWR if os.name == "nt" else os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def create_temporary(folder: Path) -> Path:
    """A new empty file under a fresh :func:`staging_name` (O_EXCL: never someone else's),
    with the ordinary mode a new file gets (0666 less the umask), not mkstemp's 0600."""
    for _ in range(100):
        temporary = staging_name(folder)
        try:
            fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return temporary
    raise FileExistsError(f"no free temporary name in {folder}")  # pragma: no cover


def write_atomically(path: Path | str, write: Callable[[Path], object],
                     what: str = "the output file", *,
                     sync_file: Callable[[Path], None] = fsync_file,
                     sync_dir: Callable[[Path], None] = fsync_dir) -> Path:
    """Write ``path`` by ``write(temporary)`` and a rename; return the file written.

    Invariant: the target holds its previous content or the complete new one, never part of
    it (the temporary file is made durable by ``sync_file`` before the rename and the folder
    by ``sync_dir`` after it), and a target that is not a regular file is refused before
    ``write`` runs and checked again just before the rename. A replaced file keeps its
    permission bits.

    Raises:
        OutputPathError: as :func:`check_target`.
    """
    target = check_target(path, what)
    temporary = create_temporary(target.parent)
    try:
        write(temporary)
        sync_file(temporary)
        if check_target(target, what) != target:  # pragma: no cover - replaced meanwhile
            raise OutputPathError(f"{what} {show_path(path)} was replaced while it was written")
        try:
            os.chmod(temporary, stat.S_IMODE(os.stat(target).st_mode))
        except FileNotFoundError:
            pass
        os.replace(temporary, target)
        sync_dir(target.parent)
    finally:
        temporary.unlink(missing_ok=True)
    return target


def write_text(path: Path | str, text: str, what: str = "the output file") -> Path:
    """:func:`write_atomically` of ``text`` in UTF-8."""
    return write_atomically(path, lambda t: t.write_text(text, encoding="utf-8"), what)


def move_into(staged: Path, path: Path | str, what: str = "the output file") -> Path:
    """Put the finished file ``staged`` (in a staging folder on the target's file system) at
    ``path``: renamed onto a regular file or a new name, copied through a link to a regular
    file (the link stays); refused, with ``staged`` left for its caller to remove, onto
    anything else. Returns the file written."""
    path = Path(path)
    target = check_target(path, what)
    if target != path:  # a link: write through it, where the rename cannot go
        return write_atomically(target, lambda t: shutil.copyfile(staged, t), what)
    os.replace(staged, target)
    fsync_dir(target.parent)
    return target
