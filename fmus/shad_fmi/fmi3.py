"""FMI 3.0 co-simulation: the C API wrapper and modelDescription.xml.

By default every port and parameter is one FMI 3 variable: a (3,) port
``f`` is a ``Float64`` array with ``<Dimension start="3"/>`` (row-major for
2-D), set and read with ``nValues`` = its size; shape-() ports are scalars.
With ``arrays=False`` the FMI 2 scalar naming ``f[0], f[1], ...`` is used
instead. Value reference 0 is the independent variable ``time``.
"""

from __future__ import annotations

import datetime
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from shad_blocks.cgen import K_TIME, GeneratedModel, Variable, cstr, scalarize

from . import __version__

PLATFORM = "x86_64-linux"


@dataclass
class Fmi3Var:
    """One FMI 3 variable: a whole :class:`Variable` or one element of it.

    Attributes
    ----------
    name : str
        FMI name of the variable (``f`` for a whole array, ``f[0]`` for an element).
    var : shad_blocks.cgen.Variable
        The model variable it exposes.
    element : int or None
        Flat (C-order) index of the element of ``var`` it is, or None for the
        whole variable (an array, or a scalar variable).
    """

    name: str
    var: Variable
    element: int | None  # None: the whole array (or a scalar variable)

    @property
    def offset(self) -> int:
        return self.var.offset + (self.element or 0)

    @property
    def size(self) -> int:
        return self.var.size if self.element is None else 1

    @property
    def shape(self) -> tuple[int, ...]:
        return self.var.shape if self.element is None else ()


def fmi3_variables(gm: GeneratedModel, arrays: bool = True) -> list[Fmi3Var]:
    """The FMI 3 variables in value-reference order (vr = index + 1; 0 is time).

    Parameters
    ----------
    gm : shad_blocks.cgen.GeneratedModel
        The generated C model.
    arrays : bool
        True: one variable per model variable (vector ports and parameters
        as arrays); False: every model variable split into scalars
        ``f[0]``, ``f[1]``, ... as in FMI 2.

    Returns
    -------
    list of Fmi3Var
        The variables, the one at index ``i`` having value reference ``i + 1``.
    """
    if arrays:
        return [Fmi3Var(v.name, v, None) for v in gm.variables]
    return [Fmi3Var(s.name, s.var, s.element) for s in scalarize(gm.variables)]


def _start(fv: Fmi3Var) -> str | None:
    v = fv.var
    if v.start is None:
        return None
    flat = v.start.ravel()
    if fv.element is not None:
        return repr(float(flat[fv.element]))
    return " ".join(repr(float(x)) for x in flat)


