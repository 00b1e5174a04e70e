"""Where the compiled kernels are cached when numba's own locations cannot be written."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
from conftest import run_cli

SRC = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "src")


def _unwritable_install(tmp_path):
    """A copy of the package where no ``__pycache__`` can be made (each is a file) and a ``$HOME``
    whose ``.cache`` is a file: neither numba's in-tree nor its user-wide cache can be written
    (true for root too, unlike permission bits)."""
    pkg = tmp_path / "site"
    shutil.copytree(
        os.path.join(SRC, "compliant_ilc"), pkg / "compliant_ilc", ignore=shutil.ignore_patterns("__pycache__")
    )
    for d, _, _ in os.walk(pkg):
        open(os.path.join(d, "__pycache__"), "w").close()
    home = tmp_path / "home"
    home.mkdir()
    (home / ".cache").write_text("")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    mpl = tmp_path / "mpl"
    mpl.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(PYTHONPATH=str(pkg), HOME=str(home), TMPDIR=str(tmp), MPLCONFIGDIR=str(mpl), MPLBACKEND="Agg")
    env.pop("XDG_CACHE_HOME", None)
    return env, tmp


def test_version_help_and_the_kernels_without_a_writable_package_or_home(tmp_path):
    env, tmp = _unwritable_install(tmp_path)
    for argv, word in ((["--version"], "compliant-ilc 0.1"), (["--help"], "exit status")):
        code = (
            "import runpy, sys; sys.argv[0] = 'compliant-ilc'; runpy.run_module('compliant_ilc', run_name='__main__')"
        )
        p = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, env=env)
        assert p.returncode == 0 and word in p.stdout and p.stderr == "", p.stderr
    code = (
        "import sys, compliant_ilc.cli\n"
        "compliant_ilc.cli.build_parser().format_help()\n"
        "assert 'numba' not in sys.modules\n"
        "import compliant_ilc.simulate.kernels, compliant_ilc.simulate.trial, compliant_ilc.ilc.classic\n"
        "import compliant_ilc.ilc.lifted, numba\n"
        "print(numba.config.CACHE_DIR)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    cache = p.stdout.strip()
    assert os.path.dirname(cache) == str(tmp) and os.path.basename(cache).startswith("compliant-ilc-numba-")
    assert os.stat(cache).st_mode & 0o077 == 0  # this user's only


def test_no_writable_place_at_all_compiles_without_a_cache_and_says_so(tmp_path, monkeypatch, capsys):
    from numba.core import config

    from compliant_ilc import _jit

    monkeypatch.setattr(config, "CACHE_DIR", config.CACHE_DIR)
    monkeypatch.setattr(_jit, "numba_can_cache", lambda py_file: False)
    blocked = tmp_path / "file"
    blocked.write_text("")
    monkeypatch.setattr(_jit.tempfile, "tempdir", str(blocked / "tmp"))  # under a file: cannot be made
    assert _jit.cache_kernels.__wrapped__() is False
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "NUMBA_CACHE_DIR" in err


def test_a_shared_temporary_cache_directory_is_not_used(tmp_path, monkeypatch):
    """Another user's (or a world-writable) directory of that name could hold code: not used."""
    from compliant_ilc import _jit

    monkeypatch.setattr(_jit.tempfile, "tempdir", str(tmp_path))
    path = _jit._private_directory()
    assert path is not None and os.path.dirname(path) == str(tmp_path)
    os.chmod(path, 0o777)
    assert _jit._private_directory() is None


@pytest.mark.slow
def test_a_run_without_a_writable_package_or_home_compiles_into_the_temporary_cache(tmp_path):
    """End to end: the kernels compile (minutes: an empty cache) and run; the second run loads them."""
    env, tmp = _unwritable_install(tmp_path)
    argv = [sys.executable, "-m", "compliant_ilc", "swingup", "--tf", "1", "--iterations", "1", "--settle", "0"]
    argv += ["--no-plots", "--quiet", "--out", str(tmp_path / "run")]
    p = subprocess.run(argv, capture_output=True, text=True, env=env)
    assert p.returncode in (0, 1) and "Traceback" not in p.stderr, p.stderr
    assert any(f.endswith(".nbi") for _, _, fs in os.walk(tmp) for f in fs)


# ---------------------------------------------------------------------------------------------
# Ctrl-C while the kernels compile

_INTERRUPTED_COMPILE = """
import sys
from numba.core.registry import cpu_target

engine = cpu_target.target_context.codegen()._engine._ee
notify, calls = engine._object_cache_notify, []


def interrupted(module, buf):  # Ctrl-C arriving while LLVM hands numba the object code
    calls.append(module.name)
    if len(calls) == {n}:
        raise KeyboardInterrupt
    return notify(module, buf)


engine._object_cache_notify = interrupted
from compliant_ilc.cli import main

sys.exit(main(sys.argv[1:]))
"""


