"""C source of the B-spline playback FMU (FMI 2.0 and 3.0 Co-Simulation).

The spline data (knots and control points of s, s' and s'' over u in [0, 1],
the derivative splines precomputed here so the outputs are exact) are
``static const double`` arrays printed with 17 significant digits, so the C
evaluation reproduces the Python spline to rounding. The FMU is
self-contained: no resources, no Python at run time.

Playback: with FMU time τ the time law runs at t_law = k (τ − start_time),
k = time_scale, giving u, u̇, ü exactly as ``emgpost.engine.timelaw.TimeLaw`` does
(piecewise-constant ü; the demonstration's own timing is u = t/T); then
pos = s(u), vel = s'(u) u̇ k, acc = (s''(u) u̇² + s'(u) ü) k². Before the
start and after the end the axes hold still (vel = acc = 0).

Every function the FMI headers declare is exported (FMI 3.0.1 requires all of
them and FMPy binds all of them): the ones a CS playback needs are written
out below, the others are generated from the ``…TYPE`` typedefs in the
headers as stubs that return an error.
"""

from __future__ import annotations

import re
import string

import numpy as np

from emgpost.export import escape
from emgpost.spline import BSpline

EVAL = r"""
/* de Boor's algorithm on a clamped knot vector; x in [t[p], t[n]] */
static double deboor(const double *t, const double *c, int p, int n, double x) {
    double d[8];
    int lo = p, hi = n, k, j, r;
    if (x >= t[n]) {
        k = n - 1;
    } else {
        while (hi - lo > 1) {
            int mid = (lo + hi) / 2;
            if (x < t[mid]) hi = mid; else lo = mid;
        }
        k = lo;
    }
    for (j = 0; j <= p; j++) d[j] = c[j + k - p];
    for (r = 1; r <= p; r++) {
        for (j = p; j >= r; j--) {
            double den = t[j + 1 + k - r] - t[j + k - p];
            double alpha = den > 0.0 ? (x - t[j + k - p]) / den : 0.0;
            d[j] = (1.0 - alpha) * d[j - 1] + alpha * d[j];
        }
    }
    return d[p];
}

typedef struct {
    double time, time_scale, start_time;
    int initialized;
    const char *name;
    void *env;
    LOGGER logger;
} Instance;

/* the time law u(t): constant second derivative on each grid interval, clipped like emgpost.engine.timelaw.TimeLaw */
static void time_law(double tl, double *u, double *ud, double *udd) {
    int lo = 0, hi = LAW_N - 1, i;
    double tau, a;
    if (tl < 0.0) tl = 0.0;
    if (tl > LAW_T[LAW_N - 1]) tl = LAW_T[LAW_N - 1];
    while (hi - lo > 1) {
        int mid = (lo + hi) / 2;
        if (tl < LAW_T[mid]) hi = mid; else lo = mid;
    }
    i = lo;
    tau = tl - LAW_T[i];
    a = LAW_UDD[i];
    *u = LAW_U[i] + LAW_UD[i] * tau + 0.5 * a * tau * tau;
    if (*u < 0.0) *u = 0.0;
    if (*u > 1.0) *u = 1.0;
    *ud = LAW_UD[i] + a * tau;
    *udd = a;
}

#if N_ORI
/* the fitted orientation: R = R_ref R_local(roll, pitch, yaw), ZYX, as emgpost.orientation.quaternion_from_local */
static double orientation(double u, unsigned int which) {
    double h[3], c[3], s[3], l[4], q[4], n;
    int i;
    for (i = 0; i < 3; i++) {
        h[i] = 0.5 * deboor(OKNOTS, OCOEF + i * ON_CTRL, ODEGREE, ON_CTRL, u);
        c[i] = cos(h[i]);
        s[i] = sin(h[i]);
    }
    l[0] = s[0] * c[1] * c[2] - c[0] * s[1] * s[2];
    l[1] = c[0] * s[1] * c[2] + s[0] * c[1] * s[2];
    l[2] = c[0] * c[1] * s[2] - s[0] * s[1] * c[2];
    l[3] = c[0] * c[1] * c[2] + s[0] * s[1] * s[2];
    q[0] = Q_REF[3] * l[0] + Q_REF[0] * l[3] + Q_REF[1] * l[2] - Q_REF[2] * l[1];
    q[1] = Q_REF[3] * l[1] - Q_REF[0] * l[2] + Q_REF[1] * l[3] + Q_REF[2] * l[0];
    q[2] = Q_REF[3] * l[2] + Q_REF[0] * l[1] - Q_REF[1] * l[0] + Q_REF[2] * l[3];
    q[3] = Q_REF[3] * l[3] - Q_REF[0] * l[0] - Q_REF[1] * l[1] - Q_REF[2] * l[2];
    n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    for (i = 0; i < 4; i++) q[i] /= n;
    if (which < 4) return q[which];
    if (which == 4) return atan2(2 * (q[3] * q[0] + q[1] * q[2]), 1 - 2 * (q[0] * q[0] + q[1] * q[1]));
    if (which == 5) {
        double sp = 2 * (q[3] * q[1] - q[2] * q[0]);
        return asin(sp > 1.0 ? 1.0 : (sp < -1.0 ? -1.0 : sp));
    }
    return atan2(2 * (q[3] * q[2] + q[0] * q[1]), 1 - 2 * (q[1] * q[1] + q[2] * q[2]));
}
#endif

/* value references: 1 time_scale, 2 start_time, 10 + 3a + {0 pos, 1 vel, 2 acc},
   then VR_ORI + {0 qx, 1 qy, 2 qz, 3 qw, 4 roll, 5 pitch, 6 yaw} when the orientation was fitted */
static int get_value(const Instance *m, unsigned int vr, double *out) {
    double tl, u, ud, udd, k = m->time_scale;
    unsigned int a, what;
    const double *c0, *c1, *c2;
    if (vr == 0) { *out = m->time; return 1; }
    if (vr == 1) { *out = m->time_scale; return 1; }
    if (vr == 2) { *out = m->start_time; return 1; }
#if N_ORI
    if (vr >= VR_ORI && vr < VR_ORI + 7) {
        time_law(k * (m->time - m->start_time), &u, &ud, &udd);
        *out = orientation(u, vr - VR_ORI);
        return 1;
    }
#endif
    if (vr < 10 || vr >= 10 + 3 * N_AXES) return 0;
    a = (vr - 10) / 3;
    what = (vr - 10) % 3;
    tl = k * (m->time - m->start_time); /* law time: time_scale 2 plays twice as fast */
    time_law(tl, &u, &ud, &udd);
    c0 = COEF0 + a * N_CTRL0;
    c1 = COEF1 + a * N_CTRL1;
    c2 = COEF2 + a * N_CTRL2;
    if (what == 0) {
        *out = deboor(KNOTS0, c0, DEGREE, N_CTRL0, u);
    } else if (tl < 0.0 || tl > LAW_T[LAW_N - 1]) {
        *out = 0.0; /* holding still before the start and after the end */
    } else if (what == 1) {
        *out = deboor(KNOTS1, c1, DEGREE - 1, N_CTRL1, u) * ud * k;
    } else {
        double d1 = deboor(KNOTS1, c1, DEGREE - 1, N_CTRL1, u), d2 = deboor(KNOTS2, c2, DEGREE - 2, N_CTRL2, u);
        *out = (d2 * ud * ud + d1 * udd) * k * k;
    }
    return 1;
}

static int set_value(Instance *m, unsigned int vr, double v) {
    if (m->initialized) return 0; /* fixed parameters: only before the end of initialization */
    if (vr == 1) { m->time_scale = v; return 1; }
    if (vr == 2) { m->start_time = v; return 1; }
    return 0;
}
"""

