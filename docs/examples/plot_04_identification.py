"""
Identification: the arm's parameters from its trials
====================================================

:func:`compliant_ilc.identify` fits the arm's physical parameters to recorded trials (sample
times, measured joint angles, applied input). Here the "unknown" arm is the paper's 2-DoF arm,
the start of the fit a +-25% draw around it, and the data two 3 s simulated recordings of a
multisine designed on the model to stay within 0.8 rad, with 0.002 rad of encoder noise.
"""

import numpy as np

import compliant_ilc as ci

plant = ci.ArmParams.paper(2)  # the arm (unknown to the fit)
guess = plant.perturbed(np.random.default_rng(0), 0.25)  # a +-25% model of it
ex = ci.design_excitation(guess, duration=3.0, max_angle=0.8)  # bounded multisine around hanging
logs = [ci.simulate(plant, ex.u, noise=0.002, seed=s).record for s in range(2)]
fit = ci.identify(guess, logs)
print(fit.summary())

# %%
# The fitted stiffness and damping against the plant's and the start's:
for field in ("stiffness", "damping"):
    print(
        f"{field:10s} plant {getattr(plant, field)}  start {np.round(getattr(guess, field), 4)}  "
        f"fit {np.round(getattr(fit.arm, field), 4)}"
    )

# %%
fig = fit.plot()
