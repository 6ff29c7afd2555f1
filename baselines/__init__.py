"""Baselines for the continuum model: the floor-field cellular automaton (:mod:`baselines.ca`).

The automaton reads the same scene files as the continuum solver;
``crowdfv run --model ca`` calls :func:`baselines.ca.run_ca` (one run) or
:func:`baselines.ca.run_ensemble` (``--runs N``). :mod:`baselines.bench`
measures its speed and reproduces the evacuation time versus ``k_s`` curve of
Kirchner & Schadschneider (2002).
"""

from .ca import CAResult, CASimulation, EnsembleResult, run_ca, run_ensemble

__all__ = ["CASimulation", "CAResult", "EnsembleResult", "run_ca", "run_ensemble"]
