"""hsslam: topological SLAM in hyper-symmetric environments.

The library implements Doh et al., "A Robust General Voronoi Graph based SLAM for a Hyper
Symmetric Environment" (IROS 2003) on a gtsam factor graph: the Generalized Voronoi Graph (GVG)
of an occupancy grid is the map, breadth-first node navigation (RNNA) keeps few nodes open,
the path-comparison method (PC-method) calibrates odometry, and multi-layered data
association (MLDA) decides whether a node is new or one already seen.
"""

import logging

from hsslam.errors import HSSLAMError

__version__ = "0.1.0"

# A library logs and leaves the output to the application: nothing is printed unless the
# application configures logging (the ``hsslam`` command does; ``-v``/``-q`` set the level).
logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = ["HSSLAMError", "__version__"]
