"""The can-gateway service: `python3 services/can-gateway/main.py --settings FILE` (README.md).

The logic lives in the library (`hitchview.nodes.can_gateway`); this is only the entry point every
service folder has: settings, then the service runtime until SIGTERM or SIGINT.
"""

import sys

from hitchview.commands.service import main
from hitchview.nodes.can_gateway.service import CanGatewayService

if __name__ == "__main__":
    sys.exit(main(CanGatewayService, sys.argv[1:]))
