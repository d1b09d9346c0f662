"""`hitchview demo` is `hitchview up` under another name: the same options, parsed the same, the same run."""

from __future__ import annotations

from hitchview.cli import build_parser
from hitchview.commands import up

OPTIONS = [
    "--world", "parking", "--manoeuvre", "articulate", "--duration", "3", "--record", "r.mcap",
    "--out", "o", "--listen", "tcp/127.0.0.1:7999", "--vehicle", "wheel-loader",
]  # fmt: skip


def test_demo_is_up() -> None:
    parser = build_parser()
    demo, same = parser.parse_args(["demo", *OPTIONS]), parser.parse_args(["up", *OPTIONS])
    assert demo.func is up.run
    assert {**vars(demo), "command": "up"} == vars(same)
    assert vars(parser.parse_args(["demo"])) == {**vars(parser.parse_args(["up"])), "command": "demo"}
