"""The replay service: `python3 services/replay/main.py --settings FILE` (README.md).

The logic lives in the library (`hitchview.nodes.replay`); this is only the entry point every
service folder has: settings, then the service runtime until SIGTERM or SIGINT.
"""

import sys

from hitchview.commands.service import main
from hitchview.nodes.replay.service import ReplayService

if __name__ == "__main__":
    sys.exit(main(ReplayService, sys.argv[1:]))