# The same in FMI 2 and 3 but for the prefix and the instance type: the end of initialization checks the one
# parameter that can make the playback meaningless, and a reset takes the instance back to its state at creation.
EXIT_INITIALIZATION = string.Template(
    r"""${fmi}Status ${fmi}ExitInitializationMode(${instance} c) {
    Instance *m = (Instance *)c;
    if (!(m->time_scale > 0.0)) {
        LOG(m, ${fmi}Error, "time_scale must be > 0 (1 = the demonstration's speed)");
        return ${fmi}Error;
    }
    m->initialized = 1;
    return ${fmi}OK;
}
"""
)

RESET = string.Template(
    r"""${fmi}Status ${fmi}Reset(${instance} c) {
    Instance *m = (Instance *)c;
    m->time = 0.0; m->time_scale = 1.0; m->start_time = 0.0; m->initialized = 0;
    return ${fmi}OK;
}
"""
)

FMI2 = (
    r"""
#define LOGGER fmi2CallbackLogger
#define LOG(m, status, msg) do { if ((m)->logger) (m)->logger((m)->env, (m)->name, status, "logError", msg); } while (0)
"""
    + EVAL
    + r"""
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Instance *m;
    if (type != fmi2CoSimulation || !guid || strcmp(guid, GUID) != 0) {
        if (cb && cb->logger) cb->logger(cb->componentEnvironment, name, fmi2Error, "logError",
                                         "wrong FMU type or GUID: this is a Co-Simulation FMU with GUID " GUID);
        return NULL;
    }
    m = (Instance *)calloc(1, sizeof(Instance));
    if (!m) return NULL;
    m->time_scale = 1.0;
    m->name = name;
    m->env = cb ? cb->componentEnvironment : NULL;
    m->logger = cb ? cb->logger : NULL;
    return m;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start, fmi2Boolean stopDef, fmi2Real stop) {
    ((Instance *)c)->time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }

"""
    + EXIT_INITIALIZATION.substitute(fmi="fmi2", instance="fmi2Component")
    + r"""
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }

"""
    + RESET.substitute(fmi="fmi2", instance="fmi2Component")
    + r"""
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    size_t i;
    for (i = 0; i < nvr; i++) if (!get_value((Instance *)c, vr[i], &value[i])) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    size_t i;
    for (i = 0; i < nvr; i++) {
        if (!set_value((Instance *)c, vr[i], value[i])) {
            LOG((Instance *)c, fmi2Error, "only the parameters time_scale and start_time can be set, before initialization ends");
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) { return nvr ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) { return nvr ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) { return nvr ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) { return nvr ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) { return nvr ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) { return nvr ? fmi2Error : fmi2OK; }

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    ((Instance *)c)->time = t + h;
    return fmi2OK;
}
"""
)

