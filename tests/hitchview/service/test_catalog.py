"""The service list loader: typed entries, commands, and one-line errors naming the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from hitchview.errors import ConfigError
from hitchview.service import load_service_list
from hitchview.testing import fuzzed_inputs


def test_entries_and_their_commands(tmp_path: Path) -> None:
    path = tmp_path / "services.yaml"
    path.write_text(
        "services:\n"
        "  - {name: cam-agent, main: services/cam-agent/main.py, settings: services/cam-agent/s.yaml}\n"
    )
    (entry,) = load_service_list(path)
    assert entry.folder == "services/cam-agent"
    assert entry.command() == [
        "python3",
        "services/cam-agent/main.py",
        "--settings",
        "services/cam-agent/s.yaml",
    ]


def test_several_entries_of_one_service_folder(tmp_path: Path) -> None:
    path = tmp_path / "services.yaml"
    path.write_text(
        "services:\n"
        "  - name: cam-agent-cam1\n"
        "    service: cam-agent\n"
        "    main: services/cam-agent/main.py\n"
        "    settings: services/cam-agent/s.yaml\n"
        "    environment: {HITCHVIEW_CAMERA: cam1}\n"
    )
    (entry,) = load_service_list(path)
    assert entry.folder == "services/cam-agent" and entry.environment == {"HITCHVIEW_CAMERA": "cam1"}
    assert entry.command()[1] == "services/cam-agent/main.py"


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("services: []\n", "services: List should have at least 1 item"),
        ("services:\n  - {name: a, main: services/a/main.py}\n", "services[a].settings: missing"),
        (
            "services:\n  - {name: a, main: elsewhere/main.py, settings: services/a/s.yaml}\n",
            "expected a path inside services/a/",
        ),
        (
            "services:\n"
            "  - {name: a, main: services/a/main.py, settings: services/a/s.yaml}\n"
            "  - {name: a, main: services/a/main.py, settings: services/a/s.yaml}\n",
            "a twice",
        ),
        ("services:\n  - {name: A B, main: x, settings: y}\n", "services[A B].name"),
        (
            "services:\n  - {name: b, service: a, main: services/b/main.py, settings: services/a/s.yaml}\n",
            "expected a path inside services/a/",
        ),
        (
            "services:\n  - {name: a, main: services/a/main.py, settings: services/a/s.yaml,"
            " environment: {PATH: /tmp}}\n",
            "expected a settings variable HITCHVIEW_<FIELD>",
        ),
        (
            "services:\n  - {name: a, main: services/a/main.py, settings: services/a/s.yaml,"
            " publishes: [/hitchview/v/imu]}\n",
            "expected a key expression under hitchview/<vehicle>/",
        ),
    ],
)
def test_bad_lists_are_one_line_naming_the_file(tmp_path: Path, text: str, expected: str) -> None:
    path = tmp_path / "services.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_service_list(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and expected in message and "\n" not in message


REPO = Path(__file__).resolve().parents[3]
SERVICE_LIST = REPO / "services" / "services.yaml"
FUZZ_CASES = 45
FUZZ_SEED = 15


def test_a_damaged_service_list_is_a_config_error_naming_the_file(tmp_path: Path) -> None:
    for i, (kind, data) in enumerate(fuzzed_inputs(SERVICE_LIST.read_bytes(), FUZZ_CASES, FUZZ_SEED)):
        path = tmp_path / f"damaged{i}.yaml"
        path.write_bytes(data)
        try:
            load_service_list(path)
        except ConfigError as exc:
            assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc), (kind, str(exc))
        else:  # a cut between entries or a flip in a comment leaves a valid list
            assert kind != "random bytes", kind
