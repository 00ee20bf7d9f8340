/* Every FMI 2 co-simulation function of a native FMU, around the model's hooks (fmi_glue.h).
 *
 * No global state: every instance owns its model state. Messages go to the host's logger as
 * a "%s" argument, never as the format; errors are logged even with loggingOn = false.
 *
 *  - fmi2ExitInitializationMode validates through the model; a refusal is logged at error
 *    status and the call returns fmi2OK, every later doStep being refused (fmi2Discard) with
 *    that reason until fmi2Reset (the Python FMUs' policy: libcosim aborts on a failed
 *    initialization);
 *  - fmi2DoStep: after fmi2Terminate and before a successful initialization fmi2Error; a step
 *    the model refuses or fails fmi2Discard; a step taken with a warning fmi2OK (as the Python
 *    FMI 2 FMUs);
 *  - fmi2Terminated (fmi2GetBooleanStatus) is true while the slave cannot go on as it is:
 *    after a refused initialization, and after a doStep that did not return fmi2OK until one
 *    does (with false, fmpy's simulate_fmu retries a discarded step with the same inputs
 *    forever);
 *  - FMU state: a copy of the model's state (glue_common.c); restoring one clears the
 *    terminate and the refused-step flags.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "glue_common.h"


typedef struct {
    void* state;               /* the model's */
    fmi2CallbackFunctions cb;
    char* name;
    int logging;
    int terminated;            /* fmi2Terminate called: doStep is an error until fmi2Reset */
    int step_refused;          /* the last doStep did not return fmi2OK: fmi2Terminated reads it */
} instance_t;

static const char* const KINDS[4] = {"Real", "Integer", "Boolean", "String"};

static void glue_log(void* ctx, int level, const char* text) {
    instance_t* c = (instance_t*)ctx;
    if (!c->cb.logger || (level < 2 && !c->logging)) return;
    fmi2Status st = level == 2 ? fmi2Error : level == 1 ? fmi2Warning : fmi2OK;
    c->cb.logger(c->cb.componentEnvironment, c->name, st,
                 level == 2 ? "logStatusError" : level == 1 ? "logStatusWarning" : "logAll", "%s", text);
}

#define CALL(fn) {glue_log, c, fn, KINDS}
#define INSTANCE(comp, fail) instance_t* c = (instance_t*)(comp); if (!c) return fail

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    (void)n; (void)cats;
    INSTANCE(comp, fmi2Error);
    c->logging = on ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions* functions, fmi2Boolean visible, fmi2Boolean logging) {
    (void)resources; (void)visible;
    if (type != fmi2CoSimulation || (guid && FG_GUID[0] && strcmp(guid, FG_GUID) != 0)) {
        if (functions && functions->logger) {
            const char* why = type == fmi2CoSimulation ? "fmi2Instantiate: got a GUID that is not this FMU's (a model "
                "description of another build?)" : "fmi2Instantiate: got model exchange, expected co-simulation (the "
                "only interface of this FMU)";
            functions->logger(functions->componentEnvironment, name ? name : "", fmi2Error, "logStatusError", "%s",
                              why);
        }
        return NULL;
    }
    instance_t* c = (instance_t*)calloc(1, sizeof(instance_t));
    if (!c) return NULL;
    if (!fgi_create(&c->state, &c->name, name)) { free(c); return NULL; }
    if (functions) c->cb = *functions;
    c->logging = logging ? 1 : 0;
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    instance_t* c = (instance_t*)comp;
    if (!c) return;
    free(c->state);
    free(c->name);
    free(c);
}

/* --- initialization, termination ------------------------------------------------------- */
fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    (void)tol_defined; (void)tol; (void)stop_defined; (void)stop;
    INSTANCE(comp, fmi2Error);
    fg_call_t call = CALL("fmi2SetupExperiment");
    return fg_start(c->state, start, &call) ? fmi2Error : fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) { return comp ? fmi2OK : fmi2Error; }

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    INSTANCE(comp, fmi2Error);
    fg_call_t call = CALL("fmi2ExitInitializationMode");
    fgi_exit_initialization(c->state, &call);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    INSTANCE(comp, fmi2Error);
    fg_call_t call = CALL("fmi2Terminate");
    fg_terminate(c->state, &call);
    c->terminated = 1;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    INSTANCE(comp, fmi2Error);
    fg_reset(c->state);
    c->terminated = c->step_refused = 0;
    return fmi2OK;
}

