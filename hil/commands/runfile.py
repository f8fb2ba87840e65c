"""Run files: ``--config RUN.toml`` gives any option of `hil-host`, `hil simulate` or `hil study`
from a TOML file; options on the command line override the file.

Keys are the long option names without the dashes (``exchange-rate = 500``; ``exchange_rate``
works too); a flag takes ``true`` / ``false``, an option of several values a list. The values
go through the same parser as the command line, so a bad value in the file is refused with the
option's own message (exit 2). A ``[verdict]`` table sets the verdict's limits
(hil.offline.verdict.VerdictLimits). The resolved configuration (file + command line, every
option) is stored in the run's recording as the ``config`` attribute and printed back as a run
file by `hil config show RUN.h5`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hil.link.errors import ConfigError

#: options a run file cannot give
NOT_IN_FILES = frozenset({"help", "version", "config", "command"})
#: options that describe the invocation, not the run: accepted in a file, not stored
NOT_CONFIG = NOT_IN_FILES | {"json", "quiet", "verbose", "overwrite"}
VERDICT_TABLE = "verdict"


def add_config_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=None, metavar="RUN.toml",
                        help="run file: any option of this command as TOML (key = value, "
                             "e.g. brakes = \"pce\"); options given here override it")


def load_run_file(path: Path) -> dict[str, Any]:
    """The TOML table of a run file (ConfigError naming the file and the TOML problem)."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"no such run file: {path}", field="--config") from None
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise ConfigError(f"{path}: {err}", field="--config") from err


def file_tokens(parser: argparse.ArgumentParser, table: Mapping[str, Any],
                source: str) -> list[str]:
    """The command-line tokens a run file's table stands for (its [verdict] table apart); one
    ConfigError listing every unknown key."""
    actions = _long_options(parser)
    tokens: list[str] = []
    problems = []
    for key, value in table.items():
        if key == VERDICT_TABLE:
            continue
        action = actions.get(key.replace("_", "-"))
        if action is None or action.dest in NOT_IN_FILES:
            problems.append(f"{source}: unknown key {key!r}")
            continue
        tokens += _tokens(action, value, source, key, problems)
    if problems:
        allowed = sorted(k for k, a in actions.items() if a.dest not in NOT_IN_FILES)
        raise ConfigError("; ".join(problems) + f"; expected keys among {allowed}",
                          field="--config")
    return tokens


def parse_with_run_file(parser: argparse.ArgumentParser, argv: Sequence[str] | None,
                        *, sub: argparse.ArgumentParser | None = None,
                        insert_at: int = 0) -> argparse.Namespace:
    """``parser.parse_args(argv)`` with ``--config``: the file's tokens are put before the
    command line's (at ``insert_at``, after a sub-command's name), so the command line wins.

    Sets ``args.verdict`` (the [verdict] table or None) and ``args.run_config`` (the resolved
    configuration, :func:`resolved_config`).
    """
    argv = list(argv) if argv is not None else sys.argv[1:]
    args = parser.parse_args(argv)
    target = sub or parser
    verdict = None
    if getattr(args, "config", None) is not None:
        table = load_run_file(args.config)
        verdict = table.get(VERDICT_TABLE)
        if verdict is not None and not isinstance(verdict, Mapping):
            raise ConfigError(f"{args.config}: [verdict] must be a table", field="--config")
        tokens = file_tokens(target, table, str(args.config))
        args = parser.parse_args([*argv[:insert_at], *tokens, *argv[insert_at:]])
    args.verdict = dict(verdict) if verdict is not None else None
    args.run_config = resolved_config(target, args)
    return args


def resolved_config(parser: argparse.ArgumentParser, args: argparse.Namespace
                    ) -> dict[str, Any]:
    """Every option of the run as a run file would give it (unset options left out)."""
    config: dict[str, Any] = {}
    for option, action in _long_options(parser).items():
        if action.dest in NOT_CONFIG or action.dest in config or not hasattr(args, action.dest):
            continue
        value = getattr(args, action.dest)
        if value is None or (isinstance(value, float) and math.isnan(value)):
            continue
        config[option] = [_plain(v) for v in value] if isinstance(value, list) else _plain(value)
    if getattr(args, "verdict", None):
        config[VERDICT_TABLE] = dict(args.verdict)
    return config


def to_toml(config: Mapping[str, Any]) -> str:
    """A flat configuration (and its [verdict] table) as a run file."""
    lines = [f"{key} = {_toml_value(value)}" for key, value in config.items()
             if not isinstance(value, Mapping)]
    for key, value in config.items():
        if isinstance(value, Mapping):
            lines += ["", f"[{key}]", *(f"{k} = {_toml_value(v)}" for k, v in value.items()
                                        if v is not None)]
    return "\n".join(lines) + "\n"


def _long_options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """``{long option without dashes: action}``, the first long name of each action first."""
    found: dict[str, argparse.Action] = {}
    for action in parser._actions:
        for opt in action.option_strings:
            if opt.startswith("--"):
                found.setdefault(opt[2:], action)
    return found


def _tokens(action: argparse.Action, value: Any, source: str, key: str,
            problems: list[str]) -> list[str]:
    option = next(o for o in action.option_strings if o.startswith("--"))
    if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
        if not isinstance(value, bool):
            problems.append(f"{source}: {key}: expected true or false, got {value!r}")
            return []
        return [option] if value != isinstance(action, argparse._StoreFalseAction) else []
    if isinstance(action, argparse._CountAction):
        return [option] * int(value)
    if isinstance(value, Mapping):
        problems.append(f"{source}: {key}: expected a value, got a table")
        return []
    values = value if isinstance(value, list) else [value]
    if action.nargs in (None, "?") and isinstance(value, list):
        problems.append(f"{source}: {key}: expected one value, got a list")
        return []
    return [option, *(_text(v) for v in values)]


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


def _plain(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return json.dumps(str(value))  # a TOML basic string: JSON's escapes are TOML's
