"""Optimal trajectories for the four scenarios: indirect (Pontryagin) and direct solvers, the stored
nominal solutions, and backward generation of optimal examples (BGOE) for behavioural cloning.

Submodules import heyoka/scipy on use; see ``README.md`` in this folder for results and formats.
"""

from spacegc_envs.expert.solutions import NOMINAL, Solution, load_solution, propagate_solution

__all__ = ["NOMINAL", "Solution", "load_solution", "propagate_solution"]
