"""What every command shares: option parsers that name the option and the allowed range, the run
options of `hil simulate` and `hil-host`, the JSON emitter and the output-path probe."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil.link.errors import ConfigError
from hil.offline.roms import BRAKE_CONFIGS, DEFAULT_ROMS_DIR
from models.scenario import MAX_SCENARIO_BYTES, MAX_SCENARIO_DURATION_S, SCENARIOS, Scenario

__all__ = ["BRAKE_CONFIGS", "DEFAULT_ROMS_DIR", "MAX_SEED", "add_overwrite_argument",
           "add_run_arguments", "add_scenario_arguments", "add_version_argument",
           "check_exchanges", "check_outputs", "check_writable", "emit", "explain",
           "float_in_range", "input_clashes", "int_at_least", "positive_float",
           "resolve_scenario", "rom_artifacts", "run_duration", "run_inputs",
           "scenario_and_duration", "seed_int"]

#: seeds are stored as int64 in HDF5/JSON attributes and fed to numpy's SeedSequence (>= 0)
MAX_SEED = 2**63 - 1


def positive_float(name: str, low: float = 0.0,
                   high: float = float("inf")) -> Callable[[str], float]:
    """An argparse type accepting ``low < value <= high``; the message names the option."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a number, got {text!r}") from None
        if not (low < value <= high):
            raise argparse.ArgumentTypeError(
                f"{name}: expected a value in ({low:g}, {high:g}], got {text}")
        return value
    return parse


def brake_config(text: str) -> str:
    """An argparse type for ``--brakes``: a name of BRAKE_CONFIGS or ``fmu:FRONT.fmu,REAR.fmu``."""
    if text in BRAKE_CONFIGS or text.startswith("fmu:"):
        return text
    raise argparse.ArgumentTypeError(f"expected one of {list(BRAKE_CONFIGS)} or "
                                     f"fmu:FRONT.fmu,REAR.fmu, got {text!r}")


def int_at_least(name: str, low: int) -> Callable[[str], int]:
    """An argparse type accepting integers ``>= low``; the message names the option."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{name}: expected an integer >= {low}, got {value}")
        return value
    return parse


def float_in_range(name: str, low: float, high: float) -> Callable[[str], float]:
    """An argparse type accepting ``low <= value <= high``; the message names the option."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a number, got {text!r}") from None
        if not (low <= value <= high):
            raise argparse.ArgumentTypeError(
                f"{name}: expected a value in [{low:g}, {high:g}], got {text}")
        return value
    return parse


def seed_int(name: str = "--seed") -> Callable[[str], int]:
    """An argparse type for seeds: integers in [0, 2**63 - 1]."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected an integer, got {text!r}") from None
        if not 0 <= value <= MAX_SEED:
            raise argparse.ArgumentTypeError(
                f"{name}: expected an integer in [0, 2**63 - 1], got {value}")
        return value
    return parse


def check_exchanges(duration: float, period: float, field_name: str = "--duration") -> None:
    """Refuse a run too short for a single exchange (it would record nothing, 'complete')."""
    if duration < period * (1.0 - 1e-9):
        raise ConfigError(f"expected at least one exchange period ({period:g} s), "
                          f"got {duration:g} s: the run would have no exchange",
                          field=field_name)


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments shared by `hil simulate` and `hil-host`: what to run."""
    parser.add_argument("--brakes", type=brake_config, default="fom",
                        help="brake substructures: fom (efficient full-order), fom-reference "
                             "(the 1 us all-RK4 FOM), pce, ffnn, mixed (FFNN front + PCE rear), "
                             "narx-pce, narx-ffnn, narx-mixed (dynamic ROMs), or "
                             "fmu:FRONT.fmu,REAR.fmu (brake FMUs, docs/fmi.md)")
    parser.add_argument("--prototype", default="nominal",
                        help='"nominal" (Table 2 means) or INDEX into the seeded 30-prototype LHS')
    parser.add_argument("--seed", type=seed_int(), default=0,
                        help="seed of the prototype LHS (and of hil-host's fault injection), in "
                             "[0, 2**63 - 1]")
    add_scenario_arguments(parser)
    parser.add_argument("--roms", type=Path, default=DEFAULT_ROMS_DIR,
                        help="directory of ROM artifacts (missing ones are built and cached)")
    parser.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """``--scenario NAME|FILE`` and ``--duration`` (default: the scenario's own duration)."""
    parser.add_argument("--scenario", default="paper",
                        help=f"driving inputs: one of {', '.join(SCENARIOS)} or a CSV file with "
                             "header t,thr,F_br (or F_br_front,F_br_rear) [s, -, N]")
    parser.add_argument("--duration",
                        type=positive_float("--duration", -math.inf, MAX_SCENARIO_DURATION_S),
                        default=None, help="simulated time [s], at most the scenario's "
                                           "duration (default: all of it; paper: 45 s)")


