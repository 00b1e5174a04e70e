"""
The main job: a swing-up of the paper's 2-DoF arm
=================================================

``compliant-ilc swingup`` learns the swing-up of the paper's 2-DoF arm (Sec. IV-A: only joint 1
driven) along the minimum-jerk reference with Table I's gains, on the minimum-phase output the
analysis designs. The same from Python is :func:`compliant_ilc.swing_up`. To keep the build short
this example shortens the transition to t_f = 3 s and runs 5 iterations (the command's defaults
are 5 s and 15).
"""

import compliant_ilc as ci

res = ci.swing_up(ci.ArmParams.paper(2), tf=3.0, iterations=5)
print(res.summary())

# %%
# ``res.rms`` is the tracking RMS per iteration [rad], ``res.trials[-1]`` the last trial (its
# ``q`` has shape (K, n), time along axis 0), and ``res.swung_up()`` the verdict of the command's
# exit status.
print("RMS per iteration [rad]:", " ".join(f"{r:.2e}" for r in res.rms))
print("swung up:", "yes" if res.swung_up() else "no")

# %%
# The learning at a glance: the RMS per iteration, the tracking, the joints and the input split
# into its feedforward and feedback parts.
fig = res.plot()
