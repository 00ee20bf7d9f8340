/* A bouncing ball as a model-exchange FMU, FMI 2 or FMI 3 (compile with -DFMI_VERSION=2 or 3), for
   the harness's event tests (tests/test_model_exchange_events.py; its model descriptions come from
   tests/c_test_models.py).

   States h (height, m) and v (velocity, m/s): der(h) = v, der(v) = -g. Event indicator z = h
   (z = 1 when the parameter indicator is 0: the ball is never seen to reach the floor). At an
   event with h <= 0 and v < 0 the ball bounces: h := 0, v := -e v; a bounce slower than
   V_MIN leaves the ball resting on the floor (v = 0, der(v) = 0).
   Value references (Real / Float64): 0 h, 1 der(h), 2 v, 3 der(v), 4 g, 5 e, 6 h0, 7 v0,
   8 indicator; FMI 3 adds 9 time. Every value read from the host is checked; the functions
   the FMU does not offer are appended at build time (examples/c_robot_plant.py: refusing_functions). */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#if FMI_VERSION == 3
#include "fmi3Functions.h"
typedef fmi3ValueReference VR;
typedef fmi3Status Status;
#define OK fmi3OK
#define ERROR fmi3Error
#else
#include "fmi2Functions.h"
typedef fmi2ValueReference VR;
typedef fmi2Status Status;
#define OK fmi2OK
#define ERROR fmi2Error
#endif

#define V_MIN 0.1
enum { H, DH, V, DV, G, E, H0, V0, INDICATOR, TIME, N_VALUES };
typedef enum { INSTANTIATED, INITIALIZATION, EVENT, CONTINUOUS, TERMINATED } Mode;

typedef struct {
    double r[N_VALUES];
    int resting;
    Mode mode;
#if FMI_VERSION == 3
    fmi3LogMessageCallback log;
    fmi3InstanceEnvironment env;
#else
    fmi2CallbackFunctions callbacks;
    char name[64];
#endif
} Ball;

static void fail(Ball *s, const char *text) {
#if FMI_VERSION == 3
    if (s->log) s->log(s->env, fmi3Error, "logStatusError", text);
#else
    if (s->callbacks.logger) s->callbacks.logger(s->callbacks.componentEnvironment, s->name, fmi2Error,
                                                 "logStatusError", "%s", text);
#endif
}

static void defaults(Ball *s) {
    memset(s->r, 0, sizeof(s->r));
    s->r[G] = 9.81; s->r[E] = 0.7; s->r[H0] = 1.0; s->r[INDICATOR] = 1.0;
    s->resting = 0;
    s->mode = INSTANTIATED;
}

static void update(Ball *s) {
    if (s->mode == INSTANTIATED || s->mode == INITIALIZATION) { s->r[H] = s->r[H0]; s->r[V] = s->r[V0]; }
    s->r[DH] = s->r[V];
    s->r[DV] = s->resting ? 0.0 : -s->r[G];
}

static int declared(VR vr) { return vr < (FMI_VERSION == 3 ? TIME + 1 : TIME); }

static Status get_values(Ball *s, const VR vr[], size_t n, double v[]) {
    size_t i;
    if (!s || (n && (!vr || !v))) return ERROR;
    update(s);
    for (i = 0; i < n; i++) {
        if (!declared(vr[i])) { fail(s, "got an unknown value reference"); return ERROR; }
        v[i] = s->r[vr[i]];
    }
    return OK;
}

static Status set_values(Ball *s, const VR vr[], size_t n, const double v[]) {
    size_t i;
    if (!s || (n && (!vr || !v))) return ERROR;
    for (i = 0; i < n; i++) {
        if (!declared(vr[i]) || vr[i] < G || vr[i] == TIME) { fail(s, "only g, e, h0, v0 and indicator can be set"); return ERROR; }
        if (s->mode != INSTANTIATED && s->mode != INITIALIZATION) { fail(s, "parameters are fixed after initialization"); return ERROR; }
        if (!isfinite(v[i])) { fail(s, "got a non-finite value, expected a finite one"); return ERROR; }
    }
    for (i = 0; i < n; i++) s->r[vr[i]] = v[i];
    return OK;
}

