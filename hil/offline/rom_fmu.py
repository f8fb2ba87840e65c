"""`hil rom export`: a ROM artifact as an FMI 2.0 co-simulation FMU with generated C sources.

The generated source (``sources/<id>.c``) holds the artifact's packed array (every coefficient,
weight, filter pole and the dead zone, floor and clamp box, printed with 17 significant digits
so that they round-trip exactly), the evaluator of its kind (:mod:`hil.offline.rom_c`, C ports
of the project's compiled evaluators, operation for operation) and the FMI 2.0 functions. The
layout constants the C reads the array with (kind codes, header sizes, positions of the output
limits, flag bits, scratch stride) are emitted as ``#define`` lines from the Python modules that
pack the arrays (:func:`layout_defines`), and the layout versions the C port implements are
checked against theirs (:func:`check_port`), so that the two cannot drift apart. It is compiled
here with the system C compiler against the FMI headers FMPy ships, which are copied
into ``sources/`` so that the FMU rebuilds anywhere with one command, run in the unpacked FMU::

    gcc -shared -fPIC -O2 -std=c99 -ffp-contract=off -o binaries/linux64/<id>.so sources/<id>.c -lm

(``-ffp-contract=off``: no fused multiply-add, so that the C arithmetic is the evaluator's;
``sources/buildDescription.xml`` describes the same build for FMI tools, e.g. ``fmpy compile``).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from hil.link.errors import ConfigError
from models._typing import FloatArray

_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
CFLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-ffp-contract=off")
PLATFORM = "linux64"


class CompilerMissingError(ConfigError):
    """No C compiler on this machine (``$CC`` or ``gcc``): the FMU cannot be compiled here."""


class PortMismatchError(RuntimeError):
    """The C port (``rom_c/kernels.c``) implements other packed layout versions than the Python
    evaluators pack: it would read the arrays wrongly, so nothing is generated."""


def layout_defines() -> dict[str, int]:
    """The C constants of the packed layouts, read from the Python modules that own them.

    The generated source gets them as ``#define`` lines, so the header sizes and field positions
    the C reads with are the ones the arrays were packed with (a hand-copied header size goes
    stale without a sound when a layout grows: the C then reads coefficients from the wrong
    slots). The output limits are the last three fields of the static and brake NARX headers
    (their layout docstrings).
    """
    from models.rom import blackbox_narx as bb  # noqa: PLC0415  (models.rom.* is slow to import)
    from models.rom import evaluator as ev  # noqa: PLC0415
    from models.rom import narx_common as nc  # noqa: PLC0415
    from models.rom import narx_evaluator as nx  # noqa: PLC0415

    return {
        "KIND_PCE": ev.KIND_PCE, "KIND_FFNN": ev.KIND_FFNN,
        "KIND_NARX_PCE": nx.KIND_NARX_PCE, "KIND_NARX_FFNN": nx.KIND_NARX_FFNN,
        "KIND_BB_NARX_PCE": bb.KIND_BB_NARX_PCE, "KIND_BB_NARX_FFNN": bb.KIND_BB_NARX_FFNN,
        "PACKED_VERSION": ev.PACKED_VERSION, "NARX_VERSION": nx.NARX_VERSION,
        "BB_NARX_VERSION": bb.BB_NARX_VERSION,
        "HEADER": ev.HEADER, "LIMITS_AT": ev.HEADER - 3,
        "NARX_HEADER": nx.NARX_HEADER, "NARX_LIMITS_AT": nx.NARX_HEADER - 3,
        "BB_HEADER": bb.BB_HEADER, "TABLE": nc.TABLE,
        "CLAMPED_INPUT": ev.CLAMPED_INPUT, "CLAMPED_OUTPUT": ev.CLAMPED_OUTPUT,
    }


def _kernels_source() -> str:
    """kernels.c as shipped in the package (read, not copied, so the generator and the check
    of its versions see the same text)."""
    return resources.files("hil.offline.rom_c").joinpath("kernels.c").read_text(encoding="utf-8")


def ported_versions() -> dict[str, int]:
    """The layout versions ``kernels.c`` states it implements (its ``PORTED_*`` lines), keyed
    like :func:`layout_defines` (``PACKED_VERSION``, ``NARX_VERSION``, ``BB_NARX_VERSION``)."""
    found = re.findall(r"^#define PORTED_(\w+_VERSION) (\d+)$", _kernels_source(), re.MULTILINE)
    return {name: int(value) for name, value in found}


def check_port() -> None:
    """Raise :class:`PortMismatchError` unless the C port implements the layout versions the
    Python evaluators pack (a version is bumped whenever a field changes meaning or place)."""
    want = {k: v for k, v in layout_defines().items() if k.endswith("_VERSION")}
    have = ported_versions()
    if have != want:
        raise PortMismatchError(f"hil/offline/rom_c/kernels.c implements the packed layout "
                                f"versions {have}, the Python evaluators pack {want}: port "
                                "the C kernels to the current layouts first")


def kind_names() -> dict[int, str]:
    """Packed kind code -> ROM method of every kind the export takes."""
    from models.rom.blackbox_narx import BB_NARX_KIND_NAMES  # noqa: PLC0415
    from models.rom.evaluator import KIND_NAMES  # noqa: PLC0415
    from models.rom.narx_evaluator import NARX_KIND_NAMES  # noqa: PLC0415

    return {**KIND_NAMES, **NARX_KIND_NAMES, **BB_NARX_KIND_NAMES}


@dataclass(frozen=True)
class RomSpec:
    """What the generator needs of an artifact: its packed array and its interface.

    Attributes
    ----------
    packed : ndarray
    input_names : tuple of str
    output_name : str
    step_s : float
        Sample time of a dynamic ROM [s] (0 for a static one).
    model_name, description : str
    """

    packed: FloatArray
    input_names: tuple[str, ...]
    output_name: str
    step_s: float
    model_name: str
    description: str

    @property
    def kind(self) -> int:
        """The packed array's kind code."""
        return int(self.packed[0])

    @property
    def state_size(self) -> int:
        """Length of the evaluator state (1 for static ROMs), as the Python step allocates it."""
        from models.rom.blackbox_narx import (  # noqa: PLC0415
            BB_NARX_KIND_NAMES,
            blackbox_narx_state,
        )
        from models.rom.narx_evaluator import NARX_KIND_NAMES, narx_state  # noqa: PLC0415

        if self.kind in NARX_KIND_NAMES:
            return int(narx_state(self.packed).size)
        if self.kind in BB_NARX_KIND_NAMES:
            return int(blackbox_narx_state(self.packed).size)
        return 1


