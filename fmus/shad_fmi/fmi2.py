"""FMI 2.0 co-simulation: the C API wrapper and modelDescription.xml.

FMI 2 has only scalar variables: a port ``f`` of shape (3,) is exposed as
``f[0]``, ``f[1]``, ``f[2]`` and a (2, 3) parameter ``g.k`` as ``g.k[0,0]`` ..
``g.k[1,2]`` (0-based, C order). Value reference 0 is the independent
variable ``time``; then inputs, outputs, (locals), parameters, element by
element.
"""

from __future__ import annotations

import datetime
import xml.etree.ElementTree as ET

from shad_blocks.cgen import K_TIME, GeneratedModel, ScalarVariable, cfloat, cstr, scalarize

from . import __version__

PLATFORM = "linux64"


def scalar_variables(gm: GeneratedModel) -> list[ScalarVariable]:
    """The FMI 2 variables in value-reference order (vr = index + 1; 0 is time).

    Parameters
    ----------
    gm : shad_blocks.cgen.GeneratedModel
        The generated C model; each of its variables is split into scalars.

    Returns
    -------
    list of shad_blocks.cgen.ScalarVariable
        One entry per FMI 2 scalar variable (``f[0]``, ``f[1]``, ... for a
        vector), the variable at index ``i`` having value reference ``i + 1``.
    """
    return scalarize(gm.variables)


