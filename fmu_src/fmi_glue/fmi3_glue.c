/* Every FMI 3 function of a native co-simulation FMU, around the model's hooks (fmi_glue.h).
 *
 * Co-simulation only: no event mode, no intermediate updates, no model exchange or scheduled
 * execution; every function of those, of the variable types no model has, of clocks and of
 * configuration mode is exported and returns fmi3Error with a log message. No global state:
 * every instance owns its model state. Errors are logged even with loggingOn = false.
 *
 *  - fmi3ExitInitializationMode validates through the model; a refusal is logged at error
 *    status and the call returns fmi3OK, every later doStep being refused (fmi3Discard) with
 *    that reason until fmi3Reset (the Python FMUs' policy: libcosim aborts on a failed
 *    initialization);
 *  - fmi3DoStep: after fmi3Terminate and before a successful initialization fmi3Error; a step
 *    the model refuses fmi3Discard (lastSuccessfulTime = t), one it takes but fails
 *    fmi3Discard (t + h), one taken with a warning fmi3Warning;
 *  - every get and set takes one value per value reference (every variable is a scalar);
 *  - FMU state: a copy of the model's state (glue_common.c); restoring one clears the
 *    terminate flag.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "glue_common.h"


typedef struct {
    void* state;               /* the model's */
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger;
    char* name;
    int logging;
    int terminated;            /* fmi3Terminate called: doStep is an error until fmi3Reset or a restored state */
} instance_t;

static const char* const KINDS[4] = {"Float64", "Int32", "Boolean", "String"};

static void glue_log(void* ctx, int level, const char* text) {
    instance_t* c = (instance_t*)ctx;
    if (!c->logger || (level < 2 && !c->logging)) return;
    fmi3Status st = level == 2 ? fmi3Error : level == 1 ? fmi3Warning : fmi3OK;
    c->logger(c->env, st, level == 2 ? "logStatusError" : level == 1 ? "logStatusWarning" : "logAll", text);
}

#define CALL(fn) {glue_log, c, fn, KINDS}
#define INSTANCE(inst, fail) instance_t* c = (instance_t*)(inst); if (!c) return fail

static fmi3Status unsupported(fmi3Instance inst, const char* fn) {
    INSTANCE(inst, fmi3Error);
    char text[256];
    snprintf(text, sizeof text, "%s: not provided by this FMU (co-simulation without event mode)", fn);
    glue_log(c, 2, text);
    return fmi3Error;
}

/* --- instantiation, logging ------------------------------------------------------------ */
const char* fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance inst, fmi3Boolean on, size_t n, const fmi3String cats[]) {
    (void)n; (void)cats;
    INSTANCE(inst, fmi3Error);
    c->logging = on ? 1 : 0;
    return fmi3OK;
}

static void refuse_instance(fmi3InstanceEnvironment env, fmi3LogMessageCallback log, const char* fn, const char* why,
                            const char* note) {
    char text[512];
    snprintf(text, sizeof text, "%s: %s%s", fn, why, note);
    if (log) log(env, fmi3Error, "logStatusError", text);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String res, fmi3Boolean visible,
                                          fmi3Boolean logging, fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    (void)name; (void)token; (void)res; (void)visible; (void)logging;
    refuse_instance(env, log, "fmi3InstantiateModelExchange", "this FMU is co-simulation only",
                    fg_model.model_exchange_note);
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String res,
                                               fmi3Boolean visible, fmi3Boolean logging,
                                               fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                               fmi3ClockUpdateCallback cu, fmi3LockPreemptionCallback lp,
                                               fmi3UnlockPreemptionCallback up) {
    (void)name; (void)token; (void)res; (void)visible; (void)logging; (void)cu; (void)lp; (void)up;
    refuse_instance(env, log, "fmi3InstantiateScheduledExecution", "this FMU is co-simulation only", "");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String res, fmi3Boolean visible,
                                         fmi3Boolean logging, fmi3Boolean event_mode, fmi3Boolean early_return,
                                         const fmi3ValueReference required[], size_t n_required,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback update) {
    (void)res; (void)visible; (void)early_return; (void)required; (void)n_required; (void)update;
    if (token && FG_GUID[0] && strcmp(token, FG_GUID) != 0) {
        refuse_instance(env, log, "fmi3InstantiateCoSimulation", "got an instantiation token that is not this FMU's "
                        "(a model description of another build?)", "");
        return NULL;
    }
    if (event_mode) {
        refuse_instance(env, log, "fmi3InstantiateCoSimulation", "event mode requested, expected eventModeUsed = false "
                        "(this FMU has no events)", "");
        return NULL;
    }
    instance_t* c = (instance_t*)calloc(1, sizeof(instance_t));
    if (!c) return NULL;
    if (!fgi_create(&c->state, &c->name, name)) { free(c); return NULL; }
    c->env = env;
    c->logger = log;
    c->logging = logging ? 1 : 0;
    return c;
}

