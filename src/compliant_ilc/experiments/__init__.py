"""The paper's scenarios (Sec. IV) and Table I as data; :func:`reproduce` re-runs them."""

from .reproduce import reproduce, run_scenario
from .scenarios import CONFIGS, PAPER_CLAIMS, TABLE_I, Scenario, TableRow, scenarios

__all__ = ["reproduce", "run_scenario", "scenarios", "Scenario", "TableRow", "TABLE_I", "PAPER_CLAIMS", "CONFIGS"]