FMI3 = (
    r"""
#define LOGGER fmi3LogMessageCallback
#define LOG(m, status, msg) do { if ((m)->logger) (m)->logger((m)->env, status, "logError", msg); } while (0)
"""
    + EVAL
    + r"""
const char *fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cats[]) { return fmi3OK; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible,
                                         fmi3Boolean logging, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference required[], size_t nRequired,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback logger,
                                         fmi3IntermediateUpdateCallback update) {
    Instance *m;
    if (!token || strcmp(token, GUID) != 0) {
        if (logger) logger(env, fmi3Error, "logError", "wrong instantiation token: this FMU's is " GUID);
        return NULL;
    }
    m = (Instance *)calloc(1, sizeof(Instance));
    if (!m) return NULL;
    m->time_scale = 1.0;
    m->name = name;
    m->env = env;
    m->logger = logger;
    return m;
}

void fmi3FreeInstance(fmi3Instance c) { free(c); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol, fmi3Float64 start,
                                       fmi3Boolean stopDef, fmi3Float64 stop) {
    ((Instance *)c)->time = start;
    return fmi3OK;
}

"""
    + EXIT_INITIALIZATION.substitute(fmi="fmi3", instance="fmi3Instance")
    + r"""
fmi3Status fmi3EnterStepMode(fmi3Instance c) { return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance c) { return fmi3OK; }

"""
    + RESET.substitute(fmi="fmi3", instance="fmi3Instance")
    + r"""
fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[], size_t nValues) {
    size_t i;
    if (nValues != nvr) return fmi3Error; /* scalars only */
    for (i = 0; i < nvr; i++) if (!get_value((Instance *)c, vr[i], &values[i])) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 values[], size_t nValues) {
    size_t i;
    if (nValues != nvr) return fmi3Error;
    for (i = 0; i < nvr; i++) {
        if (!set_value((Instance *)c, vr[i], values[i])) {
            LOG((Instance *)c, fmi3Error, "only the parameters time_scale and start_time can be set, before initialization ends");
            return fmi3Error;
        }
    }
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSetPrior, fmi3Boolean *eventNeeded,
                      fmi3Boolean *terminate, fmi3Boolean *earlyReturn, fmi3Float64 *lastTime) {
    Instance *m = (Instance *)c;
    m->time = t + h;
    if (eventNeeded) *eventNeeded = fmi3False;
    if (terminate) *terminate = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastTime) *lastTime = m->time;
    return fmi3OK;
}
"""
)

# an FMI header's function typedefs (the tests read the vendored headers with it too)
TYPEDEF = re.compile(r"typedef\s+([\w\s\*]+?)\s*\b(fmi[23]\w+)TYPE\s*\(([^;]*?)\)\s*;", re.S)


def implemented(source: str) -> set[str]:
    """Function names defined in ``source``."""
    return set(re.findall(r"^[\w\s\*]*?\b(fmi[23]\w+)\s*\(", source, re.M))


