"""The robot scenario's plant written in C as a **model-exchange** FMU, FMI 2 or FMI 3, as
OpenModelica, Dymola and many other exporters deliver plants: the FMU computes the
derivatives, the importer (here the harness, :mod:`rise_cbf.harness.engines.model_exchange`)
integrates them.

Model (``plants/models/robot.py``): continuous states p = (p1, p2), p_dot = v + w(p),
w = (wind_1 sin p2, wind_2 cos p1). Variables: inputs ``v1``, ``v2``; outputs ``p1``,
``p2`` (the states themselves) and ``d_true[1..2]`` (= w(p)); parameters ``x0[1]``,
``x0[2]`` (the initial state), ``wind_1``, ``wind_2``; locals ``der(p1)``, ``der(p2)``;
FMI 3 adds the independent variable ``time``. The ModelStructure declares the outputs, the
derivatives and the initial unknowns with their dependencies; the FMU passes
``fmpy validate``.

The C code does not check its inputs: a non-finite input gives non-finite derivatives,
which the importer has to catch (the harness does, naming ``fmi2GetDerivatives`` /
``fmi3GetContinuousStateDerivatives``). It has no events and declares that it needs no
``CompletedIntegratorStep``; ``events=True`` (``--events``) builds a variant with a time, a
state and a step event, for testing importers:

* time event: from ``t_gust`` on the wind is doubled (the event iteration announces
  ``nextEventTime = t_gust``);
* state event: event indicator p1 - ``p1_kick`` (FMI 3: the local variable ``z``); when it
  changes sign, the event iteration makes p2 jump by ``kick``;
* step event: ``CompletedIntegratorStep`` asks for event mode when p2 has crossed
  ``p2_kick``; the event iteration then makes p1 jump by ``kick``.

All three are off by default (at 1e300). The model part of the C source is one text for
both versions (:data:`C_MODEL`); each version adds its header part and its API
(:data:`C_FMI2`, :data:`C_FMI3`; the functions a model-exchange plant does not offer, FMU
state, directional derivatives and, in FMI 3, co-simulation, scheduled execution and clocks,
are generated from the version's ``fmi<N>FunctionTypes.h`` and refuse with an error status:
:func:`c_robot_plant.refusing_functions`).

Build it (needs gcc; the FMI headers come with fmpy)::

    python examples/c_robot_plant_me.py OUT_DIR [--fmi 3] [--events]

and run the robot scenario with it (the harness integrates it with RK4, 4 substeps)::

    rise-cbf run --system scenarios/descriptions/robot.py --plant OUT_DIR/CRobotPlantME2.fmu --stop-time 10
"""
from __future__ import annotations

import subprocess
import sys
import uuid
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # beside c_robot_plant.py, when run as a script
from c_robot_plant import compile_fmu, refusing_functions  # noqa: E402

