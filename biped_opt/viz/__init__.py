"""Figures: style, the paper's figures, maps.

Every function draws one figure from plain numpy arrays or a tidy DataFrame, writes a PNG at
``path`` (parent folders created) and returns the path, so a figure can be redrawn from a
results table alone; ``from biped_opt import viz`` then ``viz.stick_figure(trace, path, title)``.

  * `viz.style` -- the Okabe-Ito palette, one colour and marker per gait class, saving.
  * `viz.gait` -- figures of one trace: the paper's Figs. 4-6 (Iida, Rummel & Seyfarth, 2007).
  * `viz.sweeps` -- figures of a sweep table: Fig. 7, a 2-D map, a walk-to-run transition.
  * `viz.search` -- Pareto fronts, the MAP-Elites archive, parallel coordinates, search history.
  * `viz.floquet` -- Floquet multipliers in the complex plane.
  * `viz.calibration` -- the identification's criteria map, the robustness report.
  * `viz.compare_methods` -- the method comparison: IQM curves and the held-out targets' ECDF.
  * `viz.animation` -- the stick figure in motion with its ground forces (GIF or MP4).
"""
from biped_opt.viz.animation import animate
from biped_opt.viz.calibration import criteria_map, robustness_figure
from biped_opt.viz.compare_methods import comparison_ecdf_figure, comparison_figure
from biped_opt.viz.floquet import multiplier_figure
from biped_opt.viz.gait import phase_plot, stance_aligned, stick_figure
from biped_opt.viz.search import archive_map, parallel_coordinates, pareto_figure, search_history
from biped_opt.viz.style import GAIT_COLORS, GAIT_MARKERS, LEG_COLORS, LEG_NAMES
from biped_opt.viz.sweeps import map_figure, preferred_values, sweep_figure, transition_figure

__all__ = [
    "GAIT_COLORS",
    "GAIT_MARKERS",
    "LEG_COLORS",
    "LEG_NAMES",
    "stick_figure",
    "stance_aligned",
    "phase_plot",
    "preferred_values",
    "sweep_figure",
    "map_figure",
    "transition_figure",
    "pareto_figure",
    "archive_map",
    "parallel_coordinates",
    "search_history",
    "multiplier_figure",
    "animate",
    "comparison_figure",
    "comparison_ecdf_figure",
    "criteria_map",
    "robustness_figure",
]