void fmi3FreeInstance(fmi3Instance inst) {
    instance_t* c = (instance_t*)inst;
    if (!c) return;
    free(c->state);
    free(c->name);
    free(c);
}

/* --- initialization, termination ------------------------------------------------------- */
fmi3Status fmi3EnterInitializationMode(fmi3Instance inst, fmi3Boolean tol_defined, fmi3Float64 tol,
                                       fmi3Float64 start, fmi3Boolean stop_defined, fmi3Float64 stop) {
    (void)tol_defined; (void)tol; (void)stop_defined; (void)stop;
    INSTANCE(inst, fmi3Error);
    fg_call_t call = CALL("fmi3EnterInitializationMode");
    return fg_start(c->state, start, &call) ? fmi3Error : fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance inst) {
    INSTANCE(inst, fmi3Error);
    fg_call_t call = CALL("fmi3ExitInitializationMode");
    fgi_exit_initialization(c->state, &call);
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance inst) { return unsupported(inst, "fmi3EnterEventMode"); }

fmi3Status fmi3Terminate(fmi3Instance inst) {
    INSTANCE(inst, fmi3Error);
    fg_call_t call = CALL("fmi3Terminate");
    fg_terminate(c->state, &call);
    c->terminated = 1;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance inst) {
    INSTANCE(inst, fmi3Error);
    fg_reset(c->state);
    c->terminated = 0;
    return fmi3OK;
}

/* --- variables: the model's accessors, one value per value reference --------------------- */
static int counts_ok(size_t n, size_t nv, const void* vr, const void* values, const fg_call_t* call) {
    if (nv != n) {
        fg_logf(call, 2, "%s: got %zu values for %zu value references, expected one value each (every variable of "
                "this FMU is a scalar)", call->fn, nv, n);
        return 0;
    }
    return fgi_arrays_given(n, vr, values, call);
}

