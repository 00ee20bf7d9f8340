/* A linear state-space plant as one FMI 3 FMU with model exchange and co-simulation, written for
   the harness's tests of FMI 3 array variables and structural parameters (tests/test_fmi3_arrays.py;
   its model descriptions come from tests/c_test_models.py):

       der(x) = A x + B u,   y = C x + D u,   d_true = (A - A0) x + (B - B0) u,   x(t0) = x0

   u (m), y (r), x, der(x), x0 and d_true (n) are arrays, A (n x n), B (n x m), C (r x n),
   D (r x m), A0 and B0 array parameters, flattened row-major as FMI 3 does; their sizes are
   the structural parameters m, n, r (UInt64, 1 .. MAX_DIM), settable in configuration mode
   only. After a size changed every array parameter is zero. Co-simulation integrates with
   SUBSTEPS classical RK4 steps per doStep, the input held.

   The same library serves a scalar twin: value reference 1000 v + k + 1 is element k
   (0-based, flattened) of array variable v as a scalar of its own.

   Everything read from the host is checked (pointers, value references, counts, finite
   values, sizes, the mode); a refusal logs why and returns fmi3Error. The functions this
   FMU does not offer are appended at build time (examples/c_robot_plant.py: refusing_functions). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi3Functions.h"

#define MAX_DIM 8
#define SUBSTEPS 4
#define ELEMENT_BASE 1000u

enum { V_TIME, V_M, V_N, V_R, V_A, V_B, V_C, V_D, V_X0, V_A0, V_B0, V_U, V_Y, V_X, V_DX, V_DT, N_VARS };
typedef enum { INSTANTIATED, CONFIGURATION, INITIALIZATION, EVENT, CONTINUOUS, STEP, TERMINATED } Mode;

typedef struct {
    size_t m, n, r;
    double time;
    double A[MAX_DIM * MAX_DIM], B[MAX_DIM * MAX_DIM], C[MAX_DIM * MAX_DIM], D[MAX_DIM * MAX_DIM];
    double A0[MAX_DIM * MAX_DIM], B0[MAX_DIM * MAX_DIM];
    double x0[MAX_DIM], u[MAX_DIM], y[MAX_DIM], x[MAX_DIM], dx[MAX_DIM], dt[MAX_DIM];
    Mode mode;
    int cs;
    fmi3LogMessageCallback log;
    fmi3InstanceEnvironment env;
    char name[64];
} Plant;

static void fail(Plant *s, const char *text) {
    if (s->log) s->log(s->env, fmi3Error, "logStatusError", text);
}

/* the default model: a mass-spring-damper, m = 1, n = 2, r = 2, C = I */
static void defaults(Plant *s) {
    static const double a[4] = {0.0, 1.0, -1.0, -0.5}, b[2] = {0.0, 1.0}, c[4] = {1.0, 0.0, 0.0, 1.0};
    s->m = 1; s->n = 2; s->r = 2;
    memset(s->A, 0, sizeof(s->A)); memset(s->B, 0, sizeof(s->B)); memset(s->C, 0, sizeof(s->C));
    memset(s->D, 0, sizeof(s->D)); memset(s->A0, 0, sizeof(s->A0)); memset(s->B0, 0, sizeof(s->B0));
    memset(s->x0, 0, sizeof(s->x0)); memset(s->u, 0, sizeof(s->u)); memset(s->x, 0, sizeof(s->x));
    memcpy(s->A, a, sizeof(a)); memcpy(s->A0, a, sizeof(a));
    memcpy(s->B, b, sizeof(b)); memcpy(s->B0, b, sizeof(b)); memcpy(s->C, c, sizeof(c));
    s->time = 0.0;
    s->mode = INSTANTIATED;
}

static size_t size_of(const Plant *s, unsigned v) {
    switch (v) {
    case V_A: case V_A0: return s->n * s->n;
    case V_B: case V_B0: return s->n * s->m;
    case V_C: return s->r * s->n;
    case V_D: return s->r * s->m;
    case V_U: return s->m;
    case V_Y: return s->r;
    case V_X0: case V_X: case V_DX: case V_DT: return s->n;
    case V_TIME: return 1;
    default: return 0;
    }
}

static double *storage(Plant *s, unsigned v) {
    switch (v) {
    case V_A: return s->A;  case V_B: return s->B;  case V_C: return s->C;  case V_D: return s->D;
    case V_A0: return s->A0; case V_B0: return s->B0; case V_X0: return s->x0; case V_U: return s->u;
    case V_Y: return s->y;  case V_X: return s->x;  case V_DX: return s->dx; case V_DT: return s->dt;
    case V_TIME: return &s->time;
    default: return NULL;
    }
}

