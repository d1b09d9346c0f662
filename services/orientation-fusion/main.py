"""The orientation-fusion service: `python3 services/orientation-fusion/main.py --settings FILE` (README.md).

The logic lives in the library (`hitchview.nodes.orientation_fusion`); this is only the entry point
every service folder has: settings, then the service runtime until SIGTERM or SIGINT.
"""

import sys

from hitchview.commands.service import main
from hitchview.nodes.orientation_fusion.service import OrientationFusionService

if __name__ == "__main__":
    sys.exit(main(OrientationFusionService, sys.argv[1:]))
