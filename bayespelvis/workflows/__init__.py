"""Workflows above the layers: they compose the core (model, frf, update, bayes), io and plots.

Nothing below imports from here. ``batch``: the whole study (cases x versions)
on dask, with a report per run.
"""