def model_description(gm: GeneratedModel, source_files: list[str]) -> str:
    """The ``modelDescription.xml`` of the FMI 2.0 co-simulation FMU of ``gm``.

    Parameters
    ----------
    gm : shad_blocks.cgen.GeneratedModel
        The generated C model: its name, guid, identifier, base step (the
        default experiment's step size, s) and variables.
    source_files : list of str
        The C files listed under ``<SourceFiles>`` (relative to the FMU's
        ``sources/``).

    Returns
    -------
    str
        The XML document (UTF-8 declaration included). Value reference 0 is
        ``time``; every other variable is a ``Real`` scalar in the order of
        :func:`scalar_variables`, and the outputs' dependencies are their
        direct-feedthrough inputs.
    """
    svs = scalar_variables(gm)
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            "modelName": gm.diagram_name,
            "guid": gm.guid,
            "description": gm.description,
            "generationTool": f"shad_fmi {__version__}",
            "generationDateAndTime": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "variableNamingConvention": "flat",
            "numberOfEventIndicators": "0",
        },
    )
    cs = ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": gm.identifier,
            "canHandleVariableCommunicationStepSize": "true",
            "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0",
            "canNotUseMemoryManagementFunctions": "true",
            "canGetAndSetFMUstate": "true",
            "canSerializeFMUstate": "true",
            "providesDirectionalDerivative": "false",
        },
    )
    files = ET.SubElement(cs, "SourceFiles")
    for f in source_files:
        ET.SubElement(files, "File", {"name": f})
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
    sv = ET.SubElement(
        mv,
        "ScalarVariable",
        {
            "name": gm.time_name,
            "valueReference": "0",
            "causality": "independent",
            "variability": "continuous",
            "description": "time = tick * dt",
        },
    )
    ET.SubElement(sv, "Real")
    index_of: dict[str, int] = {}  # scalar name -> 1-based index in ModelVariables
    for vr, s in enumerate(svs, start=1):
        v = s.var
        attrs = {"name": s.name, "valueReference": str(vr)}
        if v.description:
            attrs["description"] = v.description
        attrs["causality"] = v.causality
        attrs["variability"] = v.variability
        if v.causality == "parameter":
            attrs["initial"] = "exact"
        elif v.causality in ("output", "local"):
            attrs["initial"] = "calculated"
        el = ET.SubElement(mv, "ScalarVariable", attrs)
        real: dict[str, str] = {}
        if v.start is not None:
            real["start"] = repr(float(v.start.ravel()[s.element]))
        if v.unit:
            real["unit"] = v.unit
        ET.SubElement(el, "Real", real)
        index_of[s.name] = vr + 1  # time is index 1
    ms = ET.SubElement(root, "ModelStructure")
    outs = [s for s in svs if s.var.causality == "output"]
    if outs:
        eo = ET.SubElement(ms, "Outputs")
        for s in outs:
            deps = [index_of[d.name] for d in svs if d.var.name in s.var.depends_on]
            ET.SubElement(
                eo, "Unknown", {"index": str(index_of[s.name]), "dependencies": " ".join(str(d) for d in deps)}
            )
        iu = ET.SubElement(ms, "InitialUnknowns")
        for s in outs:  # no dependencies attribute: depends on every known (inputs, parameters)
            ET.SubElement(iu, "Unknown", {"index": str(index_of[s.name])})
    ET.indent(root, "  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def wrapper_c(gm: GeneratedModel) -> str:
    """The C source of the FMI 2.0 co-simulation API wrapping the model of ``gm``.

    Parameters
    ----------
    gm : shad_blocks.cgen.GeneratedModel
        The generated C model; its scalar variables (see
        :func:`scalar_variables`) give the wrapper's value-reference table.

    Returns
    -------
    str
        The text of ``fmi2_wrapper.c``.
    """
    svs = scalar_variables(gm)
    refs = [f"    {{{K_TIME}, 0}}, /* 0 {gm.time_name} */"]
    names = [cstr(gm.time_name)]
    for vr, s in enumerate(svs, start=1):
        refs.append(f"    {{{s.var.kind}, {s.offset}}}, /* {vr} {s.name.replace('*/', '* /')} */")
        names.append(cstr(s.name))
    return (
        _WRAPPER.replace("@@REFS@@", "\n".join(refs))
        .replace("@@NAMES@@", ",\n    ".join(names))
        .replace("@@NAME@@", gm.diagram_name.replace("*/", "* /"))
        .replace("@@DTLIT@@", cfloat(gm.dt))
    )


_WRAPPER = r"""/* FMI 2.0 co-simulation wrapper, generated by shad_fmi for the diagram "@@NAME@@". */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model.h"

enum { K_TIME, K_INPUT, K_OUTPUT, K_TUNABLE, K_FIXED };
typedef struct { int kind; int offset; } sb_ref;

/* value reference -> variable (one scalar each) */
static const sb_ref SB_REFS[] = {
@@REFS@@
};
static const char *const SB_NAMES[] = {
    @@NAMES@@
};
#define SB_NREFS (sizeof SB_REFS / sizeof SB_REFS[0])

typedef enum { M_INSTANTIATED, M_INIT, M_STEP, M_TERMINATED } sb_mode;

typedef struct {
    sb_model m;
    sb_mode mode;
    fmi2CallbackFunctions cb;
    char *name;
    int logging;
} sb_inst;

#define SB_MAGIC UINT64_C(0x3146534d44414853) /* "SHADMSF1" */
typedef struct {
    uint64_t magic;
    uint64_t size;
    char guid[48];
    sb_model m;
} sb_state;

static void sb_log(sb_inst *c, fmi2Status status, const char *fmt, ...) {
    char buf[1536];
    va_list ap;
    if (!c || !c->cb.logger) return;
    if (status == fmi2OK && !c->logging) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    c->cb.logger(c->cb.componentEnvironment, c->name ? c->name : "", status,
                 status == fmi2OK ? "logAll" : "logStatusError", "%s", buf);
}

/* |n*dt - t| <= max(1e-9 * max(|n*dt|, |t|), 1e-12), as shad_blocks' t_end check */
static int sb_ticks_of(double t, int64_t *n) {
    if (!isfinite(t) || t < 0.0) return 0;
    const double q = nearbyint(t / SB_DT);
    const double tq = q * SB_DT;
    const double tol = fmax(1e-9 * fmax(fabs(tq), fabs(t)), 1e-12);
    if (fabs(tq - t) > tol) return 0;
    *n = (int64_t)q;
    return 1;
}

static fmi2Status sb_fail(sb_inst *c, const char *fn) {
    sb_log(c, fmi2Error, "%s: %s", fn, c->m.msg);
    return fmi2Error;
}

#define SB_CHECK(c, fn) do { if (!(c)) return fmi2Error; } while (0)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories; (void)categories;
    SB_CHECK(c, "fmi2SetDebugLogging");
    ((sb_inst *)c)->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    sb_inst tmp;
    (void)fmuResourceLocation; (void)visible;
    memset(&tmp, 0, sizeof tmp);
    if (functions) tmp.cb = *functions;
    tmp.name = (char *)(instanceName ? instanceName : "");
    if (fmuType != fmi2CoSimulation) {
        sb_log(&tmp, fmi2Error, "fmi2Instantiate: this FMU supports co-simulation only");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, SB_GUID) != 0) {
        sb_log(&tmp, fmi2Error, "fmi2Instantiate: GUID %s does not match the FMU's %s", fmuGUID ? fmuGUID : "(null)",
               SB_GUID);
        return NULL;
    }
    sb_inst *c = (sb_inst *)calloc(1, sizeof(sb_inst));
    if (!c) return NULL;
    c->cb = tmp.cb;
    c->name = strdup(tmp.name);
    c->logging = loggingOn ? 1 : 0;
    c->mode = M_INSTANTIATED;
    sb_init(&c->m);
    return c;
}

void fmi2FreeInstance(fmi2Component c) {
    sb_inst *s = (sb_inst *)c;
    if (!s) return;
    free(s->name);
    free(s);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    sb_inst *s = (sb_inst *)c;
    int64_t n;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    SB_CHECK(s, "fmi2SetupExperiment");
    if (s->mode != M_INSTANTIATED) {
        sb_log(s, fmi2Error, "fmi2SetupExperiment: only allowed after fmi2Instantiate");
        return fmi2Error;
    }
    if (!sb_ticks_of(startTime, &n)) {
        sb_log(s, fmi2Error, "fmi2SetupExperiment: start time %.17g s is not a non-negative integer multiple of "
               "the diagram step dt = %.17g s", startTime, SB_DT);
        return fmi2Error;
    }
    s->m.tick = n;
    s->m.dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    sb_inst *s = (sb_inst *)c;
    SB_CHECK(s, "fmi2EnterInitializationMode");
    if (s->mode != M_INSTANTIATED) {
        sb_log(s, fmi2Error, "fmi2EnterInitializationMode: only allowed after fmi2Instantiate/fmi2SetupExperiment");
        return fmi2Error;
    }
    s->mode = M_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    sb_inst *s = (sb_inst *)c;
    SB_CHECK(s, "fmi2ExitInitializationMode");
    if (s->mode != M_INIT) {
        sb_log(s, fmi2Error, "fmi2ExitInitializationMode: not in initialization mode");
        return fmi2Error;
    }
    /* parameters and initial state only: the outputs wait for the inputs (GetReal / doStep) */
    if (sb_configure(&s->m)) return sb_fail(s, "fmi2ExitInitializationMode");
    s->mode = M_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    sb_inst *s = (sb_inst *)c;
    SB_CHECK(s, "fmi2Terminate");
    s->mode = M_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    sb_inst *s = (sb_inst *)c;
    SB_CHECK(s, "fmi2Reset");
    sb_init(&s->m);
    s->mode = M_INSTANTIATED;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    sb_inst *s = (sb_inst *)c;
    int prepared = 0;
    SB_CHECK(s, "fmi2GetReal");
    if (nvr && (!vr || !value)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= SB_NREFS) {
            sb_log(s, fmi2Error, "fmi2GetReal: unknown value reference %u", (unsigned)vr[i]);
            return fmi2Error;
        }
        const sb_ref r = SB_REFS[vr[i]];
        switch (r.kind) {
        case K_TIME: value[i] = (double)s->m.tick * SB_DT; break;
        case K_INPUT: value[i] = s->m.S[r.offset]; break;
        case K_OUTPUT:
            if (!prepared) {
                if (sb_prepare(&s->m)) return sb_fail(s, "fmi2GetReal");
                prepared = 1;
            }
            value[i] = s->m.S[r.offset];
            break;
        default: value[i] = s->m.P[r.offset]; break;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    sb_inst *s = (sb_inst *)c;
    SB_CHECK(s, "fmi2SetReal");
    if (nvr && (!vr || !value)) return fmi2Error;
    /* check everything first: a failed call changes nothing */
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= SB_NREFS) {
            sb_log(s, fmi2Error, "fmi2SetReal: unknown value reference %u", (unsigned)vr[i]);
            return fmi2Error;
        }
        const sb_ref r = SB_REFS[vr[i]];
        if (r.kind == K_TIME || r.kind == K_OUTPUT) {
            sb_log(s, fmi2Error, "fmi2SetReal: %s cannot be set (it is %s)", SB_NAMES[vr[i]],
                   r.kind == K_TIME ? "the independent variable" : "computed by the FMU");
            return fmi2Error;
        }
        if (r.kind == K_FIXED && s->mode != M_INSTANTIATED && s->mode != M_INIT) {
            sb_log(s, fmi2Error, "fmi2SetReal: %s is a fixed parameter: set it before fmi2ExitInitializationMode",
                   SB_NAMES[vr[i]]);
            return fmi2Error;
        }
    }
    for (size_t i = 0; i < nvr; i++) {
        const sb_ref r = SB_REFS[vr[i]];
        s->m.dirty = 1;
        if (r.kind == K_INPUT) {
            s->m.S[r.offset] = value[i];
        } else {
            s->m.P[r.offset] = value[i];
            s->m.kdirty = 1;
            /* before the first step any parameter may shape the initial state */
            if (r.kind == K_FIXED || !s->m.started) s->m.xdirty = 1;
        }
    }
    return fmi2OK;
}

static fmi2Status sb_none(sb_inst *s, const char *fn, size_t nvr) {
    if (!s) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    sb_log(s, fmi2Error, "%s: this FMU has only Real variables", fn);
    return fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    (void)vr; (void)value; return sb_none((sb_inst *)c, "fmi2GetInteger", nvr);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    (void)vr; (void)value; return sb_none((sb_inst *)c, "fmi2GetBoolean", nvr);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)vr; (void)value; return sb_none((sb_inst *)c, "fmi2GetString", nvr);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    (void)vr; (void)value; return sb_none((sb_inst *)c, "fmi2SetInteger", nvr);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    (void)vr; (void)value; return sb_none((sb_inst *)c, "fmi2SetBoolean", nvr);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)vr; (void)value; return sb_none((sb_inst *)c, "fmi2SetString", nvr);
}

/* -- FMU state: a copy of the model struct; serialised as header + struct bytes -- */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    sb_inst *s = (sb_inst *)c;
    SB_CHECK(s, "fmi2GetFMUstate");
    if (!FMUstate) return fmi2Error;
    sb_state *st = (sb_state *)*FMUstate;
    if (!st) {
        st = (sb_state *)calloc(1, sizeof(sb_state));
        if (!st) return fmi2Error;
    }
    st->magic = SB_MAGIC;
    st->size = sizeof(sb_model);
    strncpy(st->guid, SB_GUID, sizeof st->guid - 1);
    st->m = s->m;
    *FMUstate = st;
    return fmi2OK;
}

static int sb_state_ok(const sb_state *st) {
    return st && st->magic == SB_MAGIC && st->size == sizeof(sb_model)
        && strncmp(st->guid, SB_GUID, sizeof st->guid) == 0;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    sb_inst *s = (sb_inst *)c;
    SB_CHECK(s, "fmi2SetFMUstate");
    if (!sb_state_ok((const sb_state *)FMUstate)) {
        sb_log(s, fmi2Error, "fmi2SetFMUstate: not a state of this FMU");
        return fmi2Error;
    }
    s->m = ((const sb_state *)FMUstate)->m;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)c;
    if (FMUstate && *FMUstate) {
        free(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)c; (void)FMUstate;
    if (!size) return fmi2Error;
    *size = sizeof(sb_state);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    sb_inst *s = (sb_inst *)c;
    SB_CHECK(s, "fmi2SerializeFMUstate");
    if (!sb_state_ok((const sb_state *)FMUstate) || size < sizeof(sb_state) || !serializedState) {
        sb_log(s, fmi2Error, "fmi2SerializeFMUstate: bad state or buffer of %zu bytes (need %zu)", size,
               sizeof(sb_state));
        return fmi2Error;
    }
    memcpy(serializedState, FMUstate, sizeof(sb_state));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    sb_inst *s = (sb_inst *)c;
    sb_state tmp;
    SB_CHECK(s, "fmi2DeSerializeFMUstate");
    if (!FMUstate || !serializedState || size != sizeof(sb_state)) {
        sb_log(s, fmi2Error, "fmi2DeSerializeFMUstate: expected %zu bytes, got %zu", sizeof(sb_state), size);
        return fmi2Error;
    }
    memcpy(&tmp, serializedState, sizeof tmp);
    if (!sb_state_ok(&tmp)) {
        sb_log(s, fmi2Error, "fmi2DeSerializeFMUstate: not a state of this FMU (different model or version)");
        return fmi2Error;
    }
    sb_state *st = (sb_state *)*FMUstate;
    if (!st) {
        st = (sb_state *)calloc(1, sizeof(sb_state));
        if (!st) return fmi2Error;
    }
    *st = tmp;
    *FMUstate = st;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    sb_log((sb_inst *)c, fmi2Error, "fmi2GetDirectionalDerivative: not provided");
    return fmi2Error;
}

/* -- model exchange: not supported (co-simulation only) -- */
static fmi2Status sb_no_me(fmi2Component c, const char *fn) {
    sb_log((sb_inst *)c, fmi2Error, "%s: this FMU supports co-simulation only", fn);
    return fmi2Error;
}
fmi2Status fmi2EnterEventMode(fmi2Component c) { return sb_no_me(c, "fmi2EnterEventMode"); }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    (void)info; return sb_no_me(c, "fmi2NewDiscreteStates");
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return sb_no_me(c, "fmi2EnterContinuousTimeMode"); }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSet, fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    (void)noSet; (void)enterEventMode; (void)terminateSimulation;
    return sb_no_me(c, "fmi2CompletedIntegratorStep");
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) { (void)time; return sb_no_me(c, "fmi2SetTime"); }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x; (void)nx; return sb_no_me(c, "fmi2SetContinuousStates");
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives; (void)nx; return sb_no_me(c, "fmi2GetDerivatives");
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators; (void)ni; return sb_no_me(c, "fmi2GetEventIndicators");
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x; (void)nx; return sb_no_me(c, "fmi2GetContinuousStates");
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal; (void)nx; return sb_no_me(c, "fmi2GetNominalsOfContinuousStates");
}

/* -- co-simulation -- */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    if (nvr == 0) return fmi2OK;
    sb_log((sb_inst *)c, fmi2Error,
           "fmi2SetRealInputDerivatives: inputs are held over a step (canInterpolateInputs=false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    if (nvr == 0) return fmi2OK;
    sb_log((sb_inst *)c, fmi2Error, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder=0)");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    sb_inst *s = (sb_inst *)c;
    int64_t n;
    (void)noSetFMUStatePriorToCurrentPoint;
    SB_CHECK(s, "fmi2DoStep");
    if (s->mode != M_STEP) {
        sb_log(s, fmi2Error, "fmi2DoStep: call fmi2ExitInitializationMode first");
        return fmi2Error;
    }
    if (!sb_ticks_of(communicationStepSize, &n)) {
        sb_log(s, fmi2Error, "fmi2DoStep: communication step size %.17g s is not a non-negative integer multiple of "
               "the diagram step dt = %.17g s (this FMU has a fixed internal step)", communicationStepSize, SB_DT);
        return fmi2Error;
    }
    const double now = (double)s->m.tick * SB_DT;
    if (!(fabs(currentCommunicationPoint / SB_DT - (double)s->m.tick) <= 1e-3)) {
        sb_log(s, fmi2Error, "fmi2DoStep: currentCommunicationPoint %.17g s does not match the FMU's time %.17g s "
               "(tick %lld of dt = %.17g s)", currentCommunicationPoint, now, (long long)s->m.tick, SB_DT);
        return fmi2Error;
    }
    if (sb_advance(&s->m, n)) return sb_fail(s, "fmi2DoStep");
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    sb_log((sb_inst *)c, fmi2Error, "fmi2CancelStep: doStep never returns fmi2Pending");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *value) {
    (void)c; (void)k; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *value) {
    sb_inst *s = (sb_inst *)c;
    SB_CHECK(s, "fmi2GetRealStatus");
    if (k == fmi2LastSuccessfulTime && value) {
        *value = (double)s->m.tick * SB_DT;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *value) {
    (void)c; (void)k; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *value) {
    sb_inst *s = (sb_inst *)c;
    SB_CHECK(s, "fmi2GetBooleanStatus");
    if (k == fmi2Terminated && value) {
        *value = fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *value) {
    (void)c; (void)k; (void)value;
    return fmi2Discard;
}
"""
