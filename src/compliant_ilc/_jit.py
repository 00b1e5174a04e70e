"""Where numba keeps the compiled kernels: its own cache locations, else a private temporary one.

numba's ``cache=True`` looks for a writable cache directory when a function is decorated, in
order: ``NUMBA_CACHE_DIR`` if set, ``__pycache__`` beside the source file, then the user's cache
directory (``~/.cache/numba``); with none of them writable it raises ``RuntimeError`` at import.
:func:`cache_kernels` asks numba's own locators first; when none of them can write for this
package's files (an installation that its user cannot write, with a read-only ``$HOME``), it
points numba at ``compliant-ilc-numba-USER`` under :func:`tempfile.gettempdir` (created for this
user only), and when even that cannot be had, the kernels are compiled without an on-disk cache
(compiled again in every process) and one line says so on stderr.

numba stamps a cached function with the contents of its own file only, while the loops have the
functions of other files compiled into them: :func:`drop_stale_kernels` (run with
:func:`cache_kernels`) deletes the cached kernels when any compiled source of the package has
changed since they were cached, so that an edit or an upgrade never runs old pieces beside new.

Ctrl-C while numba compiles: the interrupt can arrive while LLVM is calling back into Python
(numba's hook that receives the compiled object code), where the ``KeyboardInterrupt`` is
swallowed (``sys.unraisablehook`` prints it) and the compilation goes on without its object
code, to fail later with numba's ``RuntimeError: no compiled object yet``. :class:`_CompileInterrupts`
keeps such an interrupt, silently, and raises it as a ``KeyboardInterrupt`` at the next of numba's
``numba:compile`` events: the end of the compilation it arrived in, before numba saves the result
to its cache (or the start of the first one, when it arrived in numba's own set-up). An
interrupt while compiling ends as any other does.
"""

from __future__ import annotations

import functools
import hashlib
import os
import stat
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any, NamedTuple

from numba.core import event

from ._files import atomic_write

__all__ = ["cache_kernels", "compile_watch", "guard_compilation", "kernel_options"]

# a file of each directory that holds compiled kernels (numba's in-tree cache is per directory)
_KERNEL_FILES = (("model", "kernels.py"), ("ilc", "classic.py"), ("simulate", "kernels.py"))


def _kernel_files() -> list[str]:
    here = os.path.dirname(os.path.abspath(__file__))
    return [os.path.join(here, *parts) for parts in _KERNEL_FILES]


def _locate() -> None:  # a function for numba's locators to place (they read its first line)
    """Nothing: stands for a kernel when numba's locators are asked where they would cache it."""


def cache_directory(py_file: str) -> str | None:
    """The directory where numba would cache a function of ``py_file``: its first locator that can write, or None."""
    from numba.core import caching

    locators = getattr(caching.CacheImpl, "_locator_classes", None) or (
        caching.UserProvidedCacheLocator,
        caching.InTreeCacheLocator,
        caching.UserWideCacheLocator,
    )
    for locator in locators:
        try:
            found = locator.from_function(_locate, py_file)
        except (OSError, RuntimeError, ValueError):
            continue
        if found is not None:
            return str(found.get_cache_path())
    return None


def numba_can_cache(py_file: str) -> bool:
    """Whether one of numba's cache locators can write a cache for a function of ``py_file``."""
    return cache_directory(py_file) is not None


#: the digest of the compiled sources, kept in each cache directory of the kernels
_STAMP = "compliant_ilc-kernels.sha256"


def compiled_sources_digest(root: str | None = None) -> str:
    """sha256 of the package's modules that hold compiled functions (their paths and contents).

    A module counts when its text names ``njit``; the kernels' options (this module) count too.
    ``root``: the package directory (default: this package's).
    """
    return sources_digest(root)


def sources_digest(root: str | None = None, *, compiled_only: bool = True) -> str:
    """sha256 of the paths and contents of the package's modules: those whose text names ``njit``
    (:func:`compiled_sources_digest`), or with ``compiled_only=False`` every one.

    ``root``: the package directory (default: this package's).
    """
    here = os.path.dirname(os.path.abspath(__file__)) if root is None else root
    h = hashlib.sha256()
    for root, dirs, files in os.walk(here):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            if not name.endswith(".py"):
                continue
            path = os.path.join(root, name)
            with open(path, "rb") as f:
                text = f.read()
            if not compiled_only or b"njit" in text:
                h.update(os.path.relpath(path, here).encode() + b"\0" + text + b"\0")
    return h.hexdigest()