#: FMI versions built, and the model name of each (``Events`` is appended for the variant).
NAMES = {2: "CRobotPlantME2", 3: "CRobotPlantME3"}
X0, WIND = (-3.0, 1.5), (0.3, 0.2)
#: (name, value reference, causality, variability, initial, start, derivative of (name) or None,
#: description). Every variable is a Real (FMI 3: Float64).
VARIABLES = (
    ("v1", 0, "input", "continuous", None, 0.0, None, "commanded velocity, x (m/s)"),
    ("v2", 1, "input", "continuous", None, 0.0, None, "commanded velocity, y (m/s)"),
    ("p1", 2, "output", "continuous", "calculated", None, None, "position x, continuous state (m)"),
    ("p2", 3, "output", "continuous", "calculated", None, None, "position y, continuous state (m)"),
    ("der(p1)", 4, "local", "continuous", "calculated", None, "p1", "dp1/dt = v1 + wind_1 sin(p2)"),
    ("der(p2)", 5, "local", "continuous", "calculated", None, "p2", "dp2/dt = v2 + wind_2 cos(p1)"),
    ("d_true[1]", 6, "output", "continuous", "calculated", None, None, "wind, x: wind_1 sin(p2) (m/s)"),
    ("d_true[2]", 7, "output", "continuous", "calculated", None, None, "wind, y: wind_2 cos(p1) (m/s)"),
    ("x0[1]", 8, "parameter", "fixed", "exact", X0[0], None, "initial p1 (m)"),
    ("x0[2]", 9, "parameter", "fixed", "exact", X0[1], None, "initial p2 (m)"),
    ("wind_1", 10, "parameter", "fixed", "exact", WIND[0], None, "wind amplitude along x (m/s)"),
    ("wind_2", 11, "parameter", "fixed", "exact", WIND[1], None, "wind amplitude along y (m/s)"),
)
#: The variant with events (``events=True``) has these parameters too (all off by default).
EVENT_VARIABLES = (
    ("t_gust", 12, "parameter", "fixed", "exact", 1e300, None,
     "time event: from t_gust on the wind is doubled (s; default never)"),
    ("p1_kick", 13, "parameter", "fixed", "exact", 1e300, None,
     "state event (event indicator p1 - p1_kick): when p1 crosses it, p2 jumps by kick (m)"),
    ("p2_kick", 14, "parameter", "fixed", "exact", 1e300, None,
     "step event (CompletedIntegratorStep): when p2 crosses it, p1 jumps by kick (m)"),
    ("kick", 15, "parameter", "fixed", "exact", 0.01, None, "size of the state jumps (m)"),
)
#: FMI 3 only: the independent variable, and the event indicator's variable (with events).
TIME_VARIABLE = ("time", 17, "independent", "continuous", None, None, None, "simulation time (s)")
INDICATOR_VARIABLE = ("z", 16, "local", "continuous", "calculated", None, None, "event indicator p1 - p1_kick (m)")
#: ModelStructure: (unknown, dependencies) per list.
OUTPUTS = (("p1", ("p1",)), ("p2", ("p2",)), ("d_true[1]", ("p2",)), ("d_true[2]", ("p1",)))
DERIVATIVES = (("der(p1)", ("v1", "p2")), ("der(p2)", ("v2", "p1")))
INITIAL_UNKNOWNS = (("p1", ("x0[1]",)), ("p2", ("x0[2]",)),
                    ("der(p1)", ("v1", "x0[2]", "wind_1")), ("der(p2)", ("v2", "x0[1]", "wind_2")),
                    ("d_true[1]", ("x0[2]", "wind_1")), ("d_true[2]", ("x0[1]", "wind_2")))
EVENT_INDICATORS = (("z", ("p1",)),)