def resolve_scenario(spec: str) -> Scenario:
    """The scenario a ``--scenario`` names: a named one, else a CSV file (ConfigError, exit 2,
    naming the file's line and column when it is refused)."""
    from models.errors import ParameterError
    from models.scenario import named_scenario, parse_scenario_csv

    if spec in SCENARIOS:
        return named_scenario(spec)
    path = Path(spec)
    if not path.is_file():
        raise ConfigError(f"expected one of {list(SCENARIOS)} or a CSV file, got {spec!r}",
                          field="--scenario")
    size = path.stat().st_size
    if size > MAX_SCENARIO_BYTES:
        raise ConfigError(f"{path}: {size / 2**20:.1f} MiB; expected a scenario file of at "
                          f"most {MAX_SCENARIO_BYTES / 2**20:g} MiB (not read)",
                          field="--scenario")
    try:
        with path.open("rb") as raw:
            if raw.read(2) in (b"\xff\xfe", b"\xfe\xff"):
                raise ConfigError(f"{path}: UTF-16 text; expected UTF-8 (in a spreadsheet: "
                                  f"save as 'CSV UTF-8')", field="--scenario")
        # utf-8-sig: the byte-order mark a spreadsheet's "CSV UTF-8" writes is not the header
        with path.open(encoding="utf-8-sig", newline="") as lines:
            return parse_scenario_csv(lines, str(path))
    except ParameterError as err:
        raise ConfigError(str(err), field="--scenario") from err
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not UTF-8 text ({err.reason}: byte "
                          f"0x{err.object[err.start]:02x}); expected a UTF-8 CSV file",
                          field="--scenario") from err
    except OSError as err:
        raise ConfigError(f"{path}: cannot read ({err.strerror or err})",
                          field="--scenario") from err


def run_duration(duration: float | None, scenario: Scenario) -> float:
    """``--duration`` checked against the scenario (its whole duration when None)."""
    if duration is None:
        return scenario.duration
    if not 0.0 < duration <= scenario.duration + 1e-9:
        raise ConfigError(f"expected a value in (0, {scenario.duration:g}] (the "
                          f"{scenario.name} scenario's duration), got {duration:g}",
                          field="--duration")
    return duration


def scenario_and_duration(args: argparse.Namespace) -> tuple[Scenario, float]:
    """The ``--scenario`` and the checked ``--duration`` of a run."""
    scenario = resolve_scenario(args.scenario)
    return scenario, run_duration(args.duration, scenario)


def emit(obj: dict[str, Any]) -> None:
    """Print one JSON document on stdout (the `--json` summaries)."""
    sys.stdout.write(json.dumps(obj, indent=None, sort_keys=False) + "\n")
    sys.stdout.flush()


def check_writable(path: Path | None, field_name: str, *, overwrite: bool = False) -> None:
    """Fail before anything starts when an output cannot be created at `path` (creates
    nothing: a missing parent directory is made only when the run starts)."""
    check_outputs({field_name: path}, overwrite=overwrite)


def check_outputs(outputs: dict[str, Path | None], *, overwrite: bool = False,
                  inputs: dict[str, Path | None] | None = None) -> None:
    """One ConfigError naming the option of the first unusable output path.

    Refused: an output that is one of the ``inputs`` (``{option: path read}``) under any
    name (a symlink, a hard link, ``..``), so no output ever replaces what a command reads;
    a file name longer than the file system allows; the same file twice, an existing
    directory, an existing file without ``--overwrite``, an unwritable parent
    (:func:`hil.host.recording.outputs.output_path_problems`).
    """
    from hil.host.recording.outputs import output_path_problems

    problems = [*_long_names(outputs)]
    problems += input_clashes({o: p for o, p in outputs.items()
                               if o not in dict(problems)}, inputs or {})
    problems += output_path_problems({o: p for o, p in outputs.items()
                                      if o not in dict(problems)}, overwrite=overwrite)
    if problems:
        (option, first), rest = problems[0], problems[1:]
        raise ConfigError("; ".join([first, *(f"{o}: {m}" for o, m in rest)]), field=option)