/* dx = A x + B u at the state xs */
static void derivatives(const Plant *s, const double *xs, double *out) {
    size_t i, j;
    for (i = 0; i < s->n; i++) {
        double v = 0.0;
        for (j = 0; j < s->n; j++) v += s->A[i * s->n + j] * xs[j];
        for (j = 0; j < s->m; j++) v += s->B[i * s->m + j] * s->u[j];
        out[i] = v;
    }
}

/* the calculated variables from the state, inputs and parameters */
static void update(Plant *s) {
    size_t i, j;
    if (s->mode == INSTANTIATED || s->mode == INITIALIZATION) memcpy(s->x, s->x0, sizeof(s->x));
    derivatives(s, s->x, s->dx);
    for (i = 0; i < s->r; i++) {
        double v = 0.0;
        for (j = 0; j < s->n; j++) v += s->C[i * s->n + j] * s->x[j];
        for (j = 0; j < s->m; j++) v += s->D[i * s->m + j] * s->u[j];
        s->y[i] = v;
    }
    for (i = 0; i < s->n; i++) {
        double v = 0.0;
        for (j = 0; j < s->n; j++) v += (s->A[i * s->n + j] - s->A0[i * s->n + j]) * s->x[j];
        for (j = 0; j < s->m; j++) v += (s->B[i * s->m + j] - s->B0[i * s->m + j]) * s->u[j];
        s->dt[i] = v;
    }
}

static int is_parameter(unsigned v) { return v >= V_A && v <= V_B0; }

/* one value reference: the variable v, its first element and its number of values; 0 when unknown */
static int decode(const Plant *s, fmi3ValueReference vr, unsigned *v, size_t *first, size_t *count) {
    if (vr < N_VARS) {
        if (vr == V_M || vr == V_N || vr == V_R) return 0;   /* UInt64, not Float64 */
        *v = vr; *first = 0; *count = size_of(s, vr);
        return 1;
    }
    if (vr > ELEMENT_BASE && vr / ELEMENT_BASE < N_VARS && vr / ELEMENT_BASE >= V_A) {
        *v = vr / ELEMENT_BASE;
        *first = vr % ELEMENT_BASE - 1;
        *count = 1;
        return vr % ELEMENT_BASE >= 1 && *first < size_of(s, *v);
    }
    return 0;
}

static const char *refusal_to_set(const Plant *s, unsigned v) {
    if (v == V_U) return s->mode == CONFIGURATION || s->mode == TERMINATED ? "the input u cannot be set in this mode" : NULL;
    if (is_parameter(v)) return s->mode == INSTANTIATED || s->mode == INITIALIZATION ? NULL :
        "a parameter can be set only before initialization ends";
    return "only the input u and the parameters A, B, C, D, x0, A0, B0 can be set";
}

static fmi3Status access(Plant *s, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                         const fmi3Float64 given[], size_t nValues) {
    char text[160];
    size_t i, k, total = 0, first, count;
    unsigned v;
    if (!s) return fmi3Error;
    if ((nvr && !vr) || (nValues && !values && !given)) { fail(s, "got a NULL array, expected value references and values"); return fmi3Error; }
    for (i = 0; i < nvr; i++) {   /* check everything before anything is written */
        if (!decode(s, vr[i], &v, &first, &count)) {
            snprintf(text, sizeof text, "value reference %u: got an unknown Float64 variable or element", (unsigned) vr[i]);
            fail(s, text); return fmi3Error;
        }
        if (given) {
            const char *why = refusal_to_set(s, v);
            if (why) { snprintf(text, sizeof text, "value reference %u: %s", (unsigned) vr[i], why); fail(s, text); return fmi3Error; }
            for (k = 0; k < count && total + k < nValues; k++)
                if (!isfinite(given[total + k])) { fail(s, "got a non-finite value, expected finite values"); return fmi3Error; }
        }
        total += count;
    }
    if (total != nValues) {
        snprintf(text, sizeof text, "got nValues = %lu, expected %lu (the sizes of the variables given)",
                 (unsigned long) nValues, (unsigned long) total);
        fail(s, text); return fmi3Error;
    }
    if (!given) update(s);
    total = 0;
    for (i = 0; i < nvr; i++) {
        decode(s, vr[i], &v, &first, &count);
        if (given) memcpy(storage(s, v) + first, given + total, count * sizeof(double));
        else memcpy(values + total, storage(s, v) + first, count * sizeof(double));
        total += count;
    }
    return fmi3OK;
}