#: The model, the same for both versions. The version's header part defines FMI_VERSION,
#: VR (the value-reference type), Host (how the FMU reaches the host's logger) and
#: host_error(); the version's API part calls the plant_* functions.
C_MODEL = r"""
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* value references (all Real / Float64): 0 v1, 1 v2, 2 p1, 3 p2, 4 der(p1), 5 der(p2), 6 d_true[1],
   7 d_true[2], 8 x0[1], 9 x0[2], 10 wind_1, 11 wind_2; EVENTS: 12 t_gust, 13 p1_kick, 14 p2_kick,
   15 kick (parameters) and, in FMI 3, 16 z (the event indicator p1 - p1_kick); FMI 3: 17 time */
#define EVENTS %(events)d
#define N_STATES 2
#define N_INDICATORS (EVENTS ? 1 : 0)
enum { V1, V2, P1, P2, DP1, DP2, D1, D2, X01, X02, W1, W2, T_GUST, P1_KICK, P2_KICK, KICK, Z1, TIME, N_VALUES };
typedef enum { INSTANTIATED, INITIALIZATION, EVENT, CONTINUOUS, TERMINATED } Mode;

typedef struct {
    double r[N_VALUES];
    int gust;       /* EVENTS: the wind is doubled from t_gust on (a time event) */
    int above_1;    /* EVENTS: p1 > p1_kick at the last event (state event, indicator p1 - p1_kick) */
    int above_2;    /* EVENTS: p2 > p2_kick at the last event or completed step (a step event) */
    Mode mode;
    Host host;
    char name[64];
} Plant;

static void log_error(Plant *s, const char *text) { host_error(&s->host, s->name, text); }

/* whether this build declares the value reference (every access checks it) */
static int declared(VR vr) {
    if (vr < T_GUST) return 1;
    if (vr <= KICK) return EVENTS;
    if (vr == Z1) return EVENTS && FMI_VERSION == 3;
    return vr == TIME && FMI_VERSION == 3;
}

/* the calculated variables from the states, inputs and parameters */
static void update(Plant *s) {
    double *r = s->r;
    double g;
    if (s->mode == INSTANTIATED || s->mode == INITIALIZATION) {
        r[P1] = r[X01]; r[P2] = r[X02];
        s->gust = EVENTS && r[TIME] >= r[T_GUST];
    }
    g = s->gust ? 2.0 : 1.0;
    r[D1] = g * r[W1] * sin(r[P2]);
    r[D2] = g * r[W2] * cos(r[P1]);
    r[DP1] = r[V1] + g * r[W1] * sin(r[P2]);
    r[DP2] = r[V2] + g * r[W2] * cos(r[P1]);
    r[Z1] = r[P1] - r[P1_KICK];
}

/* EVENTS: the discrete part, evaluated in event mode; returns whether a state jumped */
static int discrete_update(Plant *s) {
    int jumped = 0, above;
    if (!EVENTS) return 0;
    if (!s->gust && s->r[TIME] >= s->r[T_GUST]) s->gust = 1;
    above = s->r[P1] > s->r[P1_KICK];
    if (above != s->above_1) { s->above_1 = above; s->r[P2] += s->r[KICK]; jumped = 1; }
    above = s->r[P2] > s->r[P2_KICK];
    if (above != s->above_2) { s->above_2 = above; s->r[P1] += s->r[KICK]; jumped = 1; }
    return jumped;
}

static void defaults(Plant *s) {
    memset(s->r, 0, sizeof(s->r));
    s->r[X01] = %(x01)r; s->r[X02] = %(x02)r; s->r[W1] = %(w1)r; s->r[W2] = %(w2)r;
    s->r[T_GUST] = 1e300; s->r[P1_KICK] = 1e300; s->r[P2_KICK] = 1e300; s->r[KICK] = 0.01;
    s->gust = s->above_1 = s->above_2 = 0;
    s->mode = INSTANTIATED;
    update(s);
}

static Plant *plant_new(const char *name, const Host *host) {
    Plant *s = (Plant*) calloc(1, sizeof(Plant));
    if (!s) return NULL;
    s->host = *host;
    strncpy(s->name, name ? name : "plant", sizeof(s->name) - 1);
    defaults(s);
    return s;
}

/* each plant_* function that can fail returns 0, or -1 after logging why */
static int plant_exit_initialization(Plant *s) {
    if (!isfinite(s->r[X01]) || !isfinite(s->r[X02]) || !isfinite(s->r[W1]) || !isfinite(s->r[W2])) {
        log_error(s, "invalid parameter: x0[1], x0[2], wind_1 and wind_2 must be finite");
        return -1;
    }
    update(s);          /* p = x0 */
    s->mode = EVENT;
    s->above_1 = s->r[P1] > s->r[P1_KICK];
    s->above_2 = s->r[P2] > s->r[P2_KICK];
    update(s);
    return 0;
}

static int plant_get(Plant *s, const VR vr[], size_t n, double v[], const char *unknown) {
    size_t i;
    update(s);
    for (i = 0; i < n; i++) {
        if (!declared(vr[i])) { log_error(s, unknown); return -1; }
        v[i] = s->r[vr[i]];
    }
    return 0;
}

static int plant_set(Plant *s, const VR vr[], size_t n, const double v[], const char *not_settable,
                     const char *fixed) {
    size_t i;
    for (i = 0; i < n; i++) {
        if (!declared(vr[i]) || (vr[i] >= P1 && vr[i] <= D2) || vr[i] == Z1 || vr[i] == TIME) {
            log_error(s, not_settable);
            return -1;
        }
        if (vr[i] >= X01 && s->mode != INSTANTIATED && s->mode != INITIALIZATION) {
            log_error(s, fixed);
            return -1;
        }
    }
    for (i = 0; i < n; i++) s->r[vr[i]] = v[i];
    return 0;
}

/* one update of the event iteration: whether a state jumped, and the next time event */
static int plant_update_discrete(Plant *s, int *next_time_defined, double *next_time) {
    int jumped = discrete_update(s);
    update(s);
    *next_time_defined = EVENTS && !s->gust && s->r[T_GUST] < 1e299;
    *next_time = *next_time_defined ? s->r[T_GUST] : 0.0;
    return jumped;
}

/* the step event: p2 crossed p2_kick since the last event */
static int plant_step_event(const Plant *s) { return EVENTS && (s->r[P2] > s->r[P2_KICK]) != s->above_2; }

static int plant_set_states(Plant *s, const double x[], size_t nx, const char *wrong_size) {
    if (nx != N_STATES) { log_error(s, wrong_size); return -1; }
    s->r[P1] = x[0]; s->r[P2] = x[1];
    return 0;
}

static int plant_get_states(Plant *s, double x[], size_t nx, const char *wrong_size) {
    if (nx != N_STATES) { log_error(s, wrong_size); return -1; }
    update(s);
    x[0] = s->r[P1]; x[1] = s->r[P2];
    return 0;
}

static int plant_get_derivatives(Plant *s, double dx[], size_t nx, const char *wrong_size) {
    if (nx != N_STATES) { log_error(s, wrong_size); return -1; }
    update(s);
    dx[0] = s->r[DP1]; dx[1] = s->r[DP2];
    return 0;
}

static int plant_get_indicators(Plant *s, double z[], size_t nz, const char *wrong_size) {
    if (nz != N_INDICATORS) { log_error(s, wrong_size); return -1; }
    update(s);
    if (nz) z[0] = s->r[Z1];
    return 0;
}

static void plant_nominals(double x_nominal[], size_t nx) {
    size_t i;
    for (i = 0; i < nx; i++) x_nominal[i] = 1.0;
}
"""

