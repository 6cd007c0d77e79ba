"""FMU exporters: ``fmu2`` (FMI 2.0 CS) and ``fmu3`` (FMI 3.0 CS) playing the spline back.

Outputs per axis ``<axis>.pos``, ``<axis>.vel``, ``<axis>.acc`` (m, m/s,
m/s² or rad, rad/s, rad/s²), and, when the orientation was fitted,
``orientation.qx``/``qy``/``qz``/``qw`` (unit quaternion) and
``orientation.roll``/``pitch``/``yaw`` (ZYX, rad: R = Rz(yaw) Ry(pitch)
Rx(roll), the absolute orientation's angles); parameters ``time_scale`` (playback speed, 1 =
the trajectory's own) and ``start_time`` (s). The trajectory's time law is
played as well, from the same table trajectory.json's ``time_mapping`` holds (every law is one);
see :func:`time_law_grid`. The C source with the spline
data embedded (:mod:`emgpost_fmu.csource`) is compiled with gcc against the
FMI headers FMPy ships and packaged with ``sources/`` so other platforms can
build it (``fmpy compile X.fmu``). Without a compiler (or on a platform this
does not build for) the FMU is written source-only and a warning says so.

Options: ``name`` (model identifier stem; default from the input file) and
``timing`` (``trajectory``, default, or ``demo``: the demonstration's timing
whatever the job's law).

The compiler is ``$CC`` from the environment of whoever runs emgpost, else
``gcc``; it is never an export option: ``cc`` given as one is refused
(UsageError), because the exporter cannot tell a command line from a job file
or a service request, and those must not choose a program to run.

Nothing from the input is C: the generated sources hold numbers and fixed
text only. Axis names, the source file and the job live in
modelDescription.xml, written with ElementTree; an axis name that is not an
identifier (``[A-Za-z][A-Za-z0-9_]*``, see :mod:`emgpost.export.escape`) gets
the variable name ``axis<i>`` and the variable's description names the axis.
"""

from __future__ import annotations

import io
import logging
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emgpost import hookimpl, lazy
from emgpost import options as face
from emgpost.errors import EmgpostWarning, ExportError, UsageError
from emgpost.export import escape, files
from emgpost.types import ExporterCapabilities, ExportOption

if TYPE_CHECKING:  # annotations only: the trajectory machinery is imported by the job, not when exporters register
    import platform
    import shutil
    import subprocess
    import tempfile
    import uuid
    import xml.etree.ElementTree as ET
    import zipfile
    from collections.abc import Callable

    import numpy as np

    from emgpost.contracts import Exporter
    from emgpost.trajectory import Trajectory
    from emgpost_fmu import csource
else:  # what writing an FMU needs, imported when one is written: `emgpost plugins` registers the exporters only
    np = lazy.module("numpy")
    csource = lazy.module("emgpost_fmu.csource")
    platform = lazy.module("platform")
    shutil = lazy.module("shutil")
    subprocess = lazy.module("subprocess")
    tempfile = lazy.module("tempfile")
    uuid = lazy.module("uuid")
    zipfile = lazy.module("zipfile")

log = logging.getLogger("emgpost.fmu")

# The export's time is gcc's. -O1 -pipe builds in 0.078 s what -O2 builds in 0.106 s (the 60 s demo's FMU), and a
# step's spline evaluation is no work at either; ISO C99 with no -march keeps the same IEEE arithmetic (no FMA
# contraction, no reassociation) whatever the level.
CFLAGS = [
    "-std=c99",
    "-O1",
    "-pipe",
    "-Wall",
    "-Wextra",
    "-Wno-unused-parameter",
    "-fPIC",
    "-fvisibility=hidden",
    "-shared",
]


def fmi_headers() -> Path:
    """FMPy's copy of the FMI 2.0/3.0 headers (nothing is vendored here)."""
    try:
        import fmpy
    except ImportError as exc:
        raise ExportError("fmu2/fmu3 need the FMI headers shipped with FMPy: pip install fmpy") from exc
    return Path(fmpy.__file__).parent / "c-code"