def _swingup_argv(out):
    return ["swingup", "--tf", "1", "--iterations", "2", "--settle", "0", "--no-plots", "--quiet", "--out", str(out)]


def _ends_as_an_interrupt(p, out):
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 130 and len(lines) == 1 and lines[0].startswith("compliant-ilc: interrupted"), p.stderr
    summary = out / "summary.json"
    if summary.exists():  # interrupted after the first trials: the record says so
        assert json.loads(summary.read_text())["interrupted"] is True


@pytest.mark.parametrize("n", [1, 3, 5])
def test_an_interrupt_swallowed_in_a_compilation_callback_ends_as_an_interrupt(tmp_path, n):
    """The KeyboardInterrupt raised in numba's object-code callback (which ctypes swallows, and
    after which numba failed with "no compiled object yet") ends the command as Ctrl-C does."""
    env = dict(os.environ, PYTHONPATH=SRC, NUMBA_CACHE_DIR=str(tmp_path / "cache"), MPLBACKEND="Agg")
    code = _INTERRUPTED_COMPILE.replace("{n}", str(n))
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-c", code, *_swingup_argv(out)], capture_output=True, text=True, env=env)
    _ends_as_an_interrupt(p, out)


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX signals")
def test_ctrl_c_while_the_kernels_compile_ends_as_an_interrupt(tmp_path):
    """SIGINT at several moments of a first run on an empty cache (the library's imports, then compiling)."""
    for delay in (0.3, 0.6, 1.0, 2.0, 3.0, 4.5, 6.0, 8.0):
        env = dict(os.environ, PYTHONPATH=SRC, NUMBA_CACHE_DIR=str(tmp_path / f"cache{delay}"), MPLBACKEND="Agg")
        out = tmp_path / f"run{delay}"
        argv = [sys.executable, "-m", "compliant_ilc", *_swingup_argv(out)]
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        try:
            time.sleep(delay)
            proc.send_signal(signal.SIGINT)
            stdout, stderr = proc.communicate(timeout=300)
        finally:
            if proc.poll() is None:
                proc.kill()
        _ends_as_an_interrupt(subprocess.CompletedProcess(argv, proc.returncode, stdout, stderr), out)


def _fresh_kernel():
    """A numba function compiled on its first call (no cache): one real ``numba:compile``."""
    import numba

    @numba.njit(cache=False)
    def add_one(x):
        return x + 1.0

    return add_one


def test_the_compile_watch_announces_a_compilation_once_and_times_it():
    from compliant_ilc._jit import compile_watch

    watch = compile_watch()
    seconds, count = watch.seconds, watch.count
    notices = []
    watch.announce(lambda: notices.append("start"))
    kernel = _fresh_kernel()
    assert kernel(1.0) == 2.0
    assert notices == ["start"]
    assert watch.count == count + 1
    assert watch.seconds > seconds
    kernel(2.0)  # compiled already: no event
    _fresh_kernel()(3.0)  # a second compilation: the notice was used up
    assert notices == ["start"]
    assert watch.count == count + 2


def test_the_swingup_progress_names_a_compiling_step_and_its_compile_time():
    import io

    from compliant_ilc.cli._common import _Progress

    err = io.StringIO()
    progress = _Progress(err, quiet=False)
    progress.phase("designing a minimum-phase output")
    _fresh_kernel()(1.0)
    progress.expect_compile("the first trial")  # no compilation follows: nothing said
    progress.done()
    lines = err.getvalue().splitlines()
    assert lines[0] == "designing a minimum-phase output"
    assert lines[1].startswith("compiling kernels for this machine")
    assert lines[2].startswith("compiling took ") and "(1 kernel;" in lines[2]
    assert len(lines) == 3

    quiet = io.StringIO()
    progress = _Progress(quiet, quiet=True)
    progress.phase("designing")
    _fresh_kernel()(1.0)
    progress.done()
    assert quiet.getvalue() == ""