/* --- FMI 3 --- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    return instance ? fmi3OK : fmi3Error;
}

static fmi3Instance instantiate(fmi3String name, fmi3InstanceEnvironment env, fmi3LogMessageCallback log, int cs) {
    Plant *s = (Plant *) calloc(1, sizeof(Plant));
    if (!s) return NULL;
    s->log = log; s->env = env; s->cs = cs;
    strncpy(s->name, name ? name : "plant", sizeof(s->name) - 1);
    defaults(s);
    return s;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    return instantiate(instanceName, instanceEnvironment, logMessage, 0);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    if (eventModeUsed) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "event mode is not supported");
        return NULL;
    }
    return instantiate(instanceName, instanceEnvironment, logMessage, 1);
}

void fmi3FreeInstance(fmi3Instance instance) { free(instance); }

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    Plant *s = (Plant *) instance;
    if (!s) return fmi3Error;
    if (s->mode != INSTANTIATED) { fail(s, "configuration mode can be entered only after instantiation"); return fmi3Error; }
    s->mode = CONFIGURATION;
    return fmi3OK;
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    Plant *s = (Plant *) instance;
    if (!s) return fmi3Error;
    if (s->mode != CONFIGURATION) { fail(s, "not in configuration mode"); return fmi3Error; }
    s->mode = INSTANTIATED;
    return fmi3OK;
}

fmi3Status fmi3GetUInt64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 values[],
                         size_t nValues) {
    Plant *s = (Plant *) instance;
    size_t i;
    if (!s) return fmi3Error;
    if ((nvr && (!vr || !values)) || nValues != nvr) { fail(s, "GetUInt64: got NULL arrays or nValues != nvr"); return fmi3Error; }
    for (i = 0; i < nvr; i++) {
        if (vr[i] == V_M) values[i] = s->m;
        else if (vr[i] == V_N) values[i] = s->n;
        else if (vr[i] == V_R) values[i] = s->r;
        else { fail(s, "GetUInt64: got a value reference other than m (1), n (2), r (3)"); return fmi3Error; }
    }
    return fmi3OK;
}

fmi3Status fmi3SetUInt64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3UInt64 values[],
                         size_t nValues) {
    Plant *s = (Plant *) instance;
    char text[160];
    size_t i, *target;
    int changed = 0;
    if (!s) return fmi3Error;
    if ((nvr && (!vr || !values)) || nValues != nvr) { fail(s, "SetUInt64: got NULL arrays or nValues != nvr"); return fmi3Error; }
    if (s->mode != CONFIGURATION) { fail(s, "the structural parameters m, n, r can be set in configuration mode only"); return fmi3Error; }
    for (i = 0; i < nvr; i++) {
        if (vr[i] < V_M || vr[i] > V_R) { fail(s, "SetUInt64: got a value reference other than m (1), n (2), r (3)"); return fmi3Error; }
        if (values[i] < 1 || values[i] > MAX_DIM) {
            snprintf(text, sizeof text, "structural parameter %c: got %llu, expected 1 .. %d", "?mnr"[vr[i]],
                     (unsigned long long) values[i], MAX_DIM);
            fail(s, text); return fmi3Error;
        }
    }
    for (i = 0; i < nvr; i++) {
        target = vr[i] == V_M ? &s->m : vr[i] == V_N ? &s->n : &s->r;
        changed |= *target != (size_t) values[i];
        *target = (size_t) values[i];
    }
    if (changed) {   /* the defaults fit the default sizes only */
        memset(s->A, 0, sizeof(s->A)); memset(s->B, 0, sizeof(s->B)); memset(s->C, 0, sizeof(s->C));
        memset(s->D, 0, sizeof(s->D)); memset(s->A0, 0, sizeof(s->A0)); memset(s->B0, 0, sizeof(s->B0));
        memset(s->x0, 0, sizeof(s->x0)); memset(s->u, 0, sizeof(s->u));
    }
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues) {
    return access((Plant *) instance, vr, nvr, values, NULL, nValues);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    return access((Plant *) instance, vr, nvr, NULL, values, nValues);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    Plant *s = (Plant *) instance;
    if (!s) return fmi3Error;
    if (s->mode != INSTANTIATED || !isfinite(startTime)) { fail(s, "EnterInitializationMode: got another mode or a non-finite start time"); return fmi3Error; }
    s->time = startTime;
    s->mode = INITIALIZATION;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Plant *s = (Plant *) instance;
    if (!s) return fmi3Error;
    if (s->mode != INITIALIZATION) { fail(s, "not in initialization mode"); return fmi3Error; }
    update(s);   /* x = x0 */
    s->mode = s->cs ? STEP : EVENT;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    Plant *s = (Plant *) instance;
    if (!s || s->cs) return fmi3Error;
    s->mode = EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    Plant *s = (Plant *) instance;
    if (!s) return fmi3Error;
    s->mode = TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    Plant *s = (Plant *) instance;
    if (!s) return fmi3Error;
    defaults(s);
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    Plant *s = (Plant *) instance;
    if (!s || s->mode != EVENT || !discreteStatesNeedUpdate || !terminateSimulation ||
        !nominalsOfContinuousStatesChanged || !valuesOfContinuousStatesChanged || !nextEventTimeDefined ||
        !nextEventTime) return fmi3Error;
    *discreteStatesNeedUpdate = *terminateSimulation = *nominalsOfContinuousStatesChanged = fmi3False;
    *valuesOfContinuousStatesChanged = *nextEventTimeDefined = fmi3False;
    *nextEventTime = 0.0;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    Plant *s = (Plant *) instance;
    if (!s || s->mode != EVENT) return fmi3Error;
    s->mode = CONTINUOUS;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    if (!instance || !enterEventMode || !terminateSimulation) return fmi3Error;
    *enterEventMode = *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    Plant *s = (Plant *) instance;
    if (!s || !isfinite(time)) return fmi3Error;
    s->time = time;
    return fmi3OK;
}