def checked_packed(packed: FloatArray) -> FloatArray:
    """``packed`` validated by the Python checker of its kind (layout version, sizes, lengths),
    so that the C never reads an array the Python evaluators would refuse.

    Raises
    ------
    ValueError
        From the checker, or for a kind the export does not take.
    """
    from models.rom.blackbox_narx import (  # noqa: PLC0415
        BB_NARX_KIND_NAMES,
        check_blackbox_narx_packed,
    )
    from models.rom.evaluator import KIND_NAMES, check_packed  # noqa: PLC0415
    from models.rom.narx_evaluator import NARX_KIND_NAMES, check_narx_packed  # noqa: PLC0415

    kind = int(packed[0]) if packed.ndim == 1 and packed.size and np.isfinite(packed[0]) else 0
    if kind in KIND_NAMES:
        return check_packed(packed)
    if kind in NARX_KIND_NAMES:
        return check_narx_packed(packed)
    if kind in BB_NARX_KIND_NAMES:
        return check_blackbox_narx_packed(packed)
    raise ValueError(f"packed ROM: expected a kind in {sorted(kind_names())}, got "
                     f"{packed[:1].tolist()}")


def _blackbox_spec(path: Path) -> RomSpec:
    """Black-box artifact: its own input and output names (the model's), its step for NARX."""
    from hil.substructures.artifact import load_blackbox_rom  # noqa: PLC0415

    bb = load_blackbox_rom(path)
    if bb.packed is None:
        raise ConfigError(f"{path}: a static ROM of {len(bb.input_names)} inputs has no "
                          "evaluator array; the export takes 2-input static ROMs and "
                          "every dynamic ROM", field="ARTIFACT")
    step = float(bb.estimator.step) if bb.method.startswith("narx") else 0.0
    source = bb.metadata["source"].get("file") or bb.metadata["source"].get("callable")
    return RomSpec(np.asarray(bb.packed), bb.input_names, bb.output_name, step,
                   f"{bb.output_name} {bb.method} ROM of {source}",
                   f"black-box {bb.method} ROM of {source}")


def _brake_spec(path: Path) -> RomSpec:
    """Brake artifact: the brake's variable names from its metadata, its step for NARX."""
    from models.rom.store import load_rom  # noqa: PLC0415

    art = load_rom(path)
    meta = art.metadata
    step = float(art.estimator.step) if art.method.startswith("narx") else 0.0
    return RomSpec(np.asarray(art.packed), tuple(meta.get("input_names", ("force", "omega"))),
                   str(meta.get("output_name", "torque")), step,
                   f"{art.brake} brake {art.method} ROM",
                   f"{art.brake} brake {art.method} ROM (rths-motorcycle)")