def test_an_interrupt_during_the_imports_is_held_until_they_are_done(tmp_path, monkeypatch):
    """Ctrl-C inside an import of the commands' libraries: the import completes, then the interrupt."""
    from compliant_ilc import cli

    (tmp_path / "interrupted_import.py").write_text(
        "import os, signal\nos.kill(os.getpid(), signal.SIGINT)\nDONE = True\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(cli, "_LIBRARIES", ("interrupted_import",))
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        cli._load_libraries()
    assert sys.modules["interrupted_import"].DONE is True  # imported whole, not cut short
    assert signal.getsignal(signal.SIGINT) is before
    # through the command line: one line, status 130, no work done
    monkeypatch.setattr(cli, "_LIBRARIES", ("interrupted_import_2",))
    (tmp_path / "interrupted_import_2.py").write_text("import os, signal\nos.kill(os.getpid(), signal.SIGINT)\n")
    code, _, err = run_cli(["swingup", "--tf", "1", "--iterations", "1", "--no-plots", "--out", str(tmp_path / "r")])
    assert (
        code == 130
        and err.strip() == "compliant-ilc: interrupted"
        and not os.path.exists(tmp_path / "r" / "summary.json")
    )


# ---------------------------------------------------------------------------------------------
# kernels compiled without a Python wrapper are called from compiled code only


def _wrapperless_kernels() -> dict:
    """name -> module of every compiled function of the package built with ``no_cpython_wrapper``."""
    import importlib
    import pkgutil

    import numba

    import compliant_ilc

    found = {}
    for info in pkgutil.walk_packages(compliant_ilc.__path__, "compliant_ilc."):
        if info.name.endswith("__main__"):
            continue
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if isinstance(obj, numba.core.registry.CPUDispatcher) and obj.targetoptions.get("no_cpython_wrapper"):
                found[name] = obj.py_func.__module__
    return found


def _python_references(tree) -> set:
    """Names referred to inside the functions of ``tree`` that are not compiled (plain Python)."""
    import ast

    def compiled(fn) -> bool:
        return any("njit" in ast.unparse(d) or "jit(" in ast.unparse(d) for d in fn.decorator_list)

    names: set = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and not compiled(node):
            for inner in ast.walk(node):
                if isinstance(inner, ast.Name):
                    names.add(inner.id)
                elif isinstance(inner, ast.Attribute):
                    names.add(inner.attr)
    return names


def test_kernels_without_a_python_wrapper_are_not_called_from_python():
    """Calling a kernel compiled with ``no_cpython_wrapper`` from Python crashes the process
    (a segmentation fault, no error): such kernels are named in compiled functions only."""
    import ast
    import pathlib

    import compliant_ilc

    wrapperless = _wrapperless_kernels()
    assert {"mass_bias", "rk4_step_ws", "implicit_feedback", "dinv_gain", "load_state"} <= set(wrapperless)
    root = pathlib.Path(compliant_ilc.__file__).parent
    offenders = []
    for path in sorted(root.rglob("*.py")):
        used = _python_references(ast.parse(path.read_text(), str(path)))
        offenders += [f"{path.relative_to(root)}: {name}" for name in sorted(used & set(wrapperless))]
    assert offenders == []


def test_the_wrapper_check_finds_a_python_caller():
    import ast

    tree = ast.parse(
        "import numba as nb\n"
        "@nb.njit\n"
        "def compiled(q):\n    return mass_bias(q)\n"
        "def plain(q):\n    return k.rk4_step_ws(q)\n"
    )
    assert {"rk4_step_ws"} <= _python_references(tree)
    assert "mass_bias" not in _python_references(tree)


def test_kernels_cached_from_other_sources_are_deleted(tmp_path, monkeypatch):
    """numba stamps a cached loop with its own file only: the package drops its caches when any
    compiled source changed, and keeps them (and everything else there) while none did."""
    from compliant_ilc import _jit

    dirs = {"a.py": tmp_path / "a", "b.py": tmp_path / "b"}
    for d in dirs.values():
        d.mkdir()
        for name in (
            "kernels._trial_loop-421.py311.nbi",
            "kernels._trial_loop-421.py311.1.nbc",
            "kernels.cpython-311.pyc",
        ):
            (d / name).write_text("x")
    monkeypatch.setattr(_jit, "_kernel_files", lambda: list(dirs))
    monkeypatch.setattr(_jit, "cache_directory", lambda f: str(dirs[f]))
    assert _jit.drop_stale_kernels("one") == 4  # no digest yet: numba's files of both directories
    for d in dirs.values():
        assert sorted(os.listdir(d)) == ["compliant_ilc-kernels.sha256", "kernels.cpython-311.pyc"]
        (d / "kernels._trial_loop-421.py311.nbi").write_text("x")
    assert _jit.drop_stale_kernels("one") == 0  # the same sources: the new cache stays
    assert all((d / "kernels._trial_loop-421.py311.nbi").exists() for d in dirs.values())
    assert _jit.drop_stale_kernels("two") == 2  # another source: dropped, the new digest kept
    assert all((d / "compliant_ilc-kernels.sha256").read_text().strip() == "two" for d in dirs.values())


def test_the_digest_follows_the_compiled_sources_only(tmp_path):
    from compliant_ilc import _jit

    pkg = tmp_path / "compliant_ilc"
    shutil.copytree(os.path.join(SRC, "compliant_ilc"), pkg, ignore=shutil.ignore_patterns("__pycache__"))
    first = _jit.compiled_sources_digest(str(pkg))
    with open(pkg / "ilc" / "paper.py", "a") as f:  # a module without compiled functions
        f.write("\n# a comment\n")
    assert _jit.compiled_sources_digest(str(pkg)) == first
    with open(pkg / "simulate" / "_implicit.py", "a") as f:  # compiled into the closed-loop sample
        f.write("\n# a comment\n")
    assert _jit.compiled_sources_digest(str(pkg)) != first