def drop_stale_kernels(digest: str | None = None) -> int:
    """Delete the kernels cached from other sources of the package; returns the files deleted.

    numba stamps a cached function with the contents of the file that defines it, and with
    nothing else, while the loops have the functions of other files compiled into them (LLVM
    inlines them): after an edit or an upgrade of one of those files alone, numba would load the
    loops compiled with the old pieces, beside the new pieces compiled again, a mix that can be
    wrong without a word (a closed loop whose factor and solve of M did not match stopped at
    t = 0). So each cache directory of the kernels keeps the digest of the compiled sources
    (:func:`compiled_sources_digest`), and when the digest differs, or is missing, numba's files
    there (``*.nbi``, ``*.nbc``) are deleted and the new digest is written. numba compiles a
    deleted kernel again; another process that has just read an index of a deleted file does
    too (numba's cache allows for files removed under it). Directories that cannot be read or
    written are left as they are.
    """
    digest = compiled_sources_digest() if digest is None else digest
    removed = 0
    dirs = {cache_directory(f) for f in _kernel_files()}
    for path in sorted(d for d in dirs if d is not None):
        stamp = os.path.join(path, _STAMP)
        try:
            with open(stamp) as f:
                if f.read().strip() == digest:
                    continue
        except OSError:
            pass
        try:
            for name in os.listdir(path):
                if name.endswith((".nbi", ".nbc")):
                    try:
                        os.remove(os.path.join(path, name))
                        removed += 1
                    except FileNotFoundError:
                        pass
            atomic_write(stamp, digest + "\n")
        except OSError:
            continue
    return removed


def _private_directory() -> str | None:
    """``compliant-ilc-numba-USER`` under the temporary directory, this user's only, or None.

    A directory there that another user owns, or that others can write, is not used: numba's
    cache files are loaded as code.
    """
    try:
        user = str(os.getuid()) if hasattr(os, "getuid") else os.getlogin()
    except OSError:
        user = "user"
    path = os.path.join(tempfile.gettempdir(), f"compliant-ilc-numba-{user}")
    try:
        os.makedirs(path, mode=0o700, exist_ok=True)
        st = os.stat(path, follow_symlinks=False)
        if not stat.S_ISDIR(st.st_mode) or st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
            return None
        if hasattr(os, "getuid") and st.st_uid != os.getuid():
            return None
        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return None
    return path


class _CompileInterrupts(event.Listener):
    """Interrupts swallowed in numba's callbacks, raised when a compilation starts or ends.

    Its :meth:`unraisable` (``sys.unraisablehook``) keeps a ``KeyboardInterrupt`` that arrived in
    a callback of llvmlite or numba (where it could not be raised) instead of printing it; the
    next ``numba:compile`` event (the start or the end of a compilation: the end of the one it
    arrived in, or the start of the one after numba's own set-up) raises it as a
    ``KeyboardInterrupt``. Anything else goes to the hook that was there before.
    """

    def __init__(self, hook: Callable[[Any], object]) -> None:
        self.pending = False
        self._hook = hook

    def unraisable(self, info) -> None:
        """``sys.unraisablehook``: keep a KeyboardInterrupt of numba's callbacks, pass the rest on."""
        where = getattr(info.object, "__module__", None) or ""
        if (
            info.exc_type is not None
            and issubclass(info.exc_type, KeyboardInterrupt)
            and where.split(".")[0] in ("llvmlite", "numba")
        ):
            self.pending = True
            return
        self._hook(info)

    def _raise_pending(self) -> None:
        if self.pending:
            self.pending = False
            raise KeyboardInterrupt

    def on_start(self, ev) -> None:
        self._raise_pending()

    def on_end(self, ev) -> None:
        self._raise_pending()


@functools.cache
def guard_compilation() -> _CompileInterrupts:
    """Install :class:`_CompileInterrupts` on numba's ``numba:compile`` events and as
    ``sys.unraisablehook`` (once per process)."""
    listener = _CompileInterrupts(sys.unraisablehook)
    sys.unraisablehook = listener.unraisable
    event.register("numba:compile", listener)
    return listener