def rom_spec(path: Path) -> RomSpec:
    """Read a brake ROM or a black-box ROM artifact into a :class:`RomSpec`, its packed array
    validated by the Python checker of its kind (:func:`checked_packed`).

    Raises
    ------
    ConfigError
        (field ``ARTIFACT``) unreadable artifact, one without an evaluator array, or an array
        the Python evaluators refuse (e.g. an older layout version).
    """
    from hil.substructures.artifact import is_blackbox_rom  # noqa: PLC0415
    from models.errors import ArtifactError  # noqa: PLC0415

    try:
        spec = _blackbox_spec(path) if is_blackbox_rom(path) else _brake_spec(path)
    except ArtifactError as err:
        raise ConfigError(str(err), field="ARTIFACT") from err
    try:
        return replace(spec, packed=checked_packed(spec.packed))
    except ValueError as err:
        raise ConfigError(f"{path}: {err}", field="ARTIFACT") from err


def identifier_of(target: Path) -> str:
    """A C identifier from the FMU's file name (``front-pce.fmu`` -> ``front_pce``)."""
    ident = re.sub(r"\W", "_", target.stem)
    return ident if re.match(r"[A-Za-z_]", ident) else f"rom_{ident}"


def generate_c(spec: RomSpec, guid: str) -> str:
    """The whole C source of the FMU (data, layout constants, evaluator, FMI functions).

    Raises
    ------
    PortMismatchError
        The C port implements other layout versions than the Python evaluators pack.
    """
    check_port()
    rc = resources.files("hil.offline.rom_c")
    wrapper = rc.joinpath("fmi2_wrapper.c").read_text(encoding="utf-8")
    values = ",\n    ".join(", ".join(repr(float(v)) for v in spec.packed[i:i + 4])
                            for i in range(0, spec.packed.size, 4))
    values = values.replace("nan", "NAN").replace("inf", "INFINITY")
    layout = "".join(f"#define {name} {value}\n" for name, value in layout_defines().items())
    head = (f"/* {spec.description}: generated by rths-motorcycle `hil rom export`.\n"
            f" * Inputs {', '.join(spec.input_names)}; output {spec.output_name}. */\n"
            "#include <math.h>\n#include <stdlib.h>\n#include <string.h>\n"
            '#include "fmi2Functions.h"\n\n'
            "/* packed layouts (models.rom evaluators) */\n" + layout + "\n"
            f"#define ROM_KIND {spec.kind}\n#define ROM_LAYOUT_VERSION {int(spec.packed[1])}\n"
            f"#define N_INPUTS {len(spec.input_names)}\n"
            f"#define N_STATE {spec.state_size}\n#define ROM_STEP {spec.step_s!r}\n"
            f'#define ROM_GUID "{guid}"\n\n'
            f"static const double PACKED[{spec.packed.size}] = {{\n    {values}\n}};\n\n")
    return head + _kernels_source() + "\n" + wrapper


def model_description(spec: RomSpec, ident: str, guid: str) -> str:
    """modelDescription.xml (FMI 2.0, co-simulation, sources listed)."""
    d = len(spec.input_names)
    rows = [f'    <ScalarVariable name={quoteattr(n)} valueReference="{i}" causality="input" '
            f'variability="continuous" description="ROM input {i}"><Real start="0"/>'
            "</ScalarVariable>" for i, n in enumerate(spec.input_names)]
    rows.append(f'    <ScalarVariable name={quoteattr(spec.output_name)} valueReference="{d}" '
                'causality="output" variability="continuous" initial="calculated" '
                'description="ROM output"><Real/></ScalarVariable>')
    rows.append('    <ScalarVariable name="clamped" valueReference="0" causality="output" '
                'variability="discrete" initial="calculated" description="flag bits 1: an input '
                'clamped to the design box, 2: the output clamped to its limits (or-ed over the '
                'ROM steps of a doStep); -1: non-finite input; 0: neither"><Integer/>'
                "</ScalarVariable>")
    deps = " ".join(str(i + 1) for i in range(d)) if spec.step_s == 0.0 else ""
    unknowns = "\n".join(f'      <Unknown index="{d + j}" dependencies="{deps}"/>'
                         for j in (1, 2))
    step = spec.step_s or 1e-4
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(spec.model_name)} '
        f'guid="{guid}" description={quoteattr(spec.description)} '
        'generationTool="rths-motorcycle hil rom export" variableNamingConvention="flat" '
        'numberOfEventIndicators="0">\n'
        f'  <CoSimulation modelIdentifier="{ident}" canHandleVariableCommunicationStepSize='
        f'"true" canBeInstantiatedOnlyOncePerProcess="false">\n'
        f'    <SourceFiles>\n      <File name="{ident}.c"/>\n    </SourceFiles>\n'
        "  </CoSimulation>\n"
        f'  <DefaultExperiment startTime="0" stepSize="{step!r}"/>\n'
        "  <ModelVariables>\n" + "\n".join(rows) + "\n  </ModelVariables>\n"
        "  <ModelStructure>\n    <Outputs>\n" + unknowns + "\n    </Outputs>\n"
        "    <InitialUnknowns>\n" + unknowns + "\n    </InitialUnknowns>\n"
        "  </ModelStructure>\n</fmiModelDescription>\n")


