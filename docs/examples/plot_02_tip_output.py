"""
The tip output with the norm-optimal method
===========================================

The paper's task is the tip angle y = q_1 + q_2 (eq. 37). On the paper's arm it is non-minimum
phase at the upright, and the paper's law with Theorem 2's feedback diverges there. The
norm-optimal method runs with a low-gain stabilizing feedback and a non-causal update on the
linearization of the nominal model; it needs a hold after t_f (``hold``, here 1 s) in its
objective. A short transition (t_f = 2 s) and 3 iterations keep the build short.
"""

import compliant_ilc as ci

res = ci.swing_up(ci.ArmParams.paper(2), output="tip", method="norm-optimal", tf=2.0, hold=1.0, iterations=3)
print(res.summary())
print("swung up:", "yes" if res.swung_up() else "no")

# %%
fig = res.plot("tracking")
