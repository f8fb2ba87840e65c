"""A CLI that explains itself: every option of every command has help, defaults are shown,
every command has a description, and `--version` answers."""

from __future__ import annotations

import argparse

import pytest

from hil import cli
from hil.commands import host as host_cli


def _parsers() -> list[tuple[str, argparse.ArgumentParser]]:
    found = []

    def walk(name: str, parser: argparse.ArgumentParser) -> None:
        found.append((name, parser))
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub in action.choices.items():
                    walk(f"{name} {sub_name}", sub)

    walk("hil", cli.build_parser())
    walk("hil-host", host_cli.build_parser())
    return found


@pytest.mark.parametrize("name,parser", _parsers(), ids=lambda x: x if isinstance(x, str) else "")
def test_every_option_has_help_and_shows_its_default(name, parser) -> None:
    assert parser.description, f"{name}: no description"
    assert issubclass(parser.formatter_class, argparse.ArgumentDefaultsHelpFormatter), name
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        assert action.help and action.help != argparse.SUPPRESS, \
            f"{name} {'/'.join(action.option_strings) or action.dest}: no help"


@pytest.mark.parametrize("main", [cli.main, host_cli.main])
def test_version(main, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "rths-motorcycle" in out


def test_exchange_rate_keeps_the_old_name() -> None:
    parser = host_cli.build_parser()
    assert parser.parse_args(["--rate", "500"]).rate == 500.0
    assert parser.parse_args(["--exchange-rate", "500"]).rate == 500.0
