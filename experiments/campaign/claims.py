"""Which driver runs which job, so that several drivers can share one campaign folder.

A driver claims a job before it runs it by taking an exclusive ``flock`` on the job's lock file
in the campaign's ``claims/`` folder, and keeps it until the job's record is in the ledger or
its value on disk. Another driver of the same folder (a second ``scripts.reproduce`` on the same
command, or one narrowed by ``--only``) finds the lock taken and leaves the job alone; it waits
for the job's value, or takes the job over if the holder ends without it. The kernel drops a
lock with its process, so a driver that crashed or was killed never leaves a stale claim behind,
and nothing has to be cleaned up (the lock files are empty markers, kept; not committed).

``flock`` is advisory and local: the drivers must run on one machine (a Ray campaign has one
driver, wherever its jobs run).
"""

from __future__ import annotations

import datetime
import fcntl
import os
import socket
from pathlib import Path
from urllib.parse import quote

CLAIMS_DIR = "claims"
"""Inside a campaign's ``OUT``: one lock file per job a driver has claimed."""


def claim_path(folder: str | os.PathLike[str], key: str) -> Path:
    """The lock file of job ``key`` in the claims ``folder`` (the key percent-encoded, so every
    key has its own file)."""
    return Path(folder) / f"{quote(key, safe='')}.lock"


class JobClaims:
    """The claims this driver holds on the jobs of one campaign (see the module doc).

    Args:
        folder: the campaign's claims folder (``OUT/claims``), created on the first claim.
    """

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)
        self._held: dict[str, int] = {}

    def claim(self, key: str) -> bool:
        """Take job ``key``: True if this driver holds it now (also if it already did), False
        if another driver does. The lock file then names this driver (pid, host, since when)."""
        if key in self._held:
            return True
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(claim_path(self.folder, key), os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return False
        except BaseException:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        since = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        os.write(fd, f"pid {os.getpid()} on {socket.gethostname()} since {since}\n".encode())
        self._held[key] = fd
        return True

    def release(self, key: str) -> None:
        """Let job ``key`` go (after its value is saved); a key not held is ignored."""
        fd = self._held.pop(key, None)
        if fd is not None:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    def release_all(self) -> None:
        for key in list(self._held):
            self.release(key)

    @property
    def held(self) -> tuple[str, ...]:
        """The keys this driver holds now."""
        return tuple(self._held)


def holder(folder: str | os.PathLike[str], key: str) -> str | None:
    """Who holds job ``key`` now (the lock file's line, e.g. ``pid 123 on host since ...``), or
    None where no driver does. Reads only: a free lock is not taken."""
    path = claim_path(folder, key)
    if not path.exists():
        return None
    fd = os.open(path, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return path.read_text().strip() or "another driver"
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)
