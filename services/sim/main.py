"""The sim service: `python3 services/sim/main.py --settings FILE` (README.md).

The logic lives in the library (`hitchview.nodes.sim`); this is only the entry point every
service folder has: settings, then the service runtime until SIGTERM or SIGINT.
"""

import sys

from hitchview.commands.service import main
from hitchview.nodes.sim.service import SimService

if __name__ == "__main__":
    sys.exit(main(SimService, sys.argv[1:]))
