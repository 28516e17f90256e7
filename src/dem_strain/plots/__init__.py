"""Figures (the only layer that imports matplotlib; figures are drawn on the Agg canvas).

>>> from dem_strain.plots import plot_tessellation, save_figure
>>> save_figure(plot_tessellation(network, arrows=True), "tessellation.svg")
"""

from .figures import (FIELDS, FORMATS, face_polygons, plot_force_chains, plot_local_strain,
                      plot_rose, plot_tessellation, save_figure)

__all__ = ["FIELDS", "FORMATS", "face_polygons", "plot_force_chains", "plot_local_strain",
           "plot_rose", "plot_tessellation", "save_figure"]
