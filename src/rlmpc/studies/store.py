"""The file discipline of a results folder: durable atomic files, one owner at a time.

- :func:`replace_into` writes a file under a temporary name beside it
  (``.rlmpc-XXXXXXXX.tmp``, :func:`rlmpc.files.write_atomically`), fsyncs it, renames it into
  place and fsyncs the folder: a name on disk always points at complete content, even after a
  crash or a power cut; a target that is not a regular file (a device node, a FIFO) is
  refused, never replaced.
- :class:`FolderLock` claims a folder for one process (``campaign.lock``, locked with the
  operating system's file lock for as long as the claim lasts): a second claimant is refused
  with the owner's pid and host; a lock file left by a holder that died is taken over.
- :func:`remove_stray_temporaries` deletes the temporary files a killed writer left behind.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import socket
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from ..errors import CampaignLockedError
from ..files import TEMPORARY, fsync_dir, fsync_file, write_atomically

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]
    import msvcrt

__all__ = ["LOCK_NAME", "FolderLock", "describe_owner", "fsync_dir", "make_dirs", "remove_stray_temporaries",
           "replace_into", "settings_digest"]

LOCK_NAME = "campaign.lock"
# The temporary names of replace_into, and only those: .rlmpc-XXXXXXXX.tmp, and the
# .NAME.PID.tmp of earlier versions (a folder they were killed in still holds them)
_TEMPORARY = re.compile(rf"{TEMPORARY.pattern}|^\..+\.\d+\.tmp$")
_WINDOWS_LOCK_OFFSET = 1 << 30  # msvcrt locks a byte range: one far past the owner record


def settings_digest(settings: Any) -> str:
    """SHA-256 of the canonical JSON of a campaign's settings: the campaign's identity."""
    text = json.dumps(settings, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


def replace_into(path: Path, write: Callable[[Path], object]) -> None:
    """Write ``path`` through a temporary name beside it, then rename it into place.

    Invariant: ``path`` holds its previous content or the complete new one, never part of it:
    the temporary file is fsynced before the rename and the folder after it, so a crash never
    leaves a renamed but empty file. A ``path`` that exists and is not a regular file is
    refused with :class:`~rlmpc.errors.OutputPathError` before ``write`` runs.
    """
    # the module's own fsync functions, looked up at each call
    write_atomically(path, write, sync_file=fsync_file, sync_dir=fsync_dir)


def make_dirs(path: Path) -> list[Path]:
    """Create ``path`` and its missing parents, durably; return those created, outermost first."""
    missing: list[Path] = []
    current = path
    while not current.exists():
        missing.append(current)
        if current.parent == current:
            break
        current = current.parent
    created: list[Path] = []
    for folder in reversed(missing):
        try:
            folder.mkdir()
        except FileExistsError:  # made by someone else meanwhile: not ours to remove
            continue
        created.append(folder)
        fsync_dir(folder.parent)
    return created


def remove_stray_temporaries(folders: Iterable[Path]) -> list[Path]:
    """Delete the temporary files of :func:`replace_into` in ``folders``.

    Only call it while holding the folder's :class:`FolderLock`: then no writer of the store is
    running, and such a file is what a killed writer left, never a file being written.
    """
    removed = []
    for folder in folders:
        if not folder.is_dir():
            continue
        for entry in folder.iterdir():
            if _TEMPORARY.match(entry.name) and entry.is_file():
                entry.unlink(missing_ok=True)
                removed.append(entry)
    return removed


def describe_owner(owner: dict[str, Any] | None) -> str:
    if not owner:
        return "owner unknown"
    started = owner.get("started")
    since = f" since {started}" if started else ""
    return f"pid {owner.get('pid', '?')} on host {owner.get('host', '?')}{since}"


def _read_owner(fd: int) -> dict[str, Any] | None:
    """The owner record of a lock file, or None if it is empty or not one."""
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        data = os.read(fd, 4096)
        owner = json.loads(data) if data.strip() else None
    except (OSError, ValueError):
        return {"pid": "?", "host": "?"}  # something is there, written by whom is unreadable
    return owner if owner is None or isinstance(owner, dict) else {"pid": "?", "host": "?"}


def _try_lock(fd: int) -> bool:
    if fcntl is not None:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except (BlockingIOError, PermissionError):
            return False
        return True
    os.lseek(fd, _WINDOWS_LOCK_OFFSET, os.SEEK_SET)  # pragma: no cover - Windows
    try:  # pragma: no cover
        msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
    except OSError:  # pragma: no cover
        return False
    return True  # pragma: no cover


class FolderLock:
    """An exclusive claim on a folder for the length of a campaign.

    Invariant: a process owns the folder iff it holds the operating system's lock (``flock``;
    ``msvcrt.locking`` on Windows) on the open file that is at ``FOLDER/campaign.lock``. The OS
    drops that lock when its holder dies, however it dies, so a claim never outlives its
    process; the pid, host and start time written into the file only name the owner. A lock
    file that names an owner but that nobody holds was left by a holder that died: the next
    claimant takes it over. A release unlinks the file while still holding the lock, and a
    claimant checks after locking that its file is still the one at the path (else retries), so
    two claimants never hold locks on two different files.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> dict[str, Any] | None:
        """Claim the folder; return the record of a dead owner whose claim was taken over.

        Raises:
            CampaignLockedError: another live process holds the folder.
        """
        for _ in range(1000):  # a retry needs a holder releasing just between open and lock
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except FileNotFoundError:  # the folder was removed meanwhile by a failed start
                make_dirs(self.folder)
                continue
            if not _try_lock(fd):
                owner = _read_owner(fd)
                for _ in range(50):  # a holder that has just locked writes its record next
                    if owner is not None:
                        break
                    time.sleep(0.01)
                    owner = _read_owner(fd)
                os.close(fd)
                raise CampaignLockedError(
                    f"{self.folder} is in use by another campaign ({describe_owner(owner)}); wait "
                    "for it to end, or choose another --out")
            try:
                current = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                current = False
            if not current:  # released (unlinked) between our open and our lock
                os.close(fd)
                continue
            try:
                previous = _read_owner(fd)
                record = {"pid": os.getpid(), "host": socket.gethostname(),
                          "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
                os.ftruncate(fd, 0)
                os.lseek(fd, 0, os.SEEK_SET)
                os.write(fd, (json.dumps(record) + "\n").encode())
                os.fsync(fd)
                fsync_dir(self.folder)
            except BaseException:
                self._fd = fd
                self.release()
                raise
            self._fd = fd
            return previous
        raise CampaignLockedError(  # pragma: no cover - needs a thousand lost races
            f"{self.folder} is claimed and released too fast to claim; retry, or choose "
            "another --out")

    def release(self) -> None:
        """Give the folder up and remove the lock file (an idempotent no-op if not held)."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        if fcntl is not None:
            try:
                self.path.unlink(missing_ok=True)  # while locked: see the class invariant
            finally:
                os.close(fd)  # closing drops the lock
            return
        try:  # pragma: no cover - Windows: an open file cannot be unlinked
            os.ftruncate(fd, 0)
        finally:  # pragma: no cover
            os.close(fd)
        try:  # pragma: no cover - fails (harmlessly) if a claimant has it open already
            self.path.unlink(missing_ok=True)
        except OSError:  # pragma: no cover
            pass
