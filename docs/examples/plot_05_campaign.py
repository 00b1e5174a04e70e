"""
A campaign: one method on a small study
=======================================

A campaign runs every method of a study on each of its cases and writes one row per run to
``runs.csv`` and the fraction swung up to ``scores.json``. Studies are data:
:class:`compliant_ilc.Study` of :class:`compliant_ilc.Case`. This one runs the paper's law on the
nominal arm and on one with its masses at 1.25x, with short runs, in this process (``jobs=1``).
"""

import tempfile

import compliant_ilc as ci

study = ci.Study(
    "tiny",
    (ci.Case("nominal"), ci.Case("heavy", "parameters", scale=dict(masses=1.25))),
    methods=("paper",),
    draws=1,
    settings=dict(iterations=4, tf=2.0, hold=0.5, settle=0.5),
)
out = tempfile.mkdtemp()
res = ci.run_campaign(study, out=out, jobs=1, quiet=True, plots=False)
print(res.summary())
for row in res.rows:
    print(row["method"], row["case"], f"final RMS {float(row['final_rms']):.2e} rad", "swung up:", row["swung_up"])