/* the event iteration's one update: the bounce */
static void bounce(Ball *s) {
    if (s->r[H] <= 0.0 && s->r[V] < 0.0) {
        s->r[H] = 0.0;
        s->r[V] = -s->r[E] * s->r[V];
        if (s->r[V] < V_MIN) { s->r[V] = 0.0; s->resting = 1; }
    }
}

static Status states(Ball *s, const double *x, size_t nx) {
    if (!s || nx != 2 || !x) { if (s) fail(s, "got a number of states other than 2"); return ERROR; }
    return OK;
}

static Status set_states(Ball *s, const double x[], size_t nx) {
    if (states(s, x, nx) != OK) return ERROR;
    if (!isfinite(x[0]) || !isfinite(x[1])) { fail(s, "got a non-finite state"); return ERROR; }
    s->r[H] = x[0]; s->r[V] = x[1];
    return OK;
}

static Status get_states(Ball *s, double x[], size_t nx) {
    if (states(s, x, nx) != OK) return ERROR;
    update(s);
    x[0] = s->r[H]; x[1] = s->r[V];
    return OK;
}

static Status get_derivatives(Ball *s, double dx[], size_t nx) {
    if (states(s, dx, nx) != OK) return ERROR;
    update(s);
    dx[0] = s->r[DH]; dx[1] = s->r[DV];
    return OK;
}

static Status get_indicators(Ball *s, double z[], size_t nz) {
    if (!s || nz != 1 || !z) return ERROR;
    update(s);
    z[0] = s->r[INDICATOR] != 0.0 ? s->r[H] : 1.0;
    return OK;
}

static Status get_nominals(Ball *s, double x[], size_t nx) {
    if (states(s, x, nx) != OK) return ERROR;
    x[0] = x[1] = 1.0;
    return OK;
}

static Status exit_initialization(Ball *s) {
    if (!s || s->mode != INITIALIZATION) return ERROR;
    update(s);
    s->mode = EVENT;
    return OK;
}

static Status set_time(Ball *s, double t) {
    if (!s || !isfinite(t)) return ERROR;
    s->r[TIME] = t;
    return OK;
}

static Status enter_mode(Ball *s, Mode from, Mode to) {
    if (!s || (from != TERMINATED && s->mode != from)) return ERROR;
    s->mode = to;
    return OK;
}

#if FMI_VERSION == 3

const char *fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) { return c ? fmi3OK : fmi3Error; }

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage) {
    Ball *s = (Ball *) calloc(1, sizeof(Ball));
    if (!s) return NULL;
    s->log = logMessage; s->env = instanceEnvironment;
    defaults(s);
    return s;
}

