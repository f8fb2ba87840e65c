"""`hil rom export`: a ROM artifact as an FMI 2.0 co-simulation FMU with generated C sources.

The generated source (``sources/<id>.c``) holds the artifact's packed array (every coefficient,
weight, filter pole and the dead zone, floor and clamp box, printed with 17 significant digits
so that they round-trip exactly), the evaluator of its kind (:mod:`hil.offline.rom_c`, C ports
of the project's compiled evaluators, operation for operation) and the FMI 2.0 functions. It is
compiled here with the system C compiler against the FMI headers FMPy ships, which are copied
into ``sources/`` so that the FMU rebuilds anywhere with one command, run in the unpacked FMU::

    gcc -shared -fPIC -O2 -ffp-contract=off -o binaries/linux64/<id>.so sources/<id>.c -lm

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
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from hil.link.errors import ConfigError
from models._typing import FloatArray

#: ROM kinds of the generated C (the packed arrays' own kind codes)
KINDS = {1: "pce", 2: "ffnn", 3: "narx-pce", 4: "narx-ffnn", 5: "narx-pce", 6: "narx-ffnn"}
_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
CFLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-ffp-contract=off")
PLATFORM = "linux64"


class CompilerMissingError(ConfigError):
    """No C compiler on this machine (``$CC`` or ``gcc``): the FMU cannot be compiled here."""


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
        """Length of the evaluator state (1 for static ROMs)."""
        p, k = self.packed, self.kind
        if k in (3, 4):
            m = int(p[7])
            return m + 1 + (m + 1) * 7
        if k in (5, 6):
            d, m = int(p[2]), int(p[3])
            return d * m + d * (m + 1) * 7
        return 1


def rom_spec(path: Path) -> RomSpec:
    """Read a brake ROM or a black-box ROM artifact into a :class:`RomSpec`.

    Raises
    ------
    ConfigError
        (field ``ARTIFACT``) unreadable artifact or one without an evaluator array.
    """
    from hil.substructures.artifact import is_blackbox_rom, load_blackbox_rom  # noqa: PLC0415
    from models.errors import ArtifactError  # noqa: PLC0415
    from models.rom.store import load_rom  # noqa: PLC0415

    try:
        if is_blackbox_rom(path):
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
        art = load_rom(path)
    except ArtifactError as err:
        raise ConfigError(str(err), field="ARTIFACT") from err
    meta = art.metadata
    step = float(art.estimator.step) if art.method.startswith("narx") else 0.0
    return RomSpec(np.asarray(art.packed), tuple(meta.get("input_names", ("force", "omega"))),
                   str(meta.get("output_name", "torque")), step,
                   f"{art.brake} brake {art.method} ROM",
                   f"{art.brake} brake {art.method} ROM (rths-motorcycle)")


def identifier_of(target: Path) -> str:
    """A C identifier from the FMU's file name (``front-pce.fmu`` -> ``front_pce``)."""
    ident = re.sub(r"\W", "_", target.stem)
    return ident if re.match(r"[A-Za-z_]", ident) else f"rom_{ident}"


def generate_c(spec: RomSpec, guid: str) -> str:
    """The whole C source of the FMU (data, evaluator, FMI functions)."""
    rc = resources.files("hil.offline.rom_c")
    kernels = rc.joinpath("kernels.c").read_text(encoding="utf-8")
    wrapper = rc.joinpath("fmi2_wrapper.c").read_text(encoding="utf-8")
    values = ",\n    ".join(", ".join(repr(float(v)) for v in spec.packed[i:i + 4])
                            for i in range(0, spec.packed.size, 4))
    values = values.replace("nan", "NAN").replace("inf", "INFINITY")
    head = (f"/* {spec.description}: generated by rths-motorcycle `hil rom export`.\n"
            f" * Inputs {', '.join(spec.input_names)}; output {spec.output_name}. */\n"
            "#include <math.h>\n#include <stdlib.h>\n#include <string.h>\n"
            '#include "fmi2Functions.h"\n\n'
            f"#define ROM_KIND {spec.kind}\n#define N_INPUTS {len(spec.input_names)}\n"
            f"#define N_STATE {spec.state_size}\n#define ROM_STEP {spec.step_s!r}\n"
            f'#define ROM_GUID "{guid}"\n\n'
            f"static const double PACKED[{spec.packed.size}] = {{\n    {values}\n}};\n\n")
    return head + kernels + "\n" + wrapper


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
                'variability="discrete" initial="calculated" description="1: an input was '
                'clamped to the design box, -1: non-finite input, 0: inside"><Integer/>'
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


def export_rom_fmu(artifact: Path, to: Path) -> dict[str, Any]:
    """Write the FMU of ``artifact`` to ``to``; returns the `--json` summary.

    Raises
    ------
    ConfigError
        Bad artifact (``ARTIFACT``), a target not ending in ``.fmu`` (``--to``), no C compiler
        or a failed compilation (``CC``).
    """
    import fmpy  # noqa: PLC0415  (the FMI headers ship with it)

    spec = rom_spec(Path(artifact))
    target = Path(to)
    if target.suffix != ".fmu":
        raise ConfigError(f"expected a file name ending in .fmu, got {str(target)!r}",
                          field="--to")
    ident = identifier_of(target)
    digest = np.ascontiguousarray(spec.packed).tobytes().hex()
    guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"rths-rom:{ident}:{digest}")) + "}"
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
    return {"path": str(target), "artifact": str(artifact), "kind": KINDS[spec.kind],
            "model_identifier": ident, "guid": guid, "inputs": list(spec.input_names),
            "outputs": [spec.output_name, "clamped"], "step_s": spec.step_s,
            "rebuild": " ".join(["gcc", *CFLAGS, "-o", f"binaries/{PLATFORM}/{ident}.so",
                                 f"sources/{ident}.c", "-lm"])}
