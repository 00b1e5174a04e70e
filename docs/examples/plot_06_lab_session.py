"""
A lab session, rehearsed
========================

When the trials run on a robot's own real-time controller, a lab session keeps the learning in
a directory between trials: the robot plays ``next.csv`` and logs the trial, and the session
learns from the log and writes the next input. :meth:`LabSession.rehearse
<compliant_ilc.experiments.session.LabSession.rehearse>` plays ``next.csv`` on the simulated arm
and writes the log a robot would, so the whole loop can be tried without one. Here on the
emulated testbed, with three 2 s trials.
"""

import math
import pathlib
import tempfile

import compliant_ilc as ci
from compliant_ilc.experiments.session import LabSession

arm = ci.ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(20.0), payload=0.25)
spec = ci.SwingUpSpec.from_keywords(
    arm,
    nominal="linear-springs",
    lab="testbed",
    fb_gains=(20.0, 5.0, 0.1),
    ff_gains=(50.0, 20.0, 0.5),
    initial_guess="reference",
    noise=0.002,
    tf=2.0,
    iterations=3,
    settle=0.0,
)
where = pathlib.Path(tempfile.mkdtemp())
session = LabSession.create(where / "sess", spec)
print(sorted(p.name for p in (where / "sess").iterdir() if not p.name.startswith(".")))

# %%
# Each trial: play ``next.csv`` (here rehearsed on the simulated arm, logged as CSV), then learn
# from the log, which rewrites ``next.csv``.
for j in range(spec.run.iterations):
    log = where / f"trial{j + 1}.csv"
    session.rehearse(log)
    row = session.add_trial(log)
    print(f"trial {row.trial}: RMS {row.rms:.3e} rad ({row.status})")

# %%
print(session.summary())
