"""Matplotlib figures of hsslam results.

Figures are drawn on a bare :class:`matplotlib.figure.Figure` with the Agg canvas, so importing
this package never selects a GUI backend and plotting works on headless machines.

- :func:`plot_gvg`: a map with its GVG;
- :func:`plot_run`: a SLAM run's estimated graph over the true GVG, wrong associations and
  each node's covariance relative to the node it was reached from.
"""

from hsslam.plot.gvg import plot_gvg
from hsslam.plot.run import plot_run
from hsslam.plot.sweep import plot_open_nodes, plot_success, plot_sweep, plot_travel

__all__ = ["plot_gvg", "plot_open_nodes", "plot_run", "plot_success", "plot_sweep", "plot_travel"]