#define ACCESS(NAME, T, HOOK)                                                                              \
    fmi3Status NAME(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, T values[], size_t nv) { \
        INSTANCE(inst, fmi3Error);                                                                         \
        fg_call_t call = CALL(#NAME);                                                                      \
        if (!counts_ok(n, nv, vr, values, &call)) return fmi3Error;                                        \
        return HOOK(c->state, vr, n, values, &call) ? fmi3Error : fmi3OK;                                  \
    }
ACCESS(fmi3GetFloat64, fmi3Float64, fg_get_float64)
ACCESS(fmi3SetFloat64, const fmi3Float64, fg_set_float64)
ACCESS(fmi3GetInt32, fmi3Int32, fg_get_int32)
ACCESS(fmi3SetInt32, const fmi3Int32, fg_set_int32)
ACCESS(fmi3GetString, fmi3String, fg_get_string)
ACCESS(fmi3SetString, const fmi3String, fg_set_string)

/* fmi3Boolean is a bool, the hooks' an int: one value at a time */
fmi3Status fmi3GetBoolean(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, fmi3Boolean values[],
                          size_t nv) {
    INSTANCE(inst, fmi3Error);
    fg_call_t call = CALL("fmi3GetBoolean");
    if (!counts_ok(n, nv, vr, values, &call)) return fmi3Error;
    for (size_t i = 0; i < n; i++) {
        int value;
        if (fg_get_boolean(c->state, &vr[i], 1, &value, &call)) return fmi3Error;
        values[i] = value ? fmi3True : fmi3False;
    }
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, const fmi3Boolean values[],
                          size_t nv) {
    INSTANCE(inst, fmi3Error);
    fg_call_t call = CALL("fmi3SetBoolean");
    if (!counts_ok(n, nv, vr, values, &call)) return fmi3Error;
    for (size_t i = 0; i < n; i++) {
        int value = values[i] ? 1 : 0;
        if (fg_set_boolean(c->state, &vr[i], 1, &value, &call)) return fmi3Error;
    }
    return fmi3OK;
}

/* the variable types no model has */
#define UNSUPPORTED_GET(NAME, T) \
    fmi3Status NAME(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, T values[], size_t nv) { \
        (void)vr; (void)n; (void)values; (void)nv; return unsupported(inst, #NAME " (no variable of this type)"); }
#define UNSUPPORTED_SET(NAME, T) \
    fmi3Status NAME(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, const T values[], size_t nv) { \
        (void)vr; (void)n; (void)values; (void)nv; return unsupported(inst, #NAME " (no variable of this type)"); }
UNSUPPORTED_GET(fmi3GetFloat32, fmi3Float32)
UNSUPPORTED_GET(fmi3GetInt8, fmi3Int8)
UNSUPPORTED_GET(fmi3GetUInt8, fmi3UInt8)
UNSUPPORTED_GET(fmi3GetInt16, fmi3Int16)
UNSUPPORTED_GET(fmi3GetUInt16, fmi3UInt16)
UNSUPPORTED_GET(fmi3GetUInt32, fmi3UInt32)
UNSUPPORTED_GET(fmi3GetInt64, fmi3Int64)
UNSUPPORTED_GET(fmi3GetUInt64, fmi3UInt64)
UNSUPPORTED_SET(fmi3SetFloat32, fmi3Float32)
UNSUPPORTED_SET(fmi3SetInt8, fmi3Int8)
UNSUPPORTED_SET(fmi3SetUInt8, fmi3UInt8)
UNSUPPORTED_SET(fmi3SetInt16, fmi3Int16)
UNSUPPORTED_SET(fmi3SetUInt16, fmi3UInt16)
UNSUPPORTED_SET(fmi3SetUInt32, fmi3UInt32)
UNSUPPORTED_SET(fmi3SetInt64, fmi3Int64)
UNSUPPORTED_SET(fmi3SetUInt64, fmi3UInt64)

fmi3Status fmi3GetBinary(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, size_t sizes[],
                         fmi3Binary values[], size_t nv) {
    (void)vr; (void)n; (void)sizes; (void)values; (void)nv;
    return unsupported(inst, "fmi3GetBinary (no variable of this type)");
}
fmi3Status fmi3SetBinary(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, const size_t sizes[],
                         const fmi3Binary values[], size_t nv) {
    (void)vr; (void)n; (void)sizes; (void)values; (void)nv;
    return unsupported(inst, "fmi3SetBinary (no variable of this type)");
}
fmi3Status fmi3GetClock(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, fmi3Clock values[]) {
    (void)vr; (void)n; (void)values; return unsupported(inst, "fmi3GetClock");
}
fmi3Status fmi3SetClock(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, const fmi3Clock values[]) {
    (void)vr; (void)n; (void)values; return unsupported(inst, "fmi3SetClock");
}
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance inst, fmi3ValueReference vr, size_t* n) {
    (void)vr; (void)n; return unsupported(inst, "fmi3GetNumberOfVariableDependencies");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance inst, fmi3ValueReference dep, size_t ei[],
                                       fmi3ValueReference ind[], size_t ii[], fmi3DependencyKind kinds[], size_t n) {
    (void)dep; (void)ei; (void)ind; (void)ii; (void)kinds; (void)n;
    return unsupported(inst, "fmi3GetVariableDependencies");
}

/* --- FMU state ----------------------------------------------------------------------------- */
fmi3Status fmi3GetFMUState(fmi3Instance inst, fmi3FMUState* state) {
    INSTANCE(inst, fmi3Error);
    fg_call_t call = CALL("fmi3GetFMUState");
    if (!state) return fmi3Error;
    return fgi_state_get(state, c->state, &call) ? fmi3Error : fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance inst, fmi3FMUState state) {
    INSTANCE(inst, fmi3Error);
    fg_call_t call = CALL("fmi3SetFMUState");
    if (fgi_state_set(c->state, state, &call)) return fmi3Error;
    c->terminated = 0;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance inst, fmi3FMUState* state) {
    (void)inst;
    if (state && *state) { free(*state); *state = NULL; }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance inst, fmi3FMUState state, size_t* size) {
    (void)state;
    if (!inst || !size) return fmi3Error;
    *size = fgi_serialized_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance inst, fmi3FMUState state, fmi3Byte bytes[], size_t size) {
    INSTANCE(inst, fmi3Error);
    fg_call_t call = CALL("fmi3SerializeFMUState");
    return fgi_state_serialize(state, bytes, size, &call) ? fmi3Error : fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance inst, const fmi3Byte bytes[], size_t size, fmi3FMUState* state) {
    INSTANCE(inst, fmi3Error);
    fg_call_t call = CALL("fmi3DeserializeFMUState");
    if (!state) return fmi3Error;
    return fgi_state_deserialize(c->state, bytes, size, state, &call) ? fmi3Error : fmi3OK;
}

/* --- co-simulation ---------------------------------------------------------------------- */
fmi3Status fmi3DoStep(fmi3Instance inst, fmi3Float64 t, fmi3Float64 h, fmi3Boolean no_prior,
                      fmi3Boolean* event_needed, fmi3Boolean* terminate, fmi3Boolean* early_return,
                      fmi3Float64* last_successful) {
    (void)no_prior;
    INSTANCE(inst, fmi3Error);
    fg_call_t call = CALL("fmi3DoStep");
    if (event_needed) *event_needed = fmi3False;
    if (terminate) *terminate = fmi3False;
    if (early_return) *early_return = fmi3False;
    if (last_successful) *last_successful = t;
    int outcome = fgi_do_step(c->state, c->terminated, t, h, &call);
    if (outcome == FGI_STEP_ERROR) return fmi3Error;
    if (outcome == FG_STEP_REFUSED) return fmi3Discard;
    if (last_successful) *last_successful = t + h;
    return outcome == FG_STEP_OK ? fmi3OK : outcome == FG_STEP_WARNING ? fmi3Warning : fmi3Discard;
}

fmi3Status fmi3EnterStepMode(fmi3Instance inst) { return inst ? fmi3OK : fmi3Error; }

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance inst, size_t* n) {
    if (!inst || !n) return fmi3Error;
    *n = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance inst, size_t* n) {
    if (!inst || !n) return fmi3Error;
    *n = fg_model.continuous_states;
    return fmi3OK;
}

/* --- derivatives, configuration, clocks, model exchange: not provided -------------- */
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance inst, const fmi3ValueReference u[], size_t nu,
                                        const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[], size_t ns,
                                        fmi3Float64 o[], size_t no) {
    (void)u; (void)nu; (void)k; (void)nk; (void)s; (void)ns; (void)o; (void)no;
    return unsupported(inst, "fmi3GetDirectionalDerivative");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance inst, const fmi3ValueReference u[], size_t nu,
                                    const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[], size_t ns,
                                    fmi3Float64 o[], size_t no) {
    (void)u; (void)nu; (void)k; (void)nk; (void)s; (void)ns; (void)o; (void)no;
    return unsupported(inst, "fmi3GetAdjointDerivative");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance inst) { return unsupported(inst, "fmi3EnterConfigurationMode"); }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance inst) { return unsupported(inst, "fmi3ExitConfigurationMode"); }
fmi3Status fmi3GetIntervalDecimal(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, fmi3Float64 iv[],
                                  fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)iv; (void)q; return unsupported(inst, "fmi3GetIntervalDecimal");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c[],
                                   fmi3UInt64 r[], fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)c; (void)r; (void)q; return unsupported(inst, "fmi3GetIntervalFraction");
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[]) {
    (void)vr; (void)n; (void)s; return unsupported(inst, "fmi3GetShiftDecimal");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c[],
                                fmi3UInt64 r[]) {
    (void)vr; (void)n; (void)c; (void)r; return unsupported(inst, "fmi3GetShiftFraction");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, const fmi3Float64 iv[]) {
    (void)vr; (void)n; (void)iv; return unsupported(inst, "fmi3SetIntervalDecimal");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c[],
                                   const fmi3UInt64 r[]) {
    (void)vr; (void)n; (void)c; (void)r; return unsupported(inst, "fmi3SetIntervalFraction");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, const fmi3Float64 s[]) {
    (void)vr; (void)n; (void)s; return unsupported(inst, "fmi3SetShiftDecimal");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c[],
                                const fmi3UInt64 r[]) {
    (void)vr; (void)n; (void)c; (void)r; return unsupported(inst, "fmi3SetShiftFraction");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance inst) { return unsupported(inst, "fmi3EvaluateDiscreteStates"); }
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance inst, fmi3Boolean* a, fmi3Boolean* b, fmi3Boolean* c,
                                    fmi3Boolean* d, fmi3Boolean* e, fmi3Float64* f) {
    (void)a; (void)b; (void)c; (void)d; (void)e; (void)f;
    return unsupported(inst, "fmi3UpdateDiscreteStates");
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance inst) {
    return unsupported(inst, "fmi3EnterContinuousTimeMode");
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance inst, fmi3Boolean no_set, fmi3Boolean* a, fmi3Boolean* b) {
    (void)no_set; (void)a; (void)b; return unsupported(inst, "fmi3CompletedIntegratorStep");
}
fmi3Status fmi3SetTime(fmi3Instance inst, fmi3Float64 t) { (void)t; return unsupported(inst, "fmi3SetTime"); }
fmi3Status fmi3SetContinuousStates(fmi3Instance inst, const fmi3Float64 x[], size_t n) {
    (void)x; (void)n; return unsupported(inst, "fmi3SetContinuousStates");
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance inst, fmi3Float64 d[], size_t n) {
    (void)d; (void)n; return unsupported(inst, "fmi3GetContinuousStateDerivatives");
}
fmi3Status fmi3GetEventIndicators(fmi3Instance inst, fmi3Float64 e[], size_t n) {
    (void)e; (void)n; return unsupported(inst, "fmi3GetEventIndicators");
}
fmi3Status fmi3GetContinuousStates(fmi3Instance inst, fmi3Float64 x[], size_t n) {
    (void)x; (void)n; return unsupported(inst, "fmi3GetContinuousStates");
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance inst, fmi3Float64 x[], size_t n) {
    (void)x; (void)n; return unsupported(inst, "fmi3GetNominalsOfContinuousStates");
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance inst, const fmi3ValueReference vr[], size_t n,
                                    const fmi3Int32 order[], fmi3Float64 values[], size_t nv) {
    (void)vr; (void)n; (void)order; (void)values; (void)nv;
    return unsupported(inst, "fmi3GetOutputDerivatives");
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance inst, fmi3ValueReference clock, fmi3Float64 t) {
    (void)clock; (void)t; return unsupported(inst, "fmi3ActivateModelPartition");
}
