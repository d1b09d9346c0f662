"""The visual-estimator service: `python3 services/visual-estimator/main.py --settings FILE` (README.md).

The logic lives in the library (`hitchview.nodes.visual_estimator`); this is only the entry point
every service folder has: settings, then the service runtime until SIGTERM or SIGINT.
"""

import sys

from hitchview.commands.service import main
from hitchview.nodes.visual_estimator.service import VisualEstimatorService

if __name__ == "__main__":
    sys.exit(main(VisualEstimatorService, sys.argv[1:]))
