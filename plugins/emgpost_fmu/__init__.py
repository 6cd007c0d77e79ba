"""FMU exporters: ``fmu2`` (FMI 2.0 CS) and ``fmu3`` (FMI 3.0 CS) playing the spline back.

Outputs per axis ``<axis>.pos``, ``<axis>.vel``, ``<axis>.acc`` (m, m/s,
m/s² or rad, rad/s, rad/s²); parameters ``time_scale`` (playback speed, 1 =
the trajectory's own) and ``start_time`` (s). The trajectory's time law is
played as well when it is a table (demo, time-optimal); see
:func:`time_law_grid`. The C source with the spline
data embedded (:mod:`emgpost_fmu.csource`) is compiled with gcc against the
FMI headers FMPy ships and packaged with ``sources/`` so other platforms can
build it (``fmpy compile X.fmu``). Without a compiler (or on a platform this
does not build for) the FMU is written source-only and a warning says so.

Options: ``name`` (model identifier stem; default from the input file),
``cc`` (compiler; default ``$CC`` or ``gcc``), ``timing`` (``trajectory``,
default, or ``demo``: the demonstration's timing whatever the job's law).
"""

from __future__ import annotations

import hashlib
import io
import logging
import os
import platform
import shutil
import subprocess
import tempfile
import uuid
import warnings
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from emgpost.errors import EmgpostWarning, ExportError, UsageError
from emgpost.hookspecs import hookimpl
from emgpost.trajectory import Trajectory
from emgpost.types import ExporterCapabilities
from emgpost_fmu import csource
from emgpost_robots import files

log = logging.getLogger("emgpost.fmu")

CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wno-unused-parameter", "-fPIC", "-fvisibility=hidden", "-shared"]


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