C_FMI2_HEADER = r"""
#include "fmi2Functions.h"
#define FMI_VERSION 2
typedef fmi2ValueReference VR;
typedef struct { fmi2CallbackFunctions cb; } Host;
static void host_error(const Host *h, const char *name, const char *text) {
    if (h->cb.logger) h->cb.logger(h->cb.componentEnvironment, name, fmi2Error, "logStatusError", text);
}
"""

C_FMI2 = r"""
#define STATUS(ok) ((ok) == 0 ? fmi2OK : fmi2Error)
const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions* cb, fmi2Boolean visible, fmi2Boolean logging) {
    Host host;
    if (type != fmi2ModelExchange || !guid || strcmp(guid, "%(guid)s") != 0 || !cb) return NULL;
    host.cb = *cb;
    return plant_new(name, &host);
}

void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    ((Plant*) c)->r[TIME] = start;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { ((Plant*) c)->mode = INITIALIZATION; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return STATUS(plant_exit_initialization((Plant*) c)); }
fmi2Status fmi2Terminate(fmi2Component c) { ((Plant*) c)->mode = TERMINATED; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { defaults((Plant*) c); return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    return STATUS(plant_get((Plant*) c, vr, n, v, "fmi2GetReal: unknown value reference"));
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    return STATUS(plant_set((Plant*) c, vr, n, v, "fmi2SetReal: not an input or parameter",
                            "fmi2SetReal: the parameters are fixed after initialization"));
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    return n ? fmi2Error : fmi2OK;
}

/* model exchange */
fmi2Status fmi2EnterEventMode(fmi2Component c) { ((Plant*) c)->mode = EVENT; return fmi2OK; }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo* info) {
    int defined;
    double next;
    int jumped = plant_update_discrete((Plant*) c, &defined, &next);
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = jumped ? fmi2True : fmi2False;
    info->nextEventTimeDefined = defined ? fmi2True : fmi2False;
    info->nextEventTime = next;
    return fmi2OK;
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { ((Plant*) c)->mode = CONTINUOUS; return fmi2OK; }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean no_prior, fmi2Boolean* enter_event,
                                       fmi2Boolean* terminate) {
    *enter_event = plant_step_event((Plant*) c) ? fmi2True : fmi2False;
    *terminate = fmi2False;
    return fmi2OK;
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { ((Plant*) c)->r[TIME] = t; return fmi2OK; }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    return STATUS(plant_set_states((Plant*) c, x, nx, "fmi2SetContinuousStates: expected 2 states"));
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    return STATUS(plant_get_derivatives((Plant*) c, dx, nx, "fmi2GetDerivatives: expected 2 states"));
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    return STATUS(plant_get_indicators((Plant*) c, z, nz, "fmi2GetEventIndicators: wrong number of indicators"));
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    return STATUS(plant_get_states((Plant*) c, x, nx, "fmi2GetContinuousStates: expected 2 states"));
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    plant_nominals(x_nominal, nx);
    return fmi2OK;
}
"""