class CompileWatch(event.Listener):
    """numba's compilations in this process (cache misses only), announced as they start and timed.

    numba fires ``numba:compile`` only when it compiles, not when it loads a kernel from its
    cache, so a run on a warm cache sees no event. Nested compilations (a kernel compiling the
    functions it calls) count once, as the outermost one.

    Attributes
    ----------
    seconds : float
        Wall time spent in outermost compilations so far [s].
    count : int
        Number of outermost compilations so far.
    """

    def __init__(self) -> None:
        self.seconds = 0.0
        self.count = 0
        self._depth = 0
        self._t0 = 0.0
        self._notice: Callable[[], object] | None = None

    def announce(self, notice: Callable[[], object] | None) -> None:
        """Call ``notice()`` when the next outermost compilation starts (once; None cancels)."""
        self._notice = notice

    def on_start(self, ev) -> None:
        if self._depth == 0:
            self._t0 = time.perf_counter()
            notice, self._notice = self._notice, None
            if notice is not None:
                notice()
        self._depth += 1

    def on_end(self, ev) -> None:
        self._depth = max(self._depth - 1, 0)
        if self._depth == 0:
            self.seconds += time.perf_counter() - self._t0
            self.count += 1


@functools.cache
def compile_watch() -> CompileWatch:
    """The process's :class:`CompileWatch`, registered on numba's ``numba:compile`` events (once)."""
    watch = CompileWatch()
    event.register("numba:compile", watch)
    return watch


@functools.cache
def cache_kernels() -> bool:
    """The ``cache`` option of the kernels' ``numba.njit``: True with a writable cache directory.

    Called when the kernel modules are imported, before their functions are decorated (and
    installs :func:`guard_compilation` for their compilations); with a cache, first deletes the
    kernels cached from other sources (:func:`drop_stale_kernels`). When
    numba's own locations cannot be written, ``NUMBA_CACHE_DIR`` (numba's setting and the
    environment, so that worker processes inherit it) is set to a private directory under the
    temporary directory; when that cannot be had either, returns False after one line on stderr.

    Returns
    -------
    bool
        Whether numba can keep the compiled kernels on disk.
    """
    guard_compilation()
    files = _kernel_files()
    if all(numba_can_cache(f) for f in files):
        drop_stale_kernels()
        return True
    path = _private_directory()
    if path is not None:
        from numba.core import config

        config.CACHE_DIR = path  # type: ignore[attr-defined]
        os.environ["NUMBA_CACHE_DIR"] = path
        if all(numba_can_cache(f) for f in files):
            drop_stale_kernels()
            return True
    sys.stderr.write(
        "compliant-ilc: note: no writable cache directory for the compiled kernels (the package "
        "directory, the user cache and the temporary directory); they are compiled in every process "
        "(set NUMBA_CACHE_DIR to a writable directory to keep them)\n"
    )
    return False


class KernelOptions(NamedTuple):
    """The ``numba.njit`` options of the simulator's kernels (:func:`kernel_options`)."""

    jit: dict[str, Any]
    """Compiled, cached, GIL released, numpy's error model."""
    inline: dict[str, Any]
    """Allocation-free (no reference counting), inlined by LLVM into every caller, callable from Python."""
    leaf: dict[str, Any]
    """As ``inline``, called only from compiled code: no Python wrapper (a call from Python would
    crash the process)."""
    loop: dict[str, Any]
    """Allocation-free loops, functions of their own called from Python."""


@functools.cache
def kernel_options() -> KernelOptions:
    """The options of the simulator's kernels, one set for all their modules.

    Why each is what it is: the performance notes of :mod:`compliant_ilc.model.kernels`.
    """
    jit: dict[str, Any] = dict(cache=cache_kernels(), nogil=True, error_model="numpy")
    inline = dict(jit, _nrt=False, forceinline=True, no_cfunc_wrapper=True)
    return KernelOptions(
        jit, inline, dict(inline, no_cpython_wrapper=True), dict(jit, _nrt=False, no_cfunc_wrapper=True)
    )
