"""The camera-agent service: `python3 services/camera-agent/main.py --settings FILE` (README.md).

The logic lives in the library (`hitchview.nodes.camera_agent`); this is only the entry point
every service folder has: settings, then the service runtime until SIGTERM or SIGINT.
"""

import sys

from hitchview.commands.service import main
from hitchview.nodes.camera_agent.service import CameraAgentService

if __name__ == "__main__":
    sys.exit(main(CameraAgentService, sys.argv[1:]))