static fmi3Status check_states(Plant *s, const void *array, size_t nx) {
    char text[120];
    if (!s) return fmi3Error;
    if ((!array && nx) || nx != s->n) {
        snprintf(text, sizeof text, "got %lu continuous states, expected n = %lu", (unsigned long) nx, (unsigned long) s->n);
        fail(s, text); return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    Plant *s = (Plant *) instance;
    size_t i;
    if (check_states(s, x, nx) != fmi3OK) return fmi3Error;
    for (i = 0; i < nx; i++) if (!isfinite(x[i])) { fail(s, "got a non-finite state"); return fmi3Error; }
    memcpy(s->x, x, nx * sizeof(double));
    return fmi3OK;
}

/* the states (derivatives = 0) or their derivatives (1) into out */
static fmi3Status copy_out(Plant *s, fmi3Float64 out[], size_t nx, int derivatives) {
    if (check_states(s, out, nx) != fmi3OK) return fmi3Error;
    update(s);
    memcpy(out, derivatives ? s->dx : s->x, nx * sizeof(double));
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    return copy_out((Plant *) instance, x, nx, 0);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[], size_t nx) {
    return copy_out((Plant *) instance, dx, nx, 1);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nx) {
    Plant *s = (Plant *) instance;
    size_t i;
    if (check_states(s, nominals, nx) != fmi3OK) return fmi3Error;
    for (i = 0; i < nx; i++) nominals[i] = 1.0;
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nz) {
    return instance && nz == 0 ? fmi3OK : fmi3Error;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nz) {
    if (!instance || !nz) return fmi3Error;
    *nz = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nx) {
    if (!instance || !nx) return fmi3Error;
    *nx = ((Plant *) instance)->n;
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    Plant *s = (Plant *) instance;
    double k1[MAX_DIM], k2[MAX_DIM], k3[MAX_DIM], k4[MAX_DIM], xs[MAX_DIM], dt;
    size_t i, j, n;
    if (!s || !s->cs) return fmi3Error;
    if (s->mode != STEP || !(h > 0.0) || !isfinite(h) || !isfinite(t) || !eventHandlingNeeded ||
        !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        fail(s, "DoStep: got another mode, a step that is not finite and > 0, or NULL flags");
        return fmi3Error;
    }
    n = s->n;
    dt = h / SUBSTEPS;
    for (j = 0; j < SUBSTEPS; j++) {
        derivatives(s, s->x, k1);
        for (i = 0; i < n; i++) xs[i] = s->x[i] + 0.5 * dt * k1[i];
        derivatives(s, xs, k2);
        for (i = 0; i < n; i++) xs[i] = s->x[i] + 0.5 * dt * k2[i];
        derivatives(s, xs, k3);
        for (i = 0; i < n; i++) xs[i] = s->x[i] + dt * k3[i];
        derivatives(s, xs, k4);
        for (i = 0; i < n; i++) s->x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    s->time = t + h;
    *eventHandlingNeeded = *terminateSimulation = *earlyReturn = fmi3False;
    *lastSuccessfulTime = s->time;
    return fmi3OK;
}