/* --- variables: the model's accessors ---------------------------------------------------- */
#define ACCESS(NAME, T, HOOK)                                                                     \
    fmi2Status NAME(fmi2Component comp, const fmi2ValueReference vr[], size_t n, T value[]) {     \
        INSTANCE(comp, fmi2Error);                                                                \
        fg_call_t call = CALL(#NAME);                                                             \
        if (!fgi_arrays_given(n, vr, value, &call)) return fmi2Error;                                 \
        return HOOK(c->state, vr, n, value, &call) ? fmi2Error : fmi2OK;                          \
    }
ACCESS(fmi2GetReal, fmi2Real, fg_get_float64)
ACCESS(fmi2SetReal, const fmi2Real, fg_set_float64)
ACCESS(fmi2GetInteger, fmi2Integer, fg_get_int32)
ACCESS(fmi2SetInteger, const fmi2Integer, fg_set_int32)
ACCESS(fmi2GetBoolean, fmi2Boolean, fg_get_boolean)
ACCESS(fmi2SetBoolean, const fmi2Boolean, fg_set_boolean)
ACCESS(fmi2GetString, fmi2String, fg_get_string)
ACCESS(fmi2SetString, const fmi2String, fg_set_string)

/* --- FMU state ----------------------------------------------------------------------------- */
fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate* state) {
    INSTANCE(comp, fmi2Error);
    fg_call_t call = CALL("fmi2GetFMUstate");
    if (!state) return fmi2Error;
    return fgi_state_get(state, c->state, &call) ? fmi2Error : fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state) {
    INSTANCE(comp, fmi2Error);
    fg_call_t call = CALL("fmi2SetFMUstate");
    if (fgi_state_set(c->state, state, &call)) return fmi2Error;
    c->terminated = c->step_refused = 0;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate* state) {
    (void)comp;
    if (state && *state) { free(*state); *state = NULL; }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t* size) {
    (void)state;
    if (!comp || !size) return fmi2Error;
    *size = fgi_serialized_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    INSTANCE(comp, fmi2Error);
    fg_call_t call = CALL("fmi2SerializeFMUstate");
    return fgi_state_serialize(state, (unsigned char*)bytes, size, &call) ? fmi2Error : fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte bytes[], size_t size, fmi2FMUstate* state) {
    INSTANCE(comp, fmi2Error);
    fg_call_t call = CALL("fmi2DeSerializeFMUstate");
    if (!state) return fmi2Error;
    return fgi_state_deserialize(c->state, (const unsigned char*)bytes, size, state, &call) ? fmi2Error : fmi2OK;
}

/* --- co-simulation ---------------------------------------------------------------------- */
fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)no_prior;
    INSTANCE(comp, fmi2Error);
    fg_call_t call = CALL("fmi2DoStep");
    int outcome = fgi_do_step(c->state, c->terminated, t, h, &call);
    fmi2Status st = outcome == FGI_STEP_ERROR ? fmi2Error
                    : outcome == FG_STEP_OK || outcome == FG_STEP_WARNING ? fmi2OK : fmi2Discard;
    c->step_refused = st != fmi2OK;
    return st;
}

fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }

static fmi2Status not_provided(fmi2Component comp, const char* what) {
    INSTANCE(comp, fmi2Error);
    glue_log(c, 2, what);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return not_provided(c, "fmi2GetDirectionalDerivative: not provided by this FMU");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    return not_provided(c, "fmi2SetRealInputDerivatives: not provided (canInterpolateInputs = false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    return not_provided(c, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder = 0)");
}

/* --- status: the last successful time and fmi2Terminated ------------------------------- */
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* value) {
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real* value) {
    INSTANCE(comp, fmi2Error);
    if (!value) return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = fg_time(c->state);
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* value) {
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean* value) {
    INSTANCE(comp, fmi2Error);
    if (!value) return fmi2Error;
    if (s != fmi2Terminated) return fmi2Discard;
    *value = (fg_init_refusal(c->state) || c->step_refused) ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* value) {
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}
