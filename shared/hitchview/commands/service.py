"""The entry point every `services/<name>/main.py` calls: `--settings FILE`, then the runtime.

    sys.exit(main(CanGatewayService, sys.argv[1:]))

Exit status: 0 after a clean stop (SIGTERM, SIGINT, or the input ended), 2 with one line
`<service>: error: ...` on stderr for a bad setting, an unreachable router or a failed input.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hitchview.errors import HitchviewError
from hitchview.service import ENV_PREFIX, Service, run_service

# Exit status for an error the service reports on one line (as the `hitchview` CLI's).
ERROR_EXIT_STATUS = 2
LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def build_parser(service_cls: type[Service[Any]]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=service_cls.name,
        description=(
            f"The {service_cls.name} service of the HitchView stack. Settings come from --settings FILE "
            f"(YAML), each field overridable by the environment variable {ENV_PREFIX}<FIELD>."
        ),
    )
    parser.add_argument("--settings", metavar="FILE", type=Path, help="settings file (YAML)")
    parser.add_argument("--verbose", action="store_true", help="log at DEBUG level")
    return parser


def main(service_cls: type[Service[Any]], argv: Sequence[str] | None = None) -> int:
    """Parse `argv`, run the service until it stops; the process's exit status."""
    args = build_parser(service_cls).parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, format=LOG_FORMAT)
    try:
        return run_service(service_cls, args.settings, os.environ)
    except HitchviewError as exc:
        print(f"{service_cls.name}: error: {exc}", file=sys.stderr)
        return ERROR_EXIT_STATUS
