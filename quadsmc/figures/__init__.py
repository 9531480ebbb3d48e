"""Figures: every drawing of a result, a trajectory or a tuning, and the one saver (:func:`quadsmc.figures.plots.save_figure`) that writes them all with the same overwrite rule."""
