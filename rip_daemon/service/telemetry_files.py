"""The files around a telemetry CSV: the lock that makes a path one run's, and earlier runs kept.

`PathLock.acquire(path)` takes an exclusive flock(2) on `<path>.lock` in the path's existing
directory (never creating a directory) and writes the holder's PID into it; that lock file is
the only file it touches. A second claim on the same path, from any process, fails at once with
`TelemetryInUse` naming the path and the PID. The kernel drops the lock when the holder dies
(even by SIGKILL); a lock file left behind then is simply reused by the next run.

`rotate(path, keep)` renames an existing file at `path` to `NAME.<UTC time of its last write>.csv`
(`run.20261214T201530Z.csv`, then `run.20261214T201530Z-1.csv` if that is taken) and, when
`keep` is set, deletes the oldest rotated files of that NAME beyond `keep`.
"""

from __future__ import annotations

import errno
import fcntl
import os
import re
import time
from pathlib import Path
from typing import Optional

LOCK_SUFFIX = ".lock"
STAMP_FORMAT = "%Y%m%dT%H%M%SZ"
_STAMP_RE = r"\d{8}T\d{6}Z"


class TelemetryInUse(OSError):
    """Another run holds the telemetry path. An OSError (EBUSY) whose `strerror` names the PID."""

    def __init__(self, path: Path, pid: Optional[int], lock_path: Path) -> None:
        holder = f"PID {pid}" if pid is not None else "another process (PID not readable)"
        super().__init__(errno.EBUSY, f"in use by {holder}; lock {lock_path}")
        self.path, self.pid, self.lock_path = path, pid, lock_path
        self._text = f"telemetry {path} is in use by {holder} (lock {lock_path})"

    def __str__(self) -> str:
        return self._text


def lock_path_of(path: str | Path) -> Path:
    path = Path(path)
    return path.with_name(path.name + LOCK_SUFFIX)


def check_target(path: Path) -> None:
    """Refuse a path whose directory is missing or that is itself a directory, in words."""
    parent = path.parent
    if not parent.exists():
        raise FileNotFoundError(errno.ENOENT, f"the directory {parent} does not exist", str(parent))
    if not parent.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, f"{parent} is not a directory", str(parent))
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, f"{path} is a directory", str(path))


class PathLock:
    """An exclusive claim on a telemetry path, held by an open, flock'ed `<path>.lock`."""

    def __init__(self, path: Path, lock_path: Path, fd: int) -> None:
        self.path, self.lock_path = path, lock_path
        self._fd: Optional[int] = fd

    @classmethod
    def acquire(cls, path: str | Path) -> "PathLock":
        path = Path(path)
        check_target(path)
        lock_path = lock_path_of(path)
        for _ in range(20):
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = _read_pid(fd)
                os.close(fd)
                raise TelemetryInUse(path, pid, lock_path) from None
            except BaseException:
                os.close(fd)
                raise
            # The holder before us unlinks the lock file while still holding it: if that happened
            # between our open and our flock, we hold a lock nobody else can see. Try again.
            if _same_file(fd, lock_path):
                try:
                    os.ftruncate(fd, 0)
                    os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
                except BaseException:
                    os.close(fd)
                    raise
                return cls(path, lock_path, fd)
            os.close(fd)
        raise OSError(errno.EAGAIN, f"the lock {lock_path} keeps being replaced")

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        """Remove the lock file (while still holding it) and let go; idempotent, never raises."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            if _same_file(fd, self.lock_path):
                os.unlink(self.lock_path)
        except OSError:
            pass
        finally:
            os.close(fd)


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path, follow_symlinks=False)
    except FileNotFoundError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _read_pid(fd: int) -> Optional[int]:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def rotated_name(path: Path, stamp: str, counter: int = 0) -> Path:
    """`run.csv` -> `run.<stamp>.csv`, `run.<stamp>-<counter>.csv`."""
    tail = f"-{counter}" if counter else ""
    return path.with_name(f"{path.stem}.{stamp}{tail}{path.suffix}")


def rotated_files(path: Path) -> list[Path]:
    """The rotated files of `path` in its directory, oldest first (by the stamp in the name)."""
    pattern = re.compile(rf"^{re.escape(path.stem)}\.({_STAMP_RE})(?:-(\d+))?{re.escape(path.suffix)}$")
    found = []
    for name in os.listdir(path.parent):
        m = pattern.match(name)
        if m:
            found.append(((m.group(1), int(m.group(2) or 0)), path.parent / name))
    return [p for _key, p in sorted(found)]


def rotate(path: Path, keep: Optional[int]) -> tuple[Optional[Path], list[Path]]:
    """Move an existing file at `path` aside and prune; returns (where it went, what was deleted)."""
    moved: Optional[Path] = None
    try:
        mtime = os.stat(path, follow_symlinks=False).st_mtime
    except FileNotFoundError:
        pass
    else:
        stamp = time.strftime(STAMP_FORMAT, time.gmtime(mtime))
        counter = 0
        while os.path.lexists(rotated_name(path, stamp, counter)):
            counter += 1
        moved = rotated_name(path, stamp, counter)
        os.rename(path, moved)
    deleted: list[Path] = []
    if keep is not None:
        old = rotated_files(path)
        for victim in old[:max(0, len(old) - keep)]:
            try:
                os.unlink(victim)
                deleted.append(victim)
            except FileNotFoundError:
                pass
    return moved, deleted
