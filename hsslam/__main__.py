"""``python -m hsslam`` runs the command line."""

import sys

from hsslam.cli import main

sys.exit(main())