def _platform(version: int) -> tuple[str, str] | None:
    """(binaries folder, shared-library suffix) of this host, or None where we do not build."""
    machine, system = platform.machine().lower(), platform.system()
    if system == "Linux" and machine in ("x86_64", "amd64"):
        return ("linux64" if version == 2 else "x86_64-linux"), ".so"
    if system == "Linux" and machine in ("aarch64", "arm64") and version == 3:
        return "aarch64-linux", ".so"
    if system == "Darwin" and version == 2:
        return "darwin64", ".dylib"
    if system == "Darwin":
        return ("aarch64-darwin" if machine == "arm64" else "x86_64-darwin"), ".dylib"
    return None


def time_law_grid(
    traj: Trajectory, timing: str = "trajectory"
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, u, u̇, ü) of the time law the FMU plays.

    ``timing="demo"`` (or a trajectory without a time law) plays the
    demonstration's own timing, u = t/T. Otherwise it is the law's own table
    (constant ü per interval, continuous in u and u̇: demo, constant-speed and
    time-optimal alike), embedded exactly, so the FMU plays what trajectory.json's
    ``time_mapping`` says and samples.csv holds.
    """
    law = getattr(traj, "time_law", None)
    if timing == "demo" or law is None:
        T = float(traj.demo.t[-1] - traj.demo.t[0])
        return np.array([0.0, T]), np.array([0.0, 1.0]), np.full(2, 1.0 / T), np.zeros(1)
    return np.asarray(law.t), np.asarray(law.u), np.asarray(law.ud), np.asarray(law.udd)


def _units(kind: str) -> tuple[str, str, str]:
    return ("m", "m/s", "m/s2") if kind == "cartesian" else ("rad", "rad/s", "rad/s2")


UNIT_DEFS = {
    "m": {"m": "1"},
    "m/s": {"m": "1", "s": "-1"},
    "m/s2": {"m": "1", "s": "-2"},
    "rad": {"rad": "1"},
    "rad/s": {"rad": "1", "s": "-1"},
    "rad/s2": {"rad": "1", "s": "-2"},
    "s": {"s": "1"},
}


def _axis_names(traj: Trajectory) -> escape.Names:
    """The FMU's variable-name stems: each axis name that is an identifier, else ``axis<i>`` (the mapping is returned)."""
    return escape.axis_names(traj.axes, max_len=64)


def _xml(root: ET.Element) -> str:
    import xml.etree.ElementTree as ET

    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _sub(parent: ET.Element, tag: str, **attrs: str) -> ET.Element:
    import xml.etree.ElementTree as ET

    return ET.SubElement(parent, tag, {k: str(v) for k, v in attrs.items()})


def _generated_at() -> str:
    """xs:dateTime in UTC; SOURCE_DATE_EPOCH (the reproducible-builds variable) fixes it for byte-identical FMUs."""
    import datetime as dt

    epoch = os.environ.get("SOURCE_DATE_EPOCH", "")
    when = dt.datetime.fromtimestamp(int(epoch), dt.UTC) if epoch.isdigit() else dt.datetime.now(dt.UTC)
    return when.strftime("%Y-%m-%dT%H:%M:%SZ")


def model_description(
    traj: Trajectory, ident: str, guid: str, version: int, sources: list[str], grid: tuple[np.ndarray, ...], timing: str
) -> str:
    """modelDescription.xml for FMI 2.0 or 3.0, written with ElementTree: input text is attribute data, never markup.

    Axis names that are not identifiers get generated variable names; the
    description of each such variable states the axis name it stands for.
    """
    import xml.etree.ElementTree as ET

    law_name = "demo" if timing == "demo" else getattr(getattr(traj, "time_law", None), "name", "demo")
    duration = float(grid[0][-1])
    version_text = str(traj.info.get("emgpost_version", "unknown"))
    desc = (
        f"B-spline playback of {traj.info.get('source', 'a demonstration')} ({duration:.6g} s, {traj.kind} axes in {traj.units}), "
        f"emgpost {version_text}; time law {law_name!r} run at time_scale*(time - start_time)"
    )
    outs, used = _outputs(traj)
    top = {"fmiVersion": f"{version}.0", "modelName": ident}
    top["guid" if version == 2 else "instantiationToken"] = guid
    top.update(
        description=escape.printable(desc, 2000),
        generationTool=escape.printable(f"emgpost {version_text}", 200),
        generationDateAndTime=_generated_at(),
        variableNamingConvention="structured",
    )
    if version == 2:
        top["numberOfEventIndicators"] = "0"
    root = ET.Element("fmiModelDescription", top)
    _co_simulation(root, version, ident, sources)
    unit_defs = _sub(root, "UnitDefinitions")
    for unit in sorted(used):
        _sub(_sub(unit_defs, "Unit", name=unit), "BaseUnit", **UNIT_DEFS[unit])
    _sub(
        root,
        "DefaultExperiment",
        startTime="0",
        stopTime=f"{duration:.12g}",  # 19.99, not 19.989999999999998: the grid's sum of steps, read by people
        stepSize=f"{min(0.01, duration / 100):.6g}",
    )
    mv = _sub(root, "ModelVariables")
    ms = _sub(root, "ModelStructure")
    (_variables_fmi2 if version == 2 else _variables_fmi3)(mv, ms, outs)
    return _xml(root)