C_FMI3_HEADER = r"""
#include "fmi3Functions.h"
#define FMI_VERSION 3
typedef fmi3ValueReference VR;
typedef struct { fmi3InstanceEnvironment env; fmi3LogMessageCallback log; } Host;
static void host_error(const Host *h, const char *name, const char *text) {
    (void) name;
    if (h->log) h->log(h->env, fmi3Error, "logStatusError", text);
}
"""

C_FMI3 = r"""
#define STATUS(ok) ((ok) == 0 ? fmi3OK : fmi3Error)
const char* fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    Host host;
    if (!instantiationToken || strcmp(instantiationToken, "%(guid)s") != 0) return NULL;
    host.env = instanceEnvironment;
    host.log = logMessage;
    return plant_new(instanceName, &host);
}
void fmi3FreeInstance(fmi3Instance instance) { free(instance); }
fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    Plant *s = (Plant*) instance;
    s->r[TIME] = startTime;
    s->mode = INITIALIZATION;
    return fmi3OK;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    return STATUS(plant_exit_initialization((Plant*) instance));
}
fmi3Status fmi3EnterEventMode(fmi3Instance instance) { ((Plant*) instance)->mode = EVENT; return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance instance) { ((Plant*) instance)->mode = TERMINATED; return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance instance) { defaults((Plant*) instance); return fmi3OK; }

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    Plant *s = (Plant*) instance;
    if (nValues != nValueReferences) { log_error(s, "fmi3GetFloat64: expected one value per reference"); return fmi3Error; }
    return STATUS(plant_get(s, valueReferences, nValueReferences, values, "fmi3GetFloat64: unknown value reference"));
}
fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    Plant *s = (Plant*) instance;
    if (nValues != nValueReferences) { log_error(s, "fmi3SetFloat64: expected one value per reference"); return fmi3Error; }
    return STATUS(plant_set(s, valueReferences, nValueReferences, values, "fmi3SetFloat64: not an input or parameter",
                            "fmi3SetFloat64: the parameters are fixed after initialization"));
}

/* model exchange */
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate,
                                    fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged,
                                    fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined,
                                    fmi3Float64* nextEventTime) {
    int defined;
    double next;
    int jumped = plant_update_discrete((Plant*) instance, &defined, &next);
    *discreteStatesNeedUpdate = fmi3False;
    *terminateSimulation = fmi3False;
    *nominalsOfContinuousStatesChanged = fmi3False;
    *valuesOfContinuousStatesChanged = jumped ? fmi3True : fmi3False;
    *nextEventTimeDefined = defined ? fmi3True : fmi3False;
    *nextEventTime = next;
    return fmi3OK;
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { ((Plant*) instance)->mode = CONTINUOUS; return fmi3OK; }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation) {
    *enterEventMode = plant_step_event((Plant*) instance) ? fmi3True : fmi3False;
    *terminateSimulation = fmi3False;
    return fmi3OK;
}
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) { ((Plant*) instance)->r[TIME] = time; return fmi3OK; }
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    return STATUS(plant_set_states((Plant*) instance, continuousStates, nContinuousStates,
                                   "fmi3SetContinuousStates: expected 2 states"));
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    return STATUS(plant_get_derivatives((Plant*) instance, derivatives, nContinuousStates,
                                        "fmi3GetContinuousStateDerivatives: expected 2 states"));
}
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    return STATUS(plant_get_indicators((Plant*) instance, eventIndicators, nEventIndicators,
                                       "fmi3GetEventIndicators: wrong number of indicators"));
}
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    return STATUS(plant_get_states((Plant*) instance, continuousStates, nContinuousStates,
                                   "fmi3GetContinuousStates: expected 2 states"));
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    plant_nominals(nominals, nContinuousStates);
    return fmi3OK;
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t* nEventIndicators) {
    *nEventIndicators = N_INDICATORS;
    return fmi3OK;
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t* nContinuousStates) {
    *nContinuousStates = N_STATES;
    return fmi3OK;
}
"""