def stubs(function_types_h: str, done: set[str], version: int) -> str:
    """Error-returning definitions of every header function not in ``done``."""
    out = [f"/* generated from fmi{version}FunctionTypes.h: functions a playback FMU does not support */"]
    for ret, name, args in TYPEDEF.findall(function_types_h):
        if name in done:
            continue
        ret = " ".join(ret.split())
        params = []
        for i, arg in enumerate(a.strip() for a in " ".join(args.split()).split(",")):
            if arg in ("", "void"):
                continue
            bare = arg.replace("[]", "").replace("const ", "").split()
            # an unnamed parameter (``fmi2Byte[]``) needs a name in a C99 definition
            params.append(
                f"{arg.replace('[]', '')} arg{i}[]"
                if len(bare) == 1 and "[]" in arg
                else (f"{arg} arg{i}" if len(bare) == 1 else arg)
            )
        body = f"return fmi{version}Error;" if ret.endswith("Status") else ("return NULL;" if ret != "void" else "")
        out.append(f"{ret} {name}({', '.join(params) or 'void'}) {{ {body} }}")
    return "\n".join(out) + "\n"


def _array(name: str, values: np.ndarray) -> str:
    body = ",\n    ".join(", ".join(f"{v:.17g}" for v in values[i : i + 4]) for i in range(0, len(values), 4))
    return f"static const double {name}[{len(values)}] = {{\n    {body}\n}};\n"


def vr_orientation(n_axes: int) -> int:
    """First value reference of the orientation outputs (qx qy qz qw roll pitch yaw), after every axis's three."""
    return 10 + 3 * n_axes


def model_source(
    spline: BSpline,
    law: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    guid: str,
    version: int,
    header_comment: str,
    orientation: tuple[BSpline, np.ndarray] | None = None,
) -> str:
    """The model file: data arrays, evaluator and the FMI functions a playback implements.

    ``law`` is the time law's grid (t, u, u̇, ü per interval), m >= 2 points. ``orientation`` is the
    fitted local roll-pitch-yaw spline over the same u and the reference quaternion (x, y, z, w).
    """
    if spline.degree < 2 or spline.degree > 7:
        raise ValueError(f"the FMU evaluator takes degree 2..7 splines, got {spline.degree}")
    if orientation is not None and not (
        1 <= orientation[0].degree <= 7 and np.asarray(orientation[0].coef).shape[1] == 3
    ):
        raise ValueError("the FMU evaluator takes a 3-axis roll-pitch-yaw spline of degree 1..7")
    d0, d1, d2 = spline, spline.derivative(1), spline.derivative(2)
    dim = spline.coef.shape[1]
    parts = [
        f"/* {escape.c_comment(header_comment)} */",  # fixed text from the exporter; escaped all the same
        "#include <math.h>",
        "#include <stdlib.h>",
        "#include <string.h>",
        f'#include "fmi{version}Functions.h"',
        f'#define GUID "{guid}"',
        f"#define N_AXES {dim}",
        f"#define DEGREE {spline.degree}",
        f"#define LAW_N {len(law[0])}",
        f"#define N_CTRL0 {d0.n_ctrl}",
        f"#define N_CTRL1 {d1.n_ctrl}",
        f"#define N_CTRL2 {d2.n_ctrl}",
        f"#define N_ORI {0 if orientation is None else 1}",
        f"#define VR_ORI {vr_orientation(dim)}",
        "/* knots over u in [0, 1]; control points axis-major: COEFk[a * N_CTRLk + i] */",
    ]
    if orientation is not None:
        o, q_ref = orientation
        parts += [
            f"#define ODEGREE {o.degree}",
            f"#define ON_CTRL {o.n_ctrl}",
            "/* local roll, pitch, yaw [rad] over u, axis-major; reference quaternion x, y, z, w */",
            _array("OKNOTS", np.asarray(o.knots)),
            _array("OCOEF", np.asarray(o.coef).T.ravel()),
            _array("Q_REF", np.asarray(q_ref, dtype=np.float64)),
        ]
    for k, s in enumerate((d0, d1, d2)):
        parts.append(_array(f"KNOTS{k}", np.asarray(s.knots)))
        parts.append(_array(f"COEF{k}", np.asarray(s.coef).T.ravel()))
    lt, lu, lud, ludd = (np.asarray(x, dtype=np.float64) for x in law)
    parts.append("/* time law grid: t [s], u, du/dt [1/s] at the grid, d2u/dt2 [1/s2] per interval (last repeated) */")
    parts += [
        _array("LAW_T", lt),
        _array("LAW_U", lu),
        _array("LAW_UD", lud),
        _array("LAW_UDD", np.append(ludd, ludd[-1:])),
    ]
    parts.append(FMI2 if version == 2 else FMI3)
    return "\n".join(parts)