def input_clashes(outputs: dict[str, Path | None], inputs: dict[str, Path | None]
                  ) -> list[tuple[str, str]]:
    """``[(output option, message)]`` for every output path that is an input file: the same
    file (:func:`os.path.samefile`, catching hard links) or the same resolved path (symlinks,
    also dangling ones and files still to be made)."""
    problems = []
    for option, out in outputs.items():
        if out is None:
            continue
        for source, path in inputs.items():
            if path is not None and _same_file(Path(out), Path(path)):
                problems.append((option, f"{out} is {path}, the {source} input; an output "
                                         f"never replaces an input: give it its own path"))
                break
    return problems


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists() and os.path.samefile(a, b):
            return True
    except OSError:
        pass
    return os.path.realpath(a) == os.path.realpath(b)


def _long_names(outputs: dict[str, Path | None]) -> list[tuple[str, str]]:
    """Outputs whose file or directory name is longer than the file system allows."""
    problems = []
    for option, out in outputs.items():
        if out is None:
            continue
        limit = _name_max(Path(out))
        long = [part for part in Path(out).parts if len(os.fsencode(part)) > limit]
        if long:
            problems.append((option, f"file name of {len(os.fsencode(long[0]))} bytes "
                                     f"({long[0][:24]}...); the file system allows at most "
                                     f"{limit}"))
    return problems


def _name_max(path: Path) -> int:
    """The longest file name the nearest existing parent of ``path`` accepts [bytes]."""
    parent = path.absolute().parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    try:
        return os.pathconf(parent, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def run_inputs(args: argparse.Namespace) -> dict[str, Path | None]:
    """Every file a run reads, by option: the ``--scenario`` CSV, the ROM artifacts of
    ``--brakes`` in ``--roms`` (also those still to be built there) and an ``--auth`` key;
    the ``inputs`` of :func:`check_outputs` for `hil simulate`, `hil study` and `hil-host`."""
    inputs: dict[str, Path | None] = {}
    if getattr(args, "scenario", None) not in (None, *SCENARIOS):
        inputs["--scenario"] = Path(args.scenario)
    roms = getattr(args, "roms", None)
    configs = getattr(args, "configs", None)
    brakes = [c.strip() for c in configs.split(",")] if isinstance(configs, str) else \
        [getattr(args, "brakes", "")]
    if roms is not None:
        for config in brakes:
            for brake, path in rom_artifacts(config, Path(roms)).items():
                inputs[f"--roms {brake} artifact"] = path
    if getattr(args, "auth", None) is not None:
        inputs["--auth"] = Path(args.auth)
    return inputs


def rom_artifacts(brakes: str, roms_dir: Path) -> dict[str, Path]:
    """``{brake: artifact path}`` a brake configuration uses (empty for the FOM)."""
    from hil.offline.roms import CONFIG_METHODS, artifact_path

    return {brake: artifact_path(roms_dir, brake, method)
            for brake, method in CONFIG_METHODS.get(brakes, {}).items()}


def add_version_argument(parser: argparse.ArgumentParser) -> None:
    from hil.host.recording.metadata import DISTRIBUTION, git_revision, software_version

    revision = git_revision()  # short: argparse wraps the version line at the terminal width
    short = f"{revision[:12]}-dirty" if revision.endswith("-dirty") else revision[:12]
    parser.add_argument("--version", action="version",
                        version=f"%(prog)s ({DISTRIBUTION}) {software_version()}"
                                + (f", git {short}" if revision else ""),
                        help="print the version (and git revision) and exit")


def explain(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Every (sub-)command shows its defaults in --help and has a description (its one-line
    help when it has none of its own)."""
    parser.formatter_class = argparse.ArgumentDefaultsHelpFormatter
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help for choice in action._choices_actions}
            for name, sub in action.choices.items():
                sub.description = sub.description or helps.get(name)
                explain(sub)
    return parser


def add_overwrite_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--overwrite", action="store_true",
                        help="replace existing output files (without it an existing file is "
                             "refused and kept)")
