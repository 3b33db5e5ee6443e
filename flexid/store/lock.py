"""The run folder's lock: ``flock`` on ``<run>/.flexid.lock``, which records its holder (docs/artifacts.md, "Lock")."""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import sys
import time
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterator

from flexid.errors import UserError

LOCK = ".flexid.lock"


class RunLocked(UserError):
    """Another process works in the run folder."""


def _holder_record() -> dict:
    return {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "command": _command_line()[:300],
        "since": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def _command_line() -> str:
    prog = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "python"
    if prog in ("__main__.py", "flexid"):  # python -m flexid, or the console script
        prog = "flexid"
    return " ".join([prog, *sys.argv[1:]])


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def _describe_holder(holder: dict | None) -> str:
    if not holder:
        return "another process (it has not recorded itself yet)"
    text = f"PID {holder.get('pid')} on host {holder.get('host')}"
    if holder.get("command"):
        text += f" ({holder['command']})"
    if holder.get("since"):
        text += f", since {holder['since']}"
    return text


@contextmanager
def hold(root: Path, wait: float = 0.0, notify=None) -> Iterator[None]:
    """Hold the run folder for this process (``flock`` on ``<run>/.flexid.lock``).

    The lock belongs to the open file, so the kernel releases it when the process ends in
    any way (SIGKILL included) and the next process takes it over; that also holds for
    processes in other PID namespaces on the same machine, whose PIDs mean nothing here.
    The file records the holder (PID, host, command, start) for the message a second
    process prints. Where the file system refuses ``flock``, the record alone is the lock:
    it is taken over when its holder was on this host and its PID is gone.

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
        use_flock = True
        deadline = time.monotonic() + max(0.0, wait)
        told = False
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
                    use_flock = False
                    continue
            holder = _read_holder(path)
            if not use_flock and _record_is_stale(holder):
                break
            if time.monotonic() >= deadline:
                hint = "wait for it to finish, or pass --wait SECONDS" if wait <= 0 else f"waited {wait:g} s"
                extra = ""
                if not use_flock and holder and holder.get("host") != socket.gethostname():
                    extra = f"; if that process is gone, delete {path}"
                raise RunLocked(f"{root}: the run folder is in use by {_describe_holder(holder)}; {hint}{extra}")
            if not told and notify is not None:
                notify(f"{root}: in use by {_describe_holder(holder)}; waiting up to {wait:g} s")
                told = True
            time.sleep(0.1)
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(_holder_record()).encode(), 0)
        try:
            yield
        finally:
            os.ftruncate(fd, 0)
            if use_flock:
                fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _read_holder(path: Path) -> dict | None:
    for _ in range(3):  # a holder may be between truncating the file and writing its record
        try:
            text = path.read_text(encoding="utf-8")
        except OSError:
            return None
        if text.strip():
            try:
                doc = json.loads(text)
                return doc if isinstance(doc, dict) else None
            except json.JSONDecodeError:
                pass
        time.sleep(0.02)
    return None


def _record_is_stale(holder: dict | None) -> bool:
    """Without ``flock``: a missing record, or one of a dead process on this host, is free."""
    if not holder:
        return True
    if holder.get("host") != socket.gethostname():
        return False  # cannot check another machine's process
    try:
        return not _pid_alive(int(holder["pid"]))
    except (KeyError, TypeError, ValueError):
        return True


def live_lock_holder(root: Path) -> dict | None:
    """The lock record of ``<run>/.flexid.lock`` when its holder is a live process on this host, else None.

    A holder empties the record when it releases the lock, so a record left behind is one of a
    killed process, whose PID is gone (or, rarely, reused: then a killed run reads as running
    until the next command on the folder repairs it).
    """
    path = root / LOCK
    if not path.is_file():
        return None
    holder = _read_holder(path)
    if not holder or holder.get("host") != socket.gethostname():
        return None
    try:
        return holder if _pid_alive(int(holder["pid"])) else None
    except (KeyError, TypeError, ValueError):
        return None