def model_description(gm: GeneratedModel, arrays: bool = True) -> str:
    """The ``modelDescription.xml`` of the FMI 3.0 co-simulation FMU of ``gm``.

    Parameters
    ----------
    gm : shad_blocks.cgen.GeneratedModel
        The generated C model: its name, instantiation token, identifier,
        base step (the fixed internal step size and default step size, s)
        and variables.
    arrays : bool
        Vector ports and parameters as ``Float64`` arrays with
        ``<Dimension>`` elements (True) or as scalars ``f[0]``, ``f[1]``, ...
        (False); see :func:`fmi3_variables`.

    Returns
    -------
    str
        The XML document (UTF-8 declaration included). Value reference 0 is
        ``time``; the outputs' dependencies are their direct-feedthrough inputs.
    """
    fvs = fmi3_variables(gm, arrays)
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "3.0",
            "modelName": gm.diagram_name,
            "instantiationToken": gm.guid,
            "description": gm.description,
            "generationTool": f"shad_fmi {__version__}",
            "generationDateAndTime": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "variableNamingConvention": "flat",
        },
    )
    ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": gm.identifier,
            "canGetAndSetFMUState": "true",
            "canSerializeFMUState": "true",
            "canHandleVariableCommunicationStepSize": "true",
            "fixedInternalStepSize": repr(float(gm.dt)),
            "hasEventMode": "false",
            "providesIntermediateUpdate": "false",
        },
    )
    units = sorted({v.unit for v in gm.variables if v.unit})
    if units:
        ud = ET.SubElement(root, "UnitDefinitions")
        for u in units:
            ET.SubElement(ud, "Unit", {"name": u})
    lc = ET.SubElement(root, "LogCategories")
    ET.SubElement(lc, "Category", {"name": "logStatusError", "description": "errors"})
    ET.SubElement(lc, "Category", {"name": "logAll", "description": "everything"})
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stepSize": repr(float(gm.dt))})
    mv = ET.SubElement(root, "ModelVariables")
    ET.SubElement(
        mv,
        "Float64",
        {
            "name": gm.time_name,
            "valueReference": "0",
            "causality": "independent",
            "variability": "continuous",
            "description": "time = tick * dt",
        },
    )
    vr_of: dict[str, list[int]] = {}  # Variable name -> its value references
    for vr, fv in enumerate(fvs, start=1):
        v = fv.var
        attrs = {"name": fv.name, "valueReference": str(vr)}
        if v.description:
            attrs["description"] = v.description
        attrs["causality"] = v.causality
        attrs["variability"] = v.variability
        if v.causality == "parameter":
            attrs["initial"] = "exact"
        elif v.causality in ("output", "local"):
            attrs["initial"] = "calculated"
        start = _start(fv)
        if start is not None:
            attrs["start"] = start
        if v.unit:
            attrs["unit"] = v.unit
        el = ET.SubElement(mv, "Float64", attrs)
        for d in fv.shape:
            ET.SubElement(el, "Dimension", {"start": str(d)})
        vr_of.setdefault(v.name, []).append(vr)
    ms = ET.SubElement(root, "ModelStructure")
    outs = [(vr, fv) for vr, fv in enumerate(fvs, start=1) if fv.var.causality == "output"]
    for vr, fv in outs:
        deps = [d for name in fv.var.depends_on for d in vr_of[name]]
        ET.SubElement(ms, "Output", {"valueReference": str(vr), "dependencies": " ".join(map(str, deps))})
    for vr, _ in outs:
        ET.SubElement(ms, "InitialUnknown", {"valueReference": str(vr)})
    ET.indent(root, "  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def build_description(gm: GeneratedModel, source_files: list[str]) -> str:
    """The ``sources/buildDescription.xml`` of the FMI 3.0 FMU of ``gm``.

    Parameters
    ----------
    gm : shad_blocks.cgen.GeneratedModel
        The generated C model (its identifier names the build configuration).
    source_files : list of str
        The C99 files of the source file set (relative to ``sources/``); the
        build links ``libm``.

    Returns
    -------
    str
        The XML document (UTF-8 declaration included).
    """
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    bc = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": gm.identifier})
    sfs = ET.SubElement(bc, "SourceFileSet", {"language": "C99"})
    for f in source_files:
        ET.SubElement(sfs, "SourceFile", {"name": f})
    ET.SubElement(bc, "Library", {"name": "m"})
    ET.indent(root, "  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def wrapper_c(gm: GeneratedModel, arrays: bool = True) -> str:
    """The C source of the FMI 3.0 co-simulation API wrapping the model of ``gm``.

    Parameters
    ----------
    gm : shad_blocks.cgen.GeneratedModel
        The generated C model; its FMI 3 variables give the wrapper's
        value-reference table and the outputs' dependency table.
    arrays : bool
        Vector variables as arrays (True) or as scalars (False); must match
        the ``arrays`` of :func:`model_description`.

    Returns
    -------
    str
        The text of ``fmi3_wrapper.c``.
    """
    fvs = fmi3_variables(gm, arrays)
    refs = [f"    {{{K_TIME}, 0, 1}}, /* 0 {gm.time_name} */"]
    names = [cstr(gm.time_name)]
    vr_of: dict[str, list[int]] = {}
    for vr, fv in enumerate(fvs, start=1):
        refs.append(f"    {{{fv.var.kind}, {fv.offset}, {fv.size}}}, /* {vr} {fv.name.replace('*/', '* /')} */")
        names.append(cstr(fv.name))
        vr_of.setdefault(fv.var.name, []).append(vr)
    dep_start = [0]
    dep_vrs: list[int] = []
    dep_start.append(0)  # vr 0: time
    for out in fvs:
        if out.var.causality == "output":
            dep_vrs.extend(d for name in out.var.depends_on for d in vr_of[name])
        dep_start.append(len(dep_vrs))
    return (
        _WRAPPER.replace("@@REFS@@", "\n".join(refs))
        .replace("@@NAMES@@", ",\n    ".join(names))
        .replace("@@DEPSTART@@", ", ".join(map(str, dep_start)))
        .replace("@@DEPVRS@@", ", ".join(map(str, dep_vrs)) or "0")
        .replace("@@NAME@@", gm.diagram_name.replace("*/", "* /"))
    )


_WRAPPER = r"""/* FMI 3.0 co-simulation wrapper, generated by shad_fmi for the diagram "@@NAME@@". */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "model.h"

enum { K_TIME, K_INPUT, K_OUTPUT, K_TUNABLE, K_FIXED };
typedef struct { int kind; int offset; int size; } sb_ref;

/* value reference -> variable (arrays have size > 1) */
static const sb_ref SB_REFS[] = {
@@REFS@@
};
static const char *const SB_NAMES[] = {
    @@NAMES@@
};
#define SB_NREFS (sizeof SB_REFS / sizeof SB_REFS[0])
/* direct-feedthrough dependencies of the outputs: SB_DEPVRS[SB_DEPSTART[vr] .. SB_DEPSTART[vr + 1]) */
static const int SB_DEPSTART[] = { @@DEPSTART@@ };
static const fmi3ValueReference SB_DEPVRS[] = { @@DEPVRS@@ };

typedef enum { M_INSTANTIATED, M_INIT, M_STEP, M_TERMINATED } sb_mode;

typedef struct {
    sb_model m;
    sb_mode mode;
    fmi3LogMessageCallback log;
    fmi3InstanceEnvironment env;
    char *name;
    int logging;
} sb_inst;

#define SB_MAGIC UINT64_C(0x3346534d44414853) /* "SHADMSF3" */
typedef struct {
    uint64_t magic;
    uint64_t size;
    char guid[48];
    sb_model m;
} sb_state;

static void sb_log(sb_inst *c, fmi3Status status, const char *fmt, ...) {
    char buf[1536];
    va_list ap;
    if (!c || !c->log) return;
    if (status == fmi3OK && !c->logging) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    c->log(c->env, status, status == fmi3OK ? "logAll" : "logStatusError", buf);
}

static int sb_ticks_of(double t, int64_t *n) {
    if (!isfinite(t) || t < 0.0) return 0;
    const double q = nearbyint(t / SB_DT);
    const double tq = q * SB_DT;
    const double tol = fmax(1e-9 * fmax(fabs(tq), fabs(t)), 1e-12);
    if (fabs(tq - t) > tol) return 0;
    *n = (int64_t)q;
    return 1;
}

static fmi3Status sb_fail(sb_inst *c, const char *fn) {
    sb_log(c, fmi3Error, "%s: %s", fn, c->m.msg);
    return fmi3Error;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories; (void)categories;
    if (!instance) return fmi3Error;
    ((sb_inst *)instance)->logging = loggingOn ? 1 : 0;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                               "fmi3InstantiateModelExchange: this FMU supports co-simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath; (void)visible; (void)eventModeUsed; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    if (!instantiationToken || strcmp(instantiationToken, SB_GUID) != 0) {
        if (logMessage) {
            char buf[256];
            snprintf(buf, sizeof buf, "fmi3InstantiateCoSimulation: instantiation token %s does not match the FMU's %s",
                     instantiationToken ? instantiationToken : "(null)", SB_GUID);
            logMessage(instanceEnvironment, fmi3Error, "logStatusError", buf);
        }
        return NULL;
    }
    sb_inst *c = (sb_inst *)calloc(1, sizeof(sb_inst));
    if (!c) return NULL;
    c->log = logMessage;
    c->env = instanceEnvironment;
    c->name = strdup(instanceName ? instanceName : "");
    c->logging = loggingOn ? 1 : 0;
    c->mode = M_INSTANTIATED;
    sb_init(&c->m);
    return c;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                               "fmi3InstantiateScheduledExecution: this FMU supports co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    sb_inst *s = (sb_inst *)instance;
    if (!s) return;
    free(s->name);
    free(s);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    sb_inst *s = (sb_inst *)instance;
    int64_t n;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (!s) return fmi3Error;
    if (s->mode != M_INSTANTIATED) {
        sb_log(s, fmi3Error, "fmi3EnterInitializationMode: only allowed after instantiation");
        return fmi3Error;
    }
    if (!sb_ticks_of(startTime, &n)) {
        sb_log(s, fmi3Error, "fmi3EnterInitializationMode: start time %.17g s is not a non-negative integer multiple "
               "of the diagram step dt = %.17g s", startTime, SB_DT);
        return fmi3Error;
    }
    s->m.tick = n;
    s->m.dirty = 1;
    s->mode = M_INIT;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    sb_inst *s = (sb_inst *)instance;
    if (!s) return fmi3Error;
    if (s->mode != M_INIT) {
        sb_log(s, fmi3Error, "fmi3ExitInitializationMode: not in initialization mode");
        return fmi3Error;
    }
    /* parameters and initial state only: the outputs wait for the inputs (GetReal / doStep) */
    if (sb_configure(&s->m)) return sb_fail(s, "fmi3ExitInitializationMode");
    s->mode = M_STEP;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    sb_log((sb_inst *)instance, fmi3Error, "fmi3EnterEventMode: this FMU has no event mode");
    return fmi3Error;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    sb_inst *s = (sb_inst *)instance;
    if (!s) return fmi3Error;
    s->mode = M_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    sb_inst *s = (sb_inst *)instance;
    if (!s) return fmi3Error;
    sb_init(&s->m);
    s->mode = M_INSTANTIATED;
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues) {
    sb_inst *s = (sb_inst *)instance;
    size_t pos = 0;
    int prepared = 0;
    if (!s) return fmi3Error;
    if (nValueReferences && (!valueReferences || !values)) return fmi3Error;
    for (size_t i = 0; i < nValueReferences; i++) {
        const fmi3ValueReference vr = valueReferences[i];
        if (vr >= SB_NREFS) {
            sb_log(s, fmi3Error, "fmi3GetFloat64: unknown value reference %u", (unsigned)vr);
            return fmi3Error;
        }
        const sb_ref r = SB_REFS[vr];
        if (pos + (size_t)r.size > nValues) {
            sb_log(s, fmi3Error, "fmi3GetFloat64: nValues = %zu is too small (%s has %d elements)", nValues,
                   SB_NAMES[vr], r.size);
            return fmi3Error;
        }
        const double *src;
        switch (r.kind) {
        case K_TIME: values[pos++] = (double)s->m.tick * SB_DT; continue;
        case K_INPUT: src = s->m.S; break;
        case K_OUTPUT:
            if (!prepared) {
                if (sb_prepare(&s->m)) return sb_fail(s, "fmi3GetFloat64");
                prepared = 1;
            }
            src = s->m.S;
            break;
        default: src = s->m.P; break;
        }
        memcpy(values + pos, src + r.offset, (size_t)r.size * sizeof(double));
        pos += (size_t)r.size;
    }
    if (pos != nValues) {
        sb_log(s, fmi3Error, "fmi3GetFloat64: nValues = %zu but the variables have %zu elements", nValues, pos);
        return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues) {
    sb_inst *s = (sb_inst *)instance;
    size_t pos = 0;
    if (!s) return fmi3Error;
    if (nValueReferences && (!valueReferences || !values)) return fmi3Error;
    /* check everything first: a failed call changes nothing */
    for (size_t i = 0; i < nValueReferences; i++) {
        const fmi3ValueReference vr = valueReferences[i];
        if (vr >= SB_NREFS) {
            sb_log(s, fmi3Error, "fmi3SetFloat64: unknown value reference %u", (unsigned)vr);
            return fmi3Error;
        }
        const sb_ref r = SB_REFS[vr];
        if (r.kind == K_TIME || r.kind == K_OUTPUT) {
            sb_log(s, fmi3Error, "fmi3SetFloat64: %s cannot be set (it is %s)", SB_NAMES[vr],
                   r.kind == K_TIME ? "the independent variable" : "computed by the FMU");
            return fmi3Error;
        }
        if (r.kind == K_FIXED && s->mode != M_INSTANTIATED && s->mode != M_INIT) {
            sb_log(s, fmi3Error, "fmi3SetFloat64: %s is a fixed parameter: set it before fmi3ExitInitializationMode",
                   SB_NAMES[vr]);
            return fmi3Error;
        }
        pos += (size_t)r.size;
    }
    if (pos != nValues) {
        sb_log(s, fmi3Error, "fmi3SetFloat64: nValues = %zu but the variables have %zu elements", nValues, pos);
        return fmi3Error;
    }
    pos = 0;
    for (size_t i = 0; i < nValueReferences; i++) {
        const sb_ref r = SB_REFS[valueReferences[i]];
        double *dst = r.kind == K_INPUT ? s->m.S : s->m.P;
        memcpy(dst + r.offset, values + pos, (size_t)r.size * sizeof(double));
        pos += (size_t)r.size;
        s->m.dirty = 1;
        if (r.kind == K_TUNABLE) s->m.kdirty = 1;
        if (r.kind == K_FIXED) s->m.kdirty = s->m.xdirty = 1;
        /* before the first step any parameter may shape the initial state */
        if ((r.kind == K_TUNABLE || r.kind == K_FIXED) && !s->m.started) s->m.xdirty = 1;
    }
    return fmi3OK;
}

static fmi3Status sb_none(fmi3Instance instance, const char *fn, size_t n) {
    if (!instance) return fmi3Error;
    if (n == 0) return fmi3OK;
    sb_log((sb_inst *)instance, fmi3Error, "%s: this FMU has only Float64 variables", fn);
    return fmi3Error;
}

#define SB_NO_TYPE(T, CT)                                                                                   \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],                \
                          size_t nValueReferences, CT values[], size_t nValues) {                          \
        (void)valueReferences; (void)values; (void)nValues;                                                \
        return sb_none(instance, "fmi3Get" #T, nValueReferences);                                           \
    }                                                                                                       \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],                \
                          size_t nValueReferences, const CT values[], size_t nValues) {                    \
        (void)valueReferences; (void)values; (void)nValues;                                                \
        return sb_none(instance, "fmi3Set" #T, nValueReferences);                                           \
    }
SB_NO_TYPE(Float32, fmi3Float32)
SB_NO_TYPE(Int8, fmi3Int8)
SB_NO_TYPE(UInt8, fmi3UInt8)
SB_NO_TYPE(Int16, fmi3Int16)
SB_NO_TYPE(UInt16, fmi3UInt16)
SB_NO_TYPE(Int32, fmi3Int32)
SB_NO_TYPE(UInt32, fmi3UInt32)
SB_NO_TYPE(Int64, fmi3Int64)
SB_NO_TYPE(UInt64, fmi3UInt64)
SB_NO_TYPE(Boolean, fmi3Boolean)
SB_NO_TYPE(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueReferences; (void)valueSizes; (void)values; (void)nValues;
    return sb_none(instance, "fmi3GetBinary", nValueReferences);
}
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueReferences; (void)valueSizes; (void)values; (void)nValues;
    return sb_none(instance, "fmi3SetBinary", nValueReferences);
}
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[]) {
    (void)valueReferences; (void)values;
    return sb_none(instance, "fmi3GetClock", nValueReferences);
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[]) {
    (void)valueReferences; (void)values;
    return sb_none(instance, "fmi3SetClock", nValueReferences);
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    sb_inst *s = (sb_inst *)instance;
    if (!s || !nDependencies) return fmi3Error;
    if (valueReference >= SB_NREFS || SB_REFS[valueReference].kind != K_OUTPUT) {
        sb_log(s, fmi3Error, "fmi3GetNumberOfVariableDependencies: value reference %u is not an output",
               (unsigned)valueReference);
        return fmi3Error;
    }
    *nDependencies = (size_t)(SB_DEPSTART[valueReference + 1] - SB_DEPSTART[valueReference]);
    return fmi3OK;
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    size_t n;
    if (fmi3GetNumberOfVariableDependencies(instance, dependent, &n) != fmi3OK) return fmi3Error;
    if (n != nDependencies) return fmi3Error;
    for (size_t i = 0; i < n; i++) {
        elementIndicesOfDependent[i] = 0; /* 0: every element */
        independents[i] = SB_DEPVRS[SB_DEPSTART[dependent] + (int)i];
        elementIndicesOfIndependents[i] = 0;
        dependencyKinds[i] = fmi3Dependent;
    }
    return fmi3OK;
}

/* -- FMU state: a copy of the model struct; serialised as header + struct bytes -- */
static int sb_state_ok(const sb_state *st) {
    return st && st->magic == SB_MAGIC && st->size == sizeof(sb_model)
        && strncmp(st->guid, SB_GUID, sizeof st->guid) == 0;
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    sb_inst *s = (sb_inst *)instance;
    if (!s || !FMUState) return fmi3Error;
    sb_state *st = (sb_state *)*FMUState;
    if (!st) {
        st = (sb_state *)calloc(1, sizeof(sb_state));
        if (!st) return fmi3Error;
    }
    st->magic = SB_MAGIC;
    st->size = sizeof(sb_model);
    strncpy(st->guid, SB_GUID, sizeof st->guid - 1);
    st->m = s->m;
    *FMUState = st;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    sb_inst *s = (sb_inst *)instance;
    if (!s) return fmi3Error;
    if (!sb_state_ok((const sb_state *)FMUState)) {
        sb_log(s, fmi3Error, "fmi3SetFMUState: not a state of this FMU");
        return fmi3Error;
    }
    s->m = ((const sb_state *)FMUState)->m;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    (void)instance;
    if (FMUState && *FMUState) {
        free(*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    (void)instance; (void)FMUState;
    if (!size) return fmi3Error;
    *size = sizeof(sb_state);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    sb_inst *s = (sb_inst *)instance;
    if (!s) return fmi3Error;
    if (!sb_state_ok((const sb_state *)FMUState) || size < sizeof(sb_state) || !serializedState) {
        sb_log(s, fmi3Error, "fmi3SerializeFMUState: bad state or buffer of %zu bytes (need %zu)", size,
               sizeof(sb_state));
        return fmi3Error;
    }
    memcpy(serializedState, FMUState, sizeof(sb_state));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    sb_inst *s = (sb_inst *)instance;
    sb_state tmp;
    if (!s) return fmi3Error;
    if (!FMUState || !serializedState || size != sizeof(sb_state)) {
        sb_log(s, fmi3Error, "fmi3DeserializeFMUState: expected %zu bytes, got %zu", sizeof(sb_state), size);
        return fmi3Error;
    }
    memcpy(&tmp, serializedState, sizeof tmp);
    if (!sb_state_ok(&tmp)) {
        sb_log(s, fmi3Error, "fmi3DeserializeFMUState: not a state of this FMU (different model or version)");
        return fmi3Error;
    }
    sb_state *st = (sb_state *)*FMUState;
    if (!st) {
        st = (sb_state *)calloc(1, sizeof(sb_state));
        if (!st) return fmi3Error;
    }
    *st = tmp;
    *FMUState = st;
    return fmi3OK;
}

/* -- not provided -- */
static fmi3Status sb_unsupported(fmi3Instance instance, const char *fn) {
    sb_log((sb_inst *)instance, fmi3Error, "%s: not supported by this FMU (co-simulation, no clocks, no events)", fn);
    return fmi3Error;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    return sb_unsupported(instance, "fmi3GetDirectionalDerivative");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    return sb_unsupported(instance, "fmi3GetAdjointDerivative");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return sb_unsupported(instance, "fmi3EnterConfigurationMode");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return sb_unsupported(instance, "fmi3ExitConfigurationMode");
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals; (void)qualifiers;
    return sb_unsupported(instance, "fmi3GetIntervalDecimal");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; (void)qualifiers;
    return sb_unsupported(instance, "fmi3GetIntervalFraction");
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    return sb_unsupported(instance, "fmi3GetShiftDecimal");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return sb_unsupported(instance, "fmi3GetShiftFraction");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals;
    return sb_unsupported(instance, "fmi3SetIntervalDecimal");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return sb_unsupported(instance, "fmi3SetIntervalFraction");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    return sb_unsupported(instance, "fmi3SetShiftDecimal");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return sb_unsupported(instance, "fmi3SetShiftFraction");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return sb_unsupported(instance, "fmi3EvaluateDiscreteStates");
}
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate; (void)terminateSimulation; (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged; (void)nextEventTimeDefined; (void)nextEventTime;
    return sb_unsupported(instance, "fmi3UpdateDiscreteStates");
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return sb_unsupported(instance, "fmi3EnterContinuousTimeMode");
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return sb_unsupported(instance, "fmi3CompletedIntegratorStep");
}
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return sb_unsupported(instance, "fmi3SetTime");
}
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    return sb_unsupported(instance, "fmi3SetContinuousStates");
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives; (void)nContinuousStates;
    return sb_unsupported(instance, "fmi3GetContinuousStateDerivatives");
}
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators; (void)nEventIndicators;
    return sb_unsupported(instance, "fmi3GetEventIndicators");
}
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    return sb_unsupported(instance, "fmi3GetContinuousStates");
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    (void)nominals; (void)nContinuousStates;
    return sb_unsupported(instance, "fmi3GetNominalsOfContinuousStates");
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    if (!instance || !nEventIndicators) return fmi3Error;
    *nEventIndicators = 0;
    return fmi3OK;
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    if (!instance || !nContinuousStates) return fmi3Error;
    *nContinuousStates = 0;
    return fmi3OK;
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    return sb_unsupported(instance, "fmi3ActivateModelPartition");
}

/* -- co-simulation -- */
fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    sb_inst *s = (sb_inst *)instance;
    if (!s) return fmi3Error;
    if (s->mode == M_STEP) return fmi3OK;
    sb_log(s, fmi3Error, "fmi3EnterStepMode: call fmi3ExitInitializationMode first");
    return fmi3Error;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)valueReferences; (void)orders; (void)values; (void)nValues;
    if (nValueReferences == 0) return fmi3OK;
    return sb_unsupported(instance, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    sb_inst *s = (sb_inst *)instance;
    int64_t n;
    fmi3Status status = fmi3OK;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!s) return fmi3Error;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (s->mode != M_STEP) {
        sb_log(s, fmi3Error, "fmi3DoStep: call fmi3ExitInitializationMode first");
        status = fmi3Error;
    } else if (!sb_ticks_of(communicationStepSize, &n)) {
        sb_log(s, fmi3Error, "fmi3DoStep: communication step size %.17g s is not a non-negative integer multiple of "
               "the diagram step dt = %.17g s (this FMU has a fixed internal step)", communicationStepSize, SB_DT);
        status = fmi3Error;
    } else if (!(fabs(currentCommunicationPoint / SB_DT - (double)s->m.tick) <= 1e-3)) {
        sb_log(s, fmi3Error, "fmi3DoStep: currentCommunicationPoint %.17g s does not match the FMU's time %.17g s "
               "(tick %lld of dt = %.17g s)", currentCommunicationPoint, (double)s->m.tick * SB_DT,
               (long long)s->m.tick, SB_DT);
        status = fmi3Error;
    } else if (sb_advance(&s->m, n)) {
        status = sb_fail(s, "fmi3DoStep");
    }
    if (lastSuccessfulTime) *lastSuccessfulTime = (double)s->m.tick * SB_DT;
    return status;
}
"""
