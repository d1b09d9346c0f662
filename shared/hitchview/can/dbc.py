"""The J1939 IMU DBC (`imu.dbc`, package data beside this module) through cantools: the reference decoder.

`hitchview.can.j1939` decodes the same signals from the bytes directly (it needs the raw values for
the not-available ranges); tests compare the two on random frames. Load the database once and keep
the `DbcDecoder`; messages are matched by PGN because the source address in the identifier varies.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import cantools
import cantools.database
import cantools.j1939
from cantools.database.can import Database, Message

from hitchview.errors import ConfigError, DecodeError

# The shipped DBC: package data of hitchview.can (deploy/j1939/README.md documents it).
DBC_PACKAGE = "hitchview.can"
DBC_FILE_NAME = "imu.dbc"


def default_dbc_path() -> Path:
    """The DBC shipped in the package, in a source tree and in an installed wheel alike."""
    # Wheels install unpacked, so the package's resources are plain files that a Path can name.
    return Path(str(resources.files(DBC_PACKAGE) / DBC_FILE_NAME))


def load_imu_database(path: Path | str | None = None) -> Database:
    """Load the IMU DBC (default: `default_dbc_path()`); ConfigError names the file when it fails."""
    dbc_path = Path(path) if path is not None else default_dbc_path()
    try:
        db = cantools.database.load_file(str(dbc_path))
    except (OSError, cantools.database.errors.UnsupportedDatabaseFormatError) as exc:
        raise ConfigError(f"{dbc_path}: cannot load the J1939 DBC ({exc})") from exc
    if not isinstance(db, Database):
        raise ConfigError(f"{dbc_path}: expected a CAN database")
    return db


class DbcDecoder:
    """Decode J1939 frames with cantools, matching messages by PGN (any source address)."""

    def __init__(self, db: Database | None = None) -> None:
        self.db = db if db is not None else load_imu_database()
        self._by_pgn: dict[int, Message] = {
            cantools.j1939.pgn_from_frame_id(message.frame_id): message  # type: ignore[no-untyped-call, unused-ignore]  # cantools: unannotated (strict-only check)
            for message in self.db.messages
        }

    @property
    def pgns(self) -> tuple[int, ...]:
        return tuple(sorted(self._by_pgn))

    def message_for(self, arbitration_id: int) -> Message | None:
        """The DBC message of this identifier's PGN, or None for another group."""
        return self._by_pgn.get(cantools.j1939.pgn_from_frame_id(arbitration_id))  # type: ignore[no-untyped-call, unused-ignore]  # cantools: unannotated (strict-only check)

    def decode(self, arbitration_id: int, data: bytes, scaling: bool = True) -> dict[str, float]:
        """Signals of one frame (J1939 units and signs). DecodeError for an unknown PGN or bad data."""
        message = self.message_for(arbitration_id)
        if message is None:
            raise DecodeError(f"identifier {arbitration_id:#x}: PGN not in the IMU DBC")
        try:
            values = message.decode_simple(bytes(data), decode_choices=False, scaling=scaling)
        except Exception as exc:  # cantools raises several types for short / bad data
            raise DecodeError(f"identifier {arbitration_id:#x}: {exc}") from exc
        # decode_choices=False: numbers only, never the NamedSignalValue the value type also allows
        return {name: float(value) for name, value in values.items()}  # type: ignore[arg-type]
