"""The run folder's lock: ``flock`` on ``<run>/.flexid.lock``, which records its holder (docs/artifacts.md, "Lock")."""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import sys
import time
from contextlib import contextmanager, suppress
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterator

from flexid.errors import UserError

LOCK = ".flexid.lock"


class RunLocked(UserError):
    """Another process works in the run folder."""


def describe_holder(holder: dict | None) -> str:
    """A lock record as a person reads it: ``PID 4242 on host lab1 (flexid run paper.yaml), since …``."""
    if not holder:
        return "another process (it has not recorded itself yet)"
    command, since = f" ({holder['command']})" if holder.get("command") else "", holder.get("since")
    return f"PID {holder.get('pid')} on host {holder.get('host')}{command}" + (f", since {since}" if since else "")


def _holder_alive(holder: dict | None) -> bool | None:
    """Whether the process of a lock record lives: False for no (or a broken) record, None for one of
    another host (its processes cannot be checked from here)."""
    if not holder:
        return False
    if holder.get("host") != socket.gethostname():
        return None
    try:
        with suppress(PermissionError):  # exists, owned by someone else
            os.kill(int(holder["pid"]), 0)
    except (KeyError, TypeError, ValueError, ProcessLookupError):
        return False
    return True


@contextmanager
def hold(root: Path, wait: float = 0.0, notify=None) -> Iterator[None]:
    """Hold the run folder for this process (``flock`` on ``<run>/.flexid.lock``).

    The kernel releases the lock when the process ends in any way (SIGKILL included). The file records
    the holder (PID, host, command, start) for the message a second process prints. Where the file
    system refuses ``flock`` the record alone is the lock, taken over when its holder's PID is gone.

    Parameters
    ----------
    wait : float
        Seconds to wait for a busy lock (0: fail at once), s.
    notify : callable, optional
        ``notify(message)`` once when starting to wait.

    Raises
    ------
    RunLocked
        The folder stays busy (exit 2), naming the holder.
    """
    root.mkdir(parents=True, exist_ok=True)
    path = root / LOCK
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        use_flock, told = True, False
        deadline = time.monotonic() + max(0.0, wait)
        while True:
            if use_flock:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    pass
                except OSError as exc:
                    if exc.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):
                        raise
                    use_flock = False  # the record alone is the lock from here
            holder = _read_holder(path)
            if not use_flock and _holder_alive(holder) is False:
                break
            if time.monotonic() >= deadline:
                hint = "wait for it to finish, or pass --wait SECONDS" if wait <= 0 else f"waited {wait:g} s"
                if not use_flock and holder and holder.get("host") != socket.gethostname():
                    hint += f"; if that process is gone, delete {path}"
                raise RunLocked(f"{root}: the run folder is in use by {describe_holder(holder)}; {hint}")
            if not told and notify is not None:
                notify(f"{root}: in use by {describe_holder(holder)}; waiting up to {wait:g} s")
                told = True
            time.sleep(0.1)
        prog = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "python"
        prog = "flexid" if prog == "__main__.py" else prog  # python -m flexid (the console script is flexid)
        record = {"pid": os.getpid(), "host": socket.gethostname(), "command": " ".join([prog, *sys.argv[1:]])[:300],
                  "since": datetime.now(timezone.utc).isoformat(timespec="seconds")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(record).encode(), 0)
        try:
            yield
        finally:
            os.ftruncate(fd, 0)
            if use_flock:
                fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _read_holder(path: Path) -> dict | None:
    for _ in range(3):
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            return doc if isinstance(doc, dict) else None
        except OSError:  # no lock file (or an unreadable one): no record
            return None
        except ValueError:  # empty or half written: a holder between truncating the file and writing its record
            time.sleep(0.02)
    return None


def live_lock_holder(root: Path) -> dict | None:
    """The lock record of ``<run>/.flexid.lock`` when its holder is a live process on this host, else None
    (a holder empties the record on release: one left behind is a killed process's, whose PID is gone)."""
    holder = _read_holder(root / LOCK)
    return holder if _holder_alive(holder) else None
