"""The recorder service: `python3 services/recorder/main.py --settings FILE` (README.md).

The logic lives in the library (`hitchview.nodes.recorder`); this is only the entry point every
service folder has: settings, then the service runtime until SIGTERM or SIGINT.
"""

import sys

from hitchview.commands.service import main
from hitchview.nodes.recorder.service import RecorderService

if __name__ == "__main__":
    sys.exit(main(RecorderService, sys.argv[1:]))
