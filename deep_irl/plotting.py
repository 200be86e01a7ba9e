"""Figures of plans on maps: :mod:`deep_irl.app.figures` (what ``deep-irl-plan`` draws), under
the name tests and scripts have used."""

from deep_irl.app.figures import lattice_trace, plot_lattice_plan, plot_plan

__all__ = ["lattice_trace", "plot_lattice_plan", "plot_plan"]
