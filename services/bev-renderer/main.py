"""The bev-renderer service: `python3 services/bev-renderer/main.py --settings FILE` (README.md).

The logic lives in the library (`hitchview.nodes.bev_renderer`); this is only the entry point
every service folder has: settings, then the service runtime until SIGTERM or SIGINT.
"""

import sys

from hitchview.commands.service import main
from hitchview.nodes.bev_renderer.service import BevRendererService

if __name__ == "__main__":
    sys.exit(main(BevRendererService, sys.argv[1:]))
