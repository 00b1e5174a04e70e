"""Fixed-step RK4 closed-loop trials, batches and noise."""

from .trial import Trial, simulate, simulate_batch, time_grid

__all__ = ["Trial", "simulate", "simulate_batch", "time_grid"]
