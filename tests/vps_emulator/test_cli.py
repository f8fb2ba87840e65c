"""`vps-emulator --help` states every option's default (the bench's mode above all: lockstep,
while hil-host's sync defaults to free)."""

from __future__ import annotations

from vps_emulator.__main__ import build_parser


def test_help_shows_the_defaults() -> None:
    text = " ".join(build_parser().format_help().split())
    assert "(default: lockstep)" in text and "(default: auto)" in text
    assert "(default: realtime)" in text