def variables(fmi_version: int, events: bool) -> tuple:
    """The variables of the build, in the model description's order."""
    rows = VARIABLES + (EVENT_VARIABLES if events else ())
    if fmi_version == 3:
        rows = (TIME_VARIABLE,) + rows + ((INDICATOR_VARIABLE,) if events else ())
    return rows


def _document(fmi_version: int, name: str, identity: str, model_exchange: str, variables_xml, structure: str) -> str:
    """The model description around its variables (lines) and its ModelStructure's content;
    ``identity``: the guid or instantiation token (and FMI 2's numberOfEventIndicators),
    ``model_exchange``: attributes of the ModelExchange element beyond the identifier."""
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="{fmi_version}.0" '
            f'modelName="{name}" {identity} generationTool="rise-cbf-fmu tests (C, gcc)" '
            f'variableNamingConvention="structured">\n'
            f'  <ModelExchange modelIdentifier="{name}"{model_exchange}/>\n'
            f'  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.001"/>\n  <ModelVariables>\n'
            + "\n".join(variables_xml) + "\n  </ModelVariables>\n  <ModelStructure>\n" + structure
            + "  </ModelStructure>\n</fmiModelDescription>\n")


def _fmi2_model_description(guid: str, name: str, events: bool) -> str:
    rows = variables(2, events)
    index = {row[0]: i + 1 for i, row in enumerate(rows)}  # FMI 2 refers to variables by 1-based index

    def unknowns(tag, entries, extra=()):
        def deps(names):
            return " ".join(str(index[d]) for d in sorted(set(names), key=index.get))
        cells = "".join(f'<Unknown index="{index[unknown]}" dependencies="'
                        f'{deps(names + (() if unknown in ("p1", "p2") else tuple(extra)))}"/>'
                        for unknown, names in entries)
        return f"    <{tag}>{cells}</{tag}>\n"

    xml = []
    for var_name, ref, causality, variability, initial, start, derivative_of, text in rows:
        attrs = f' initial="{initial}"' if initial else ""
        real = (f' start="{float(start)!r}"' if start is not None else "") + \
               (f' derivative="{index[derivative_of]}"' if derivative_of else "")
        xml.append(f'    <ScalarVariable name="{var_name}" valueReference="{ref}" description="{text}" '
                   f'causality="{causality}" variability="{variability}"{attrs}><Real{real}/></ScalarVariable>')
    # with events the FMU needs fmi2CompletedIntegratorStep (its step event), and the
    # initial derivatives and wind depend on t_gust (doubled when t_gust <= start time)
    not_needed = "" if events else ' completedIntegratorStepNotNeeded="true"'
    return _document(2, name, f'guid="{guid}" numberOfEventIndicators="{1 if events else 0}"', not_needed, xml,
                     unknowns("Outputs", OUTPUTS) + unknowns("Derivatives", DERIVATIVES)
                     + unknowns("InitialUnknowns", INITIAL_UNKNOWNS, ("t_gust",) if events else ()))


