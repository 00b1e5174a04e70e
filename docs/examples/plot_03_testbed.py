"""
The emulated testbed: the qbMove arm of Table I
===============================================

The paper's experiments ran on a 2-DoF arm of qbMove Advanced joints, and learned on the
linear-springs model of it. ``lab="testbed"`` adds what a testbed has (a motor position servo, its
speed limit and range, a measurement delay, encoder rounding and noise, joint friction and a
controller period; see :class:`compliant_ilc.Lab`), and implies the measured-mode feedback.
Here the first experiment's arm (preset 20 degrees, payload 0.25 kg, t_f = 5 s) with the gains of
the testbed command in the user guide, and 5 trials (the command runs 8) to keep the build short.
"""

import math

import compliant_ilc as ci

arm = ci.ArmParams.paper(2, elastic="qbmove", theta_s=math.radians(20), payload=0.25)
print(ci.Lab.testbed())

res = ci.swing_up(
    arm,
    lab="testbed",
    nominal="linear-springs",
    fb_gains=(20.0, 5.0, 0.1),
    ff_gains=(50.0, 20.0, 0.5),
    initial_guess="reference",
    tf=5.0,
    iterations=5,
)
print(res.summary())
print("swung up:", "yes" if res.swung_up() else "no")

# %%
# A record keeps the controller's command ``u`` and, under a servo, what the servo applied
# (``u_applied``); the figure draws the last trial's input.
fig = res.plot("input")