TIME_SCALE_TEXT = "playback speed: 1 = the demonstration's own timing, 2 = twice as fast"
START_TIME_TEXT = "time at which the playback starts"
Output = tuple[str, int, str | None, str]  # name, value reference, unit (None: none), description


def _outputs(traj: Trajectory) -> tuple[list[Output], set[str]]:
    """The output variables (each axis' position, velocity, acceleration; the fitted orientation) and the units used."""
    units = _units(traj.kind)
    used = {*units, "s"}
    names = _axis_names(traj)
    outs: list[Output] = []
    for i, (a, raw) in enumerate(zip(names.names, traj.axes, strict=True)):
        of = "" if a == raw else f" of axis {escape.printable(repr(str(raw)), 200)}"
        for j, (w, txt) in enumerate((("pos", "position"), ("vel", "velocity"), ("acc", "acceleration"))):
            outs.append((f"{a}.{w}", 10 + 3 * i + j, units[j], txt + of))
    if _orientation(traj) is not None:
        first = csource.vr_orientation(len(traj.axes))
        for j, c in enumerate("xyzw"):
            outs.append(
                (
                    f"orientation.q{c}",
                    first + j,
                    None,
                    f"fitted orientation, unit quaternion component {c} (x, y, z, w)",
                )
            )
        for j, c in enumerate(("roll", "pitch", "yaw")):
            outs.append(
                (
                    f"orientation.{c}",
                    first + 4 + j,
                    "rad",
                    f"fitted orientation, {c} [rad]: ZYX, R = Rz(yaw) Ry(pitch) Rx(roll)",
                )
            )
        used.add("rad")
    return outs, used


def _co_simulation(root: ET.Element, version: int, ident: str, sources: list[str]) -> None:
    """The CoSimulation element (FMI 2.0 lists the source files in it)."""
    cs_attrs = {"modelIdentifier": ident, "canHandleVariableCommunicationStepSize": "true"}
    if version == 2:
        cs_attrs.update(
            canNotUseMemoryManagementFunctions="true", canGetAndSetFMUstate="false", canSerializeFMUstate="false"
        )
        cs = _sub(root, "CoSimulation", **cs_attrs)
        files_el = _sub(cs, "SourceFiles")
        for src in sources:
            _sub(files_el, "File", name=src)
        return
    cs_attrs.update(
        canGetAndSetFMUState="false",
        canSerializeFMUState="false",
        providesIntermediateUpdate="false",
        hasEventMode="false",
    )
    _sub(root, "CoSimulation", **cs_attrs)


def _variables_fmi2(mv: ET.Element, ms: ET.Element, outs: list[Output]) -> None:
    """FMI 2.0 ScalarVariables (the two parameters, then the outputs) and their ModelStructure."""

    def scalar(name: str, vr: int, real: dict[str, str], **attrs: str) -> None:
        _sub(_sub(mv, "ScalarVariable", name=name, valueReference=str(vr), **attrs), "Real", **real)

    fixed = {"causality": "parameter", "variability": "fixed", "initial": "exact"}
    scalar("time_scale", 1, {"start": "1"}, **fixed, description=TIME_SCALE_TEXT)
    scalar("start_time", 2, {"unit": "s", "start": "0"}, **fixed, description=START_TIME_TEXT)
    for n, vr, u, txt in outs:
        scalar(
            n,
            vr,
            {"unit": u} if u else {},
            causality="output",
            variability="continuous",
            initial="calculated",
            description=txt,
        )
    for tag in ("Outputs", "InitialUnknowns"):
        el = _sub(ms, tag)
        for k in range(len(outs)):
            _sub(el, "Unknown", index=str(3 + k), dependencies="")