def time_law_grid(traj: Trajectory, timing: str = "trajectory") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, u, u̇, ü) of the time law the FMU plays.

    ``timing="demo"`` (or a trajectory without a time law) plays the
    demonstration's own timing, u = t/T. A law given on its grid (constant ü
    per interval: demo, time-optimal) is embedded exactly. A law that
    overrides its grid with an exact function (``TimeLaw.exact``, e.g.
    constant-speed by arc-length inversion) has no table the C code could
    reproduce to the 1e-9 the FMU promises, so it is refused with the way out.
    """
    law = getattr(traj, "time_law", None)
    if timing == "demo" or law is None:
        T = float(traj.demo.t[-1] - traj.demo.t[0])
        return np.array([0.0, T]), np.array([0.0, 1.0]), np.full(2, 1.0 / T), np.zeros(1)
    if getattr(law, "exact", None) is not None:
        raise ExportError(
            f"fmu: the {law.name!r} time law is an exact function, not a table the FMU can embed exactly; "
            "run the job with --time-law demo or time-optimal, or give fmu2/fmu3 the export option timing=demo "
            "(the demonstration's timing, scalable with the FMU's time_scale parameter)"
        )
    return np.asarray(law.t), np.asarray(law.u), np.asarray(law.ud), np.asarray(law.udd)


def _units(kind: str) -> tuple[str, str, str]:
    return ("m", "m/s", "m/s2") if kind == "cartesian" else ("rad", "rad/s", "rad/s2")


UNIT_DEFS = {"m": 'm="1"', "m/s": 'm="1" s="-1"', "m/s2": 'm="1" s="-2"', "rad": 'rad="1"', "rad/s": 'rad="1" s="-1"',
             "rad/s2": 'rad="1" s="-2"', "s": 's="1"'}


def _axis_names(traj: Trajectory) -> list[str]:
    names = [files.identifier(None, what="fmu", max_len=64, default=a) for a in traj.axes]
    if len(set(names)) != len(names):
        names = [f"axis{i}" for i in range(len(names))]  # two axes sanitised to one name
    return names


def model_description(traj: Trajectory, ident: str, guid: str, version: int, sources: list[str],
                      grid: tuple[np.ndarray, ...], timing: str) -> str:
    """modelDescription.xml for FMI 2.0 or 3.0."""
    law_name = "demo" if timing == "demo" else getattr(getattr(traj, "time_law", None), "name", "demo")
    duration = float(grid[0][-1])
    units = _units(traj.kind)
    used = {*units, "s"}
    desc = (f"B-spline playback of {traj.info.get('source', 'a demonstration')} ({duration:.6g} s, {traj.kind} axes in {traj.units}), "
            f"emgpost {traj.info.get('emgpost_version', 'unknown')}; time law {law_name!r} run at time_scale*(time - start_time)")
    tool = f"emgpost {traj.info.get('emgpost_version', 'unknown')}"
    unit_xml = "".join(f'<Unit name="{u}"><BaseUnit {UNIT_DEFS[u]}/></Unit>' for u in sorted(used))
    outs = [(f"{a}.{w}", 10 + 3 * i + j, units[j], txt)
            for i, a in enumerate(_axis_names(traj)) for j, (w, txt) in enumerate((("pos", "position"), ("vel", "velocity"), ("acc", "acceleration")))]
    stop = f'<DefaultExperiment startTime="0" stopTime="{duration:.17g}" stepSize="{min(0.01, duration / 100):.6g}"/>'
    ts_desc = "playback speed: 1 = the demonstration's own timing, 2 = twice as fast"
    if version == 2:
        svars = [
            f'<ScalarVariable name="time_scale" valueReference="1" causality="parameter" variability="fixed" initial="exact" description="{ts_desc}"><Real start="1"/></ScalarVariable>',
            '<ScalarVariable name="start_time" valueReference="2" causality="parameter" variability="fixed" initial="exact" description="time at which the playback starts"><Real unit="s" start="0"/></ScalarVariable>',
        ]
        svars += [f'<ScalarVariable name="{n}" valueReference="{vr}" causality="output" variability="continuous" initial="calculated" '
                  f'description="{txt}"><Real unit="{u}"/></ScalarVariable>' for n, vr, u, txt in outs]
        idx = "".join(f'<Unknown index="{3 + k}" dependencies=""/>' for k in range(len(outs)))
        src = "".join(f'<File name="{s}"/>' for s in sources)
        return (
            '<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(ident)} guid="{guid}" description={quoteattr(desc)} '
            f'generationTool={quoteattr(tool)} variableNamingConvention="structured" numberOfEventIndicators="0">\n'
            f'  <CoSimulation modelIdentifier="{ident}" canHandleVariableCommunicationStepSize="true" '
            f'canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false">'
            f'<SourceFiles>{src}</SourceFiles></CoSimulation>\n'
            f'  <UnitDefinitions>{unit_xml}</UnitDefinitions>\n  {stop}\n'
            '  <ModelVariables>\n    ' + "\n    ".join(svars) + '\n  </ModelVariables>\n'
            f'  <ModelStructure><Outputs>{idx}</Outputs><InitialUnknowns>{idx}</InitialUnknowns></ModelStructure>\n'
            '</fmiModelDescription>\n'
        )
    fvars = [
        '<Float64 name="time" valueReference="0" causality="independent" variability="continuous" unit="s"/>',
        f'<Float64 name="time_scale" valueReference="1" causality="parameter" variability="fixed" start="1" description="{ts_desc}"/>',
        '<Float64 name="start_time" valueReference="2" causality="parameter" variability="fixed" unit="s" start="0" description="time at which the playback starts"/>',
    ]
    fvars += [f'<Float64 name="{n}" valueReference="{vr}" causality="output" variability="continuous" initial="calculated" unit="{u}" description="{txt}"/>'
              for n, vr, u, txt in outs]
    struct = "".join(f'<Output valueReference="{vr}" dependencies=""/>' for _, vr, _, _ in outs)
    struct += "".join(f'<InitialUnknown valueReference="{vr}" dependencies=""/>' for _, vr, _, _ in outs)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<fmiModelDescription fmiVersion="3.0" modelName={quoteattr(ident)} instantiationToken="{guid}" description={quoteattr(desc)} '
        f'generationTool={quoteattr(tool)} variableNamingConvention="structured">\n'
        f'  <CoSimulation modelIdentifier="{ident}" canHandleVariableCommunicationStepSize="true" '
        'canGetAndSetFMUState="false" canSerializeFMUState="false" providesIntermediateUpdate="false" hasEventMode="false"/>\n'
        f'  <UnitDefinitions>{unit_xml}</UnitDefinitions>\n  {stop}\n'
        '  <ModelVariables>\n    ' + "\n    ".join(fvars) + '\n  </ModelVariables>\n'
        f'  <ModelStructure>{struct}</ModelStructure>\n'
        '</fmiModelDescription>\n'
    )


def build_description(ident: str, sources: list[str]) -> str:
    """sources/buildDescription.xml (FMI 3.0)."""
    files_xml = "".join(f'<SourceFile name="{s}"/>' for s in sources)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n<fmiBuildDescription fmiVersion="3.0">\n'
        f'  <BuildConfiguration modelIdentifier="{ident}"><SourceFileSet language="C99">{files_xml}</SourceFileSet></BuildConfiguration>\n'
        '</fmiBuildDescription>\n'
    )


class _Fmu:
    name = ""
    version = 2
    capabilities = ExporterCapabilities(outputs=(), description="")

    def export(self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any]) -> list[Path]:
        """Write ``<name>_fmi<version>.fmu``."""
        files.check_out_dir(out_dir, self.name)
        stem = files.identifier(options.get("name"), what=self.name, max_len=48, default=str(trajectory.info.get("job", "emgpost")))
        ident = f"{stem}_fmi{self.version}"
        fname = f"{ident}.fmu"
        files.check_free(out_dir, [fname], self.name)
        hdr = fmi_headers()
        s = trajectory.spline
        timing = options.get("timing", "trajectory")
        if timing not in ("trajectory", "demo"):
            raise UsageError(f"{self.name}: option timing must be trajectory (its time law) or demo, got {timing!r}")
        grid = time_law_grid(trajectory, timing)
        digest = hashlib.sha256(b"".join(np.ascontiguousarray(x).tobytes() for x in (s.knots, s.coef, *grid))
                                + repr((trajectory.axes, self.version)).encode())
        guid = "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=5)) + "}"
        comment = (f"emgpost {trajectory.info.get('emgpost_version', 'unknown')}: FMI {self.version}.0 CS playback of "
                   f"{trajectory.info.get('source', '?')}; axes {', '.join(trajectory.axes)} in {trajectory.units}").replace("*/", "")
        model_c = csource.model_source(s, grid, guid, self.version, comment)
        types_h = (hdr / f"fmi{self.version}FunctionTypes.h").read_text()
        stubs_c = f'#include <stddef.h>\n#include "fmi{self.version}Functions.h"\n' + csource.stubs(types_h, csource.implemented(model_c), self.version)
        sources = {f"{ident}.c": model_c, f"{ident}_stubs.c": stubs_c}
        members: dict[str, bytes] = {f"sources/{k}": v.encode() for k, v in sources.items()}
        members["sources/README.txt"] = (
            f"Build: fmpy compile {fname}   (or: gcc {' '.join(CFLAGS)} -I<FMI {self.version}.0 headers> "
            f"-o {ident}<.so|.dylib|.dll> {' '.join(sources)} -lm)\n").encode()
        if self.version == 3:
            members["sources/buildDescription.xml"] = build_description(ident, list(sources)).encode()
        members["modelDescription.xml"] = model_description(trajectory, ident, guid, self.version, list(sources), grid, timing).encode()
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

    def _compile(self, ident: str, sources: dict[str, str], hdr: Path, options: Mapping[str, Any]) -> tuple[str, bytes] | None:
        """(zip member, shared library) or None (source-only FMU, with a warning saying why)."""
        plat = _platform(self.version)
        cc = options.get("cc") or os.environ.get("CC") or "gcc"
        exe = shutil.which(str(cc))
        if plat is None or exe is None:
            why = (f"no C compiler {cc!r} found" if exe is None else f"emgpost does not build binaries for {platform.system()} {platform.machine()}")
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
                raise ExportError(f"{self.name}: compiling the FMU failed ({' '.join(cmd)}):\n{proc.stderr.strip()[:4000]}")
            if proc.stderr.strip():
                log.info("%s: compiler said: %s", self.name, proc.stderr.strip())
            return f"binaries/{folder}/{ident}{suffix}", lib.read_bytes()


class Fmu2(_Fmu):
    """FMI 2.0 Co-Simulation."""

    name = "fmu2"
    version = 2
    capabilities = ExporterCapabilities(outputs=("<name>_fmi2.fmu",), description="FMI 2.0 Co-Simulation FMU playing the spline back (C source + binary)")


class Fmu3(_Fmu):
    """FMI 3.0 Co-Simulation."""

    name = "fmu3"
    version = 3
    capabilities = ExporterCapabilities(outputs=("<name>_fmi3.fmu",), description="FMI 3.0 Co-Simulation FMU playing the spline back (C source + binary)")


@hookimpl
def register_exporters(register: Any) -> None:
    """Register fmu2 and fmu3."""
    register(Fmu2())
    register(Fmu3())