def build_description(ident: str) -> str:
    """sources/buildDescription.xml (FMI 2.0.4 / 3.0): one C99 file, the headers beside it."""
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            '<fmiBuildDescription fmiVersion="2.0">\n'
            f'  <BuildConfiguration modelIdentifier="{ident}">\n'
            '    <SourceFileSet language="C99">\n'
            f'      <SourceFile name="{ident}.c"/>\n'
            "    </SourceFileSet>\n"
            '    <Library name="m"/>\n'
            "  </BuildConfiguration>\n</fmiBuildDescription>\n")


def c_compiler() -> str:
    """``$CC`` or ``gcc`` on PATH; :class:`CompilerMissingError` when there is none."""
    cc = os.environ.get("CC") or "gcc"
    found = shutil.which(cc)
    if found is None:
        raise CompilerMissingError(f"no C compiler found ({cc!r} is not on PATH); set CC or "
                                   "install gcc", field="CC")
    return found


def compile_sources(source_dir: Path, ident: str, out: Path) -> None:
    """Compile ``source_dir/<ident>.c`` into the shared library ``out`` (the documented
    command); ConfigError with the compiler's message on failure."""
    cc = c_compiler()
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [cc, *CFLAGS, "-o", str(out), str(source_dir / f"{ident}.c"), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise ConfigError(f"compiling {ident}.c failed ({' '.join(cmd)}):\n{done.stderr}",
                          field="CC")


def _guid(spec: RomSpec, ident: str) -> str:
    """A GUID derived from the identifier and the packed array, so that re-exporting the same
    ROM gives the same FMU and any other array another GUID."""
    digest = np.ascontiguousarray(spec.packed).tobytes().hex()
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"rths-rom:{ident}:{digest}")) + "}"


def write_fmu(spec: RomSpec, target: Path) -> tuple[str, str]:
    """Generate, compile and zip the FMU of ``spec`` into ``target`` (atomically: nothing is
    left at ``target`` on failure); returns ``(model identifier, GUID)``.

    Raises
    ------
    ConfigError
        A target not ending in ``.fmu`` (``--to``), no C compiler or a failed compilation
        (``CC``).
    """
    import fmpy  # noqa: PLC0415  (the FMI headers ship with it)

    if target.suffix != ".fmu":
        raise ConfigError(f"expected a file name ending in .fmu, got {str(target)!r}",
                          field="--to")
    ident = identifier_of(target)
    guid = _guid(spec, ident)
    headers = Path(fmpy.__file__).parent / "c-code"
    with tempfile.TemporaryDirectory(prefix="hil-rom-fmu-") as tmp:
        root = Path(tmp)
        src = root / "sources"
        src.mkdir()
        (src / f"{ident}.c").write_text(generate_c(spec, guid), encoding="utf-8")
        (src / "buildDescription.xml").write_text(build_description(ident), encoding="utf-8")
        for name in _HEADERS:
            shutil.copy2(headers / name, src / name)
        (root / "modelDescription.xml").write_text(model_description(spec, ident, guid),
                                                   encoding="utf-8")
        compile_sources(src, ident, root / "binaries" / PLATFORM / f"{ident}.so")
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp_fmu = target.with_name(target.name + ".tmp")
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as zf:
            for f in sorted(root.rglob("*")):
                if f.is_file():
                    zf.write(f, f.relative_to(root).as_posix())
        os.replace(tmp_fmu, target)
    return ident, guid


def export_rom_fmu(artifact: Path, to: Path) -> dict[str, Any]:
    """Write the FMU of ``artifact`` to ``to``; returns the `--json` summary.

    Raises
    ------
    ConfigError
        Bad artifact (``ARTIFACT``), a target not ending in ``.fmu`` (``--to``), no C compiler
        or a failed compilation (``CC``).
    """
    spec = rom_spec(Path(artifact))
    target = Path(to)
    ident, guid = write_fmu(spec, target)
    return {"path": str(target), "artifact": str(artifact), "kind": kind_names()[spec.kind],
            "model_identifier": ident, "guid": guid, "inputs": list(spec.input_names),
            "outputs": [spec.output_name, "clamped"], "step_s": spec.step_s,
            "rebuild": " ".join(["gcc", *CFLAGS, "-o", f"binaries/{PLATFORM}/{ident}.so",
                                 f"sources/{ident}.c", "-lm"])}