void fmi3FreeInstance(fmi3Instance c) { free(c); }
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    if (set_time((Ball *) c, startTime) != OK) return fmi3Error;
    return enter_mode((Ball *) c, INSTANTIATED, INITIALIZATION);
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { return exit_initialization((Ball *) c); }
fmi3Status fmi3EnterEventMode(fmi3Instance c) { return enter_mode((Ball *) c, CONTINUOUS, EVENT); }
fmi3Status fmi3Terminate(fmi3Instance c) { return enter_mode((Ball *) c, TERMINATED, TERMINATED); }
fmi3Status fmi3Reset(fmi3Instance c) { if (!c) return fmi3Error; defaults((Ball *) c); return fmi3OK; }
fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[], size_t nValues) {
    if (nValues != nvr) { if (c) fail((Ball *) c, "got nValues != nValueReferences (all variables are scalars)"); return fmi3Error; }
    return get_values((Ball *) c, vr, nvr, values);
}
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 values[], size_t nValues) {
    if (nValues != nvr) { if (c) fail((Ball *) c, "got nValues != nValueReferences (all variables are scalars)"); return fmi3Error; }
    return set_values((Ball *) c, vr, nvr, values);
}
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *needUpdate, fmi3Boolean *terminate,
                                    fmi3Boolean *nominalsChanged, fmi3Boolean *valuesChanged,
                                    fmi3Boolean *timeDefined, fmi3Float64 *nextTime) {
    Ball *s = (Ball *) c;
    double before;
    if (!s || s->mode != EVENT || !needUpdate || !terminate || !nominalsChanged || !valuesChanged || !timeDefined || !nextTime)
        return fmi3Error;
    before = s->r[V];
    bounce(s);
    *needUpdate = *terminate = *nominalsChanged = *timeDefined = fmi3False;
    *valuesChanged = before != s->r[V];
    *nextTime = 0.0;
    return fmi3OK;
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) { return enter_mode((Ball *) c, EVENT, CONTINUOUS); }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSet, fmi3Boolean *enterEventMode, fmi3Boolean *terminate) {
    if (!c || !enterEventMode || !terminate) return fmi3Error;
    *enterEventMode = *terminate = fmi3False;
    return fmi3OK;
}
fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t) { return set_time((Ball *) c, t); }
fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t nx) { return set_states((Ball *) c, x, nx); }
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t nx) { return get_derivatives((Ball *) c, dx, nx); }
fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t nz) { return get_indicators((Ball *) c, z, nz); }
fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) { return get_states((Ball *) c, x, nx); }
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) { return get_nominals((Ball *) c, x, nx); }
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *nz) { if (!c || !nz) return fmi3Error; *nz = 1; return fmi3OK; }
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *nx) { if (!c || !nx) return fmi3Error; *nx = 2; return fmi3OK; }

#else

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return c ? fmi2OK : fmi2Error; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Ball *s;
    if (fmuType != fmi2ModelExchange || !functions) return NULL;
    s = (Ball *) calloc(1, sizeof(Ball));
    if (!s) return NULL;
    s->callbacks = *functions;
    strncpy(s->name, instanceName ? instanceName : "ball", sizeof(s->name) - 1);
    defaults(s);
    return s;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) { return set_time((Ball *) c, startTime); }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return enter_mode((Ball *) c, INSTANTIATED, INITIALIZATION); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return exit_initialization((Ball *) c); }
fmi2Status fmi2EnterEventMode(fmi2Component c) { return enter_mode((Ball *) c, CONTINUOUS, EVENT); }
fmi2Status fmi2Terminate(fmi2Component c) { return enter_mode((Ball *) c, TERMINATED, TERMINATED); }
fmi2Status fmi2Reset(fmi2Component c) { if (!c) return fmi2Error; defaults((Ball *) c); return fmi2OK; }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return get_values((Ball *) c, vr, nvr, value);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return set_values((Ball *) c, vr, nvr, value);
}
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    Ball *s = (Ball *) c;
    double before;
    if (!s || s->mode != EVENT || !info) return fmi2Error;
    before = s->r[V];
    bounce(s);
    info->newDiscreteStatesNeeded = info->terminateSimulation = info->nominalsOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->valuesOfContinuousStatesChanged = before != s->r[V];
    info->nextEventTime = 0.0;
    return fmi2OK;
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return enter_mode((Ball *) c, EVENT, CONTINUOUS); }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSet, fmi2Boolean *enterEventMode, fmi2Boolean *terminate) {
    if (!c || !enterEventMode || !terminate) return fmi2Error;
    *enterEventMode = *terminate = fmi2False;
    return fmi2OK;
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { return set_time((Ball *) c, t); }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) { return set_states((Ball *) c, x, nx); }
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) { return get_derivatives((Ball *) c, dx, nx); }
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) { return get_indicators((Ball *) c, z, nz); }
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) { return get_states((Ball *) c, x, nx); }
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) { return get_nominals((Ball *) c, x, nx); }

#endif
