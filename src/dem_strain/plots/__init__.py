"""Figures (the only layer that imports matplotlib; figures are drawn on the Agg canvas).

>>> from dem_strain.plots import plot_tessellation, save_figure
>>> save_figure(plot_tessellation(network, arrows=True), "tessellation.svg")

The names load lazily, so the CLI can register ``plot`` without importing matplotlib.
"""

__all__ = ["FIELDS", "FORMATS", "face_polygons", "plot_force_chains", "plot_local_strain",
           "plot_rose", "plot_tessellation", "save_figure"]


def __getattr__(name):
    if name in __all__:
        from . import figures
        return getattr(figures, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
