"""Shared helpers for the model and simulator tests: random arms, random states, error norms."""

from __future__ import annotations

import io
import os
import signal

import numpy as np
import pytest
from hypothesis import settings

from compliant_ilc import ArmParams

# CI draws the same property examples at every run (a failure there is reproducible); local runs
# draw new ones, which is how new counterexamples are found
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

# A shell starts a background job (`cmd &` without job control, nohup) with SIGINT ignored, and
# Python then installs no KeyboardInterrupt handler, in this process or in the processes it
# starts. The tests of Ctrl-C need the interactive disposition: Python's handler here, and, as
# a handled signal is reset at exec, the default one in every child.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(autouse=True)
def _no_kept_designs():
    """Each test designs its own feedback: none reuses a design an earlier test left in the process."""
    from compliant_ilc.ilc.designed import clear_design_cache

    clear_design_cache()
    yield
    clear_design_cache()


def relative_error(actual, expected) -> float:
    """Norm-wise relative error ``||actual - expected|| / ||expected||`` (absolute if expected is 0)."""
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape, f"shape {actual.shape} != {expected.shape}"
    scale = np.linalg.norm(expected)
    err = np.linalg.norm(actual - expected)
    return float(err / scale) if scale > 0.0 else float(err)


def make_random_arm(
    rng: np.random.Generator,
    n: int,
    *,
    elastic: str = "linear",
    input: str = "torque",
    actuated=(0,),
    gravity: float | None = None,
) -> ArmParams:
    """An arm with non-paper link parameters drawn from physically plausible ranges.

    The centre of mass may lie anywhere in [0, 1.2 l] along the link, so that the
    tests do not depend on ``a_i < l_i``.
    """
    lengths = rng.uniform(0.05, 0.5, n)
    kw = dict(
        masses=rng.uniform(0.1, 2.0, n),
        inertias=rng.uniform(1e-3, 5e-2, n),
        lengths=lengths,
        com=rng.uniform(0.0, 1.2, n) * lengths,
        damping=rng.uniform(0.0, 0.5, n),
        actuated=tuple(actuated),
        input=input,
        gravity=float(rng.uniform(5.0, 15.0)) if gravity is None else gravity,
    )
    if elastic == "linear":
        kw.update(elastic="linear", stiffness=rng.uniform(0.2, 3.0, n))
    else:
        kw.update(elastic="qbmove", theta_s=rng.uniform(0.0, 0.4, n))
    return ArmParams(**kw)


def make_random_state(rng: np.random.Generator, p: ArmParams):
    """A random state ``(q, qd, u)``: angles over the whole circle, velocities up to 5 rad/s.

    The input is a torque [N m] or a motor equilibrium [rad] depending on ``p.input``;
    equilibria stay within 0.6 rad of ``q`` so qbMove torques remain moderate.
    """
    q = rng.uniform(-np.pi, np.pi, p.n)
    qd = rng.uniform(-5.0, 5.0, p.n)
    if p.input == "torque":
        u = rng.uniform(-2.0, 2.0, p.m)
    else:
        u = q[list(p.actuated)] + rng.uniform(-0.6, 0.6, p.m)
    return q, qd, u


@pytest.fixture(scope="session")
def rel_err():
    """The norm-wise relative error function."""
    return relative_error


@pytest.fixture(scope="session")
def random_arm():
    """Factory ``random_arm(rng, n, elastic=..., input=..., actuated=..., gravity=...)``."""
    return make_random_arm


@pytest.fixture(scope="session")
def random_state():
    """Factory ``random_state(rng, arm) -> (q, qd, u)``."""
    return make_random_state


def run_cli(argv):
    """``compliant-ilc argv`` in this process: (exit status, stdout, stderr)."""
    from compliant_ilc.cli import main

    out, err = io.StringIO(), io.StringIO()
    code = main(argv, out=out, err=err)
    return code, out.getvalue(), err.getvalue()


def one_error_line(err):
    """The single ``compliant-ilc: error:`` line that refused input leaves on stderr (asserted)."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("compliant-ilc: error:"), err
    return lines[0]