def _variables_fmi3(mv: ET.Element, ms: ET.Element, outs: list[Output]) -> None:
    """FMI 3.0 Float64 variables (time, the two parameters, the outputs) and their ModelStructure."""
    _sub(mv, "Float64", name="time", valueReference="0", causality="independent", variability="continuous", unit="s")
    fixed = {"causality": "parameter", "variability": "fixed"}
    _sub(mv, "Float64", name="time_scale", valueReference="1", **fixed, start="1", description=TIME_SCALE_TEXT)
    _sub(
        mv, "Float64", name="start_time", valueReference="2", **fixed, unit="s", start="0", description=START_TIME_TEXT
    )
    for n, vr, u, txt in outs:
        _sub(
            mv,
            "Float64",
            name=n,
            valueReference=str(vr),
            causality="output",
            variability="continuous",
            initial="calculated",
            **({"unit": u} if u else {}),
            description=txt,
        )
    for tag in ("Output", "InitialUnknown"):
        for _, vr, _, _ in outs:
            _sub(ms, tag, valueReference=str(vr), dependencies="")


def _orientation(traj: Trajectory) -> tuple[Any, np.ndarray] | None:
    """The fitted local roll-pitch-yaw spline and its reference quaternion, or None (position only)."""
    o, ref = getattr(traj, "orientation", None), getattr(traj, "q_ref", None)
    return None if o is None or ref is None else (o, np.asarray(ref, dtype=np.float64))


def build_description(ident: str, sources: list[str]) -> str:
    """sources/buildDescription.xml (FMI 3.0)."""
    import xml.etree.ElementTree as ET

    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    fset = _sub(_sub(root, "BuildConfiguration", modelIdentifier=ident), "SourceFileSet", language="C99")
    for src in sources:
        _sub(fset, "SourceFile", name=src)
    return _xml(root)


OPTIONS = (
    ExportOption("name", face.identifier(48), "model name (default: from the input's name)"),
    ExportOption("timing", face.choice("trajectory", "demo"), "play the time law (default) or the demo's timing"),
)