def _fmi3_model_description(token: str, name: str, events: bool) -> str:
    rows = variables(3, events)
    vr = {row[0]: row[1] for row in rows}  # FMI 3 refers to variables by value reference

    def unknowns(tag, entries, extra=()):
        def deps(names):
            return " ".join(str(vr[d]) for d in sorted(set(names), key=vr.get))
        return "".join(f'    <{tag} valueReference="{vr[unknown]}" dependencies="'
                       f'{deps(names + (() if unknown in ("p1", "p2") else tuple(extra)))}"/>\n'
                       for unknown, names in entries)

    xml = []
    for var_name, ref, causality, variability, initial, start, derivative_of, text in rows:
        attrs = (f' initial="{initial}"' if initial else "") + \
                (f' start="{float(start)!r}"' if start is not None else "") + \
                (f' derivative="{vr[derivative_of]}"' if derivative_of else "")
        xml.append(f'    <Float64 name="{var_name}" valueReference="{ref}" description="{text}" '
                   f'causality="{causality}" variability="{variability}"{attrs}/>')
    needed = ' needsCompletedIntegratorStep="true"' if events else ""
    indicators = unknowns("EventIndicator", EVENT_INDICATORS) if events else ""
    return _document(3, name, f'instantiationToken="{token}"', needed, xml,
                     unknowns("Output", OUTPUTS) + unknowns("ContinuousStateDerivative", DERIVATIVES)
                     + unknowns("InitialUnknown", INITIAL_UNKNOWNS, ("t_gust",) if events else ()) + indicators)


def model_name(fmi_version: int, events: bool = False) -> str:
    """The model name (and model identifier, library and file name) of a build."""
    if fmi_version not in NAMES:
        raise ValueError(f"fmi_version: got {fmi_version!r}, expected one of {', '.join(map(str, NAMES))}")
    return NAMES[fmi_version] + ("Events" if events else "")


def c_source(fmi_version: int, guid: str, events: bool = False) -> str:
    """The FMU's C source: the version's header part, :data:`C_MODEL`, the version's API."""
    model_name(fmi_version)
    values = {"guid": guid, "x01": X0[0], "x02": X0[1], "w1": WIND[0], "w2": WIND[1], "events": int(bool(events))}
    header, api = (C_FMI2_HEADER, C_FMI2) if fmi_version == 2 else (C_FMI3_HEADER, C_FMI3)
    source = header + C_MODEL % values + api % values
    return source + refusing_functions(source, fmi_version)


def build_c_robot_plant_me(out_dir: Path, fmi_version: int = 2, compiler: str = "gcc", events: bool = False) -> Path:
    """Generate, compile (``compiler``, against fmpy's FMI headers) and zip the model-exchange
    C plant into ``out_dir``; returns the ``.fmu`` path.

    Parameters
    ----------
    out_dir : Path
    fmi_version : {2, 3}
        ``CRobotPlantME2`` (FMI 2.0) or ``CRobotPlantME3`` (FMI 3.0).
    compiler : str
    events : bool
        Build ``<name>Events`` instead: the same model with a time event (``t_gust``: the
        wind doubles), a state event (event indicator p1 - ``p1_kick``: p2 jumps by
        ``kick``) and a step event (``CompletedIntegratorStep`` when p2 crosses ``p2_kick``:
        p1 jumps by ``kick``), all off by default; for testing importers.
    """
    name = model_name(fmi_version, events)
    guid = "{" + str(uuid.uuid4()) + "}"
    describe = _fmi2_model_description if fmi_version == 2 else _fmi3_model_description
    # -ffp-contract=off: no fused multiply-add, the derivatives are the Python model's IEEE operations
    return compile_fmu(Path(out_dir), name, c_source(fmi_version, guid, events), describe(guid, name, events),
                       compiler, flags=("-ffp-contract=off", "-Wno-unused-parameter",
                                        "-Werror=implicit-function-declaration"),
                       platform="linux64" if fmi_version == 2 else "x86_64-linux")


def main(argv=None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python examples/c_robot_plant_me.py",
                                     description="Build the robot plant as a C model-exchange FMU (FMI 2 or 3).")
    parser.add_argument("out", help="output folder")
    parser.add_argument("--fmi", type=int, choices=sorted(NAMES), default=2, help="FMI version (default 2)")
    parser.add_argument("--compiler", default="gcc")
    parser.add_argument("--events", action="store_true", help="build the variant with time, state and step events")
    args = parser.parse_args(argv)
    try:
        print(build_c_robot_plant_me(Path(args.out), args.fmi, args.compiler, args.events))
    except (RuntimeError, subprocess.CalledProcessError) as err:
        print(f"c_robot_plant_me: {getattr(err, 'stderr', None) or err}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
