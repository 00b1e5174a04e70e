"""Files of a run (internal): atomic writes, the lock of an output directory, path checks.

Every file a run writes is written to a temporary name in the same directory and renamed
over the target (``os.replace`` is atomic on one file system), so a reader sees either the
old or the new complete file, never a mix. An output directory is held by one process at a
time through ``fcntl.flock`` on its lock file ``.lock``, whose content names the holder; the
operating system releases the lock when the holder exits, however it ends.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import sys
import tempfile
import threading
import time

__all__ = [
    "DirectoryLock",
    "LockedError",
    "atomic_write",
    "atomic_json",
    "atomic_savez",
    "check_directory",
    "check_file",
    "deferred_interrupt",
    "json_text",
]

LOCK_NAME = ".lock"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: Permissions of the files written (those of ``open``: 0o666 less the umask).
_MODE = 0o666 & ~_umask()


class LockedError(ValueError):
    """The output directory is held by another run."""


def _fsync_dir(path: str) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: str | os.PathLike, data: bytes | bytearray | memoryview | str) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same directory and a rename."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    payload = data.encode() if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{os.path.basename(path)}.", suffix=".tmp")
    try:
        os.fchmod(fd, _MODE)
        with os.fdopen(fd, "wb") as f:
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(directory)


def _strict(obj):
    """``obj`` with non-finite floats replaced by None (strict JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if obj == obj and obj not in (float("inf"), float("-inf")) else None
    if isinstance(obj, dict):
        return {k: _strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict(v) for v in obj]
    return obj


def json_text(obj, *, indent: int | None = 2, strict: bool = True) -> str:
    """``obj`` as JSON text with a final newline; ``strict``: non-finite floats become null."""
    if not strict:
        return json.dumps(obj, indent=indent) + "\n"
    return json.dumps(_strict(obj), indent=indent, allow_nan=False) + "\n"


def atomic_json(path: str | os.PathLike, obj, *, indent: int | None = 2, strict: bool = True) -> None:
    """``obj`` as JSON (:func:`json_text`) written atomically to ``path``."""
    atomic_write(path, json_text(obj, indent=indent, strict=strict))


def atomic_savez(path: str | os.PathLike, compressed: bool = False, /, **arrays) -> None:
    """``numpy.savez`` (or ``savez_compressed``) written atomically to ``path``."""
    import numpy as np

    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **arrays)
    atomic_write(path, buf.getbuffer())


def check_directory(path: str | os.PathLike, name: str) -> str:
    """Create directory ``path`` if needed and check that files can be written in it.

    Raises
    ------
    ValueError
        Naming ``name`` (e.g. ``"--out"``) when the path is a file, cannot be created or is not
        writable; nothing has been computed yet when this is called.
    """
    path = os.fspath(path)
    if not path:
        raise ValueError(f"{name} must not be empty")
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"{name} {path!r} exists and is not a directory")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{name} {path!r} cannot be created: {exc.strerror or exc}") from None
    try:
        fd, tmp = tempfile.mkstemp(dir=path, prefix=".write-test.")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise ValueError(f"{name} {path!r} is not writable: {exc.strerror or exc}") from None
    return path


def check_file(path: str | os.PathLike, name: str) -> str:
    """Check that the file ``path`` can be written (its directory is created if needed); ``-`` is stdout."""
    path = os.fspath(path)
    if path == "-":
        return path
    if not path:
        raise ValueError(f"{name} must not be empty")
    if os.path.isdir(path):
        raise ValueError(f"{name} {path!r} is a directory, not a file")
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise ValueError(f"{name} {path!r} is not writable")
    directory = check_directory(os.path.dirname(os.path.abspath(path)), f"the directory of {name}")
    # the temporary file atomic_write goes through: its longer name must fit the file system too
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{os.path.basename(path)}.", suffix=".tmp")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise ValueError(f"{name} {path!r} cannot be written there: {exc.strerror or exc}") from None
    return path


def _command() -> str:
    """The command line of this process, with the package's command named as such."""
    argv = list(getattr(sys, "argv", None) or ["python"])
    prog = os.path.basename(argv[0]) or "python"
    if prog in ("cli.py", "__main__.py") and "compliant_ilc" in argv[0]:
        prog = "compliant-ilc"
    return " ".join([prog] + argv[1:])


class DirectoryLock:
    """An exclusive lock on a directory: ``fcntl.flock`` on its ``.lock`` file, held until released.

    The lock file stays in the directory (removing it would let two processes lock two
    different files of the same name); its content is the holder's pid, start time and
    command line, read by a process that finds the directory locked.

    Parameters
    ----------
    directory : str or path-like
        An existing directory.
    """

    def __init__(self, directory: str | os.PathLike):
        self.directory = os.fspath(directory)
        self.path = os.path.join(self.directory, LOCK_NAME)
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """True while this object holds the lock."""
        return self._fd is not None

    def holder(self) -> str:
        """Who holds the lock, from the lock file's content ("another process" if it is empty)."""
        try:
            with open(self.path) as f:
                info = json.loads(f.read() or "{}")
        except (OSError, ValueError):
            info = {}
        if not info.get("pid"):
            return "another process"
        since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(info.get("started", 0)))
        return f"pid {info['pid']} ({info.get('command', '?')}, since {since})"

    def acquire(self) -> DirectoryLock:
        """Take the lock or raise :class:`LockedError` naming its holder; never waits."""
        import fcntl

        if self._fd is not None:
            return self
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise LockedError(
                f"{self.directory!r} is in use by {self.holder()}; wait for it to end or use another output directory"
            ) from None
        info = dict(pid=os.getpid(), started=time.time(), command=_command()[:300])
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(info).encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        """Release the lock (the lock file is emptied and kept)."""
        if self._fd is None:
            return
        import fcntl

        fd, self._fd = self._fd, None
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
        with contextlib.suppress(OSError):
            fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)

    def __enter__(self) -> DirectoryLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


@contextlib.contextmanager
def deferred_interrupt():
    """Hold back Ctrl-C (SIGINT) while the block runs, then deliver it; a no-op outside the main thread.

    Used around the writing of a record, so that an interrupt does not stop it half-way.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list = []
    previous = signal.getsignal(signal.SIGINT)

    def hold(signum, frame):
        caught.append(signum)

    try:
        signal.signal(signal.SIGINT, hold)
    except (ValueError, OSError):
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught and callable(previous):
            previous(signal.SIGINT, None)