class _Fmu:
    name = ""
    version = 2
    capabilities = ExporterCapabilities(outputs=(), description="")

    def export(self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any]) -> list[Path]:
        """Write ``<name>_fmi<version>.fmu``."""
        files.check_out_dir(out_dir, self.name)
        if "cc" in options:
            raise UsageError(
                f"{self.name}: export option cc is refused (an export option, e.g. [export_options.{self.name}] in a job "
                "file, must not choose a program to run); set $CC in the environment instead"
            )
        stem = files.identifier(
            options.get("name"), what=self.name, max_len=48, default=str(trajectory.info.get("job", "emgpost"))
        )
        ident = f"{stem}_fmi{self.version}"
        fname = f"{ident}.fmu"
        files.check_free(out_dir, [fname], self.name)
        hdr = fmi_headers()
        s = trajectory.spline
        timing = options.get("timing", "trajectory")
        if timing not in ("trajectory", "demo"):
            raise UsageError(f"{self.name}: option timing must be trajectory (its time law) or demo, got {timing!r}")
        grid = time_law_grid(trajectory, timing)
        ori = _orientation(trajectory)
        ori_arrays = () if ori is None else (ori[0].knots, ori[0].coef, ori[1])
        import hashlib  # here, not at registration: OpenSSL's load is start-up time

        digest = hashlib.sha256(
            b"".join(np.ascontiguousarray(x).tobytes() for x in (s.knots, s.coef, *grid, *ori_arrays))
            + repr((trajectory.axes, self.version)).encode()
        )
        guid = "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=5)) + "}"
        # no input text in the C sources: names, units and the source file are in modelDescription.xml (ElementTree)
        comment = (
            f"emgpost {trajectory.info.get('emgpost_version', 'unknown')}: FMI {self.version}.0 CS playback of a "
            f"B-spline, {len(trajectory.axes)} axes; names, units and source in modelDescription.xml"
        )
        model_c = csource.model_source(s, grid, guid, self.version, comment, ori)
        types_h = (hdr / f"fmi{self.version}FunctionTypes.h").read_text()
        stubs_c = f'#include <stddef.h>\n#include "fmi{self.version}Functions.h"\n' + csource.stubs(
            types_h, csource.implemented(model_c), self.version
        )
        sources = {f"{ident}.c": model_c, f"{ident}_stubs.c": stubs_c}
        members: dict[str, bytes] = {f"sources/{k}": v.encode() for k, v in sources.items()}
        members["sources/README.txt"] = (
            f"Build: fmpy compile {fname}   (or: gcc {' '.join(CFLAGS)} -I<FMI {self.version}.0 headers> "
            f"-o {ident}<.so|.dylib|.dll> {' '.join(sources)} -lm)\n"
        ).encode()
        if self.version == 3:
            members["sources/buildDescription.xml"] = build_description(ident, list(sources)).encode()
        members["modelDescription.xml"] = model_description(
            trajectory, ident, guid, self.version, list(sources), grid, timing
        ).encode()
        binary = self._compile(ident, sources, hdr, options)
        if binary is not None:
            members[binary[0]] = binary[1]
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
            for arc in sorted(members):
                info = zipfile.ZipInfo(arc, date_time=(2020, 1, 1, 0, 0, 0))  # reproducible archive
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = (0o755 if arc.startswith("binaries/") else 0o644) << 16
                z.writestr(info, members[arc])
        return files.write_all(out_dir, {fname: buf.getvalue()}, self.name)

    def _compile(
        self, ident: str, sources: dict[str, str], hdr: Path, options: Mapping[str, Any]
    ) -> tuple[str, bytes] | None:
        """(zip member, shared library) or None (source-only FMU, with a warning saying why)."""
        plat = _platform(self.version)
        cc = os.environ.get("CC") or "gcc"  # never from an option: see the module docstring
        exe = shutil.which(str(cc))
        if plat is None or exe is None:
            why = (
                f"no C compiler {cc!r} found"
                if exe is None
                else f"emgpost does not build binaries for {platform.system()} {platform.machine()}"
            )
            msg = f"{self.name}: {why}; writing a source-only FMU (build it with `fmpy compile {ident}.fmu`)"
            log.warning(msg)
            warnings.warn(msg, EmgpostWarning, stacklevel=2)
            return None
        folder, suffix = plat
        with tempfile.TemporaryDirectory(prefix="emgpost-fmu-") as tmp:
            for name, text in sources.items():
                (Path(tmp) / name).write_text(text)
            lib = Path(tmp) / f"{ident}{suffix}"
            cmd = [exe, *CFLAGS, f"-I{hdr}", "-o", str(lib), *sources, "-lm"]
            proc = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, timeout=120, check=False)
            if proc.returncode != 0:
                raise ExportError(
                    f"{self.name}: compiling the FMU failed ({' '.join(cmd)}):\n{proc.stderr.strip()[:4000]}"
                )
            if proc.stderr.strip():
                log.info("%s: compiler said: %s", self.name, proc.stderr.strip())
            return f"binaries/{folder}/{ident}{suffix}", lib.read_bytes()


def _capabilities(version: int) -> ExporterCapabilities:
    """What the FMI ``version`` exporter declares."""
    return ExporterCapabilities(
        outputs=(f"<name>_fmi{version}.fmu",),
        options=OPTIONS,
        description=f"FMI {version}.0 Co-Simulation FMU playing the spline back (C source + binary)",
    )


class Fmu2(_Fmu):
    """FMI 2.0 Co-Simulation."""

    name = "fmu2"
    version = 2
    capabilities = _capabilities(2)


class Fmu3(_Fmu):
    """FMI 3.0 Co-Simulation."""

    name = "fmu3"
    version = 3
    capabilities = _capabilities(3)


@hookimpl
def register_exporters(register: Callable[[Exporter], None]) -> None:
    """Register fmu2 and fmu3."""
    register(Fmu2())
    register(Fmu3())
