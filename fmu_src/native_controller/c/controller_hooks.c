/* The native safety filter (filter.c) as a model of the FMI glue (fmu_src/fmi_glue): its hooks.
 *
 * Every variable lives in the store of nc_state_t, indexed by value reference; the parameter
 * policy is the Python FMU's (rise_cbf.rise_cbf_fmu.controller_core, fmi_guard): values set before
 * initialization ends are stored and validated when it ends (nc_initialize), which logs a bad
 * one at error status ("invalid parameter 'beta': got -1.0, expected beta >= 0"), every later
 * doStep being refused with that reason until the instance is reset; afterwards a fixed
 * parameter or a bad tunable value is refused (nc_set_after_init: logged as an error, fault =
 * 3, the next doStep refused once) while the set itself succeeds, as the Python FMU does. A
 * refused doStep changes nothing; a step whose QP was not optimal (slack-relaxed u) is taken
 * with a warning (FMI 3: fmi3Warning, FMI 2: fmi2OK, as the Python FMUs).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi_glue.h"
#include "nc_filter.h"

const fg_model_t fg_model = {sizeof(nc_state_t), {'N', 'C', 'F', 'M', 'U', 'S', 'T', '1'}, 0, ""};

void fg_reset(void* state) { nc_reset((nc_state_t*)state); }

/* fg_state_check: controller_state.c */

double fg_time(const void* state) { return ((const nc_state_t*)state)->time; }

const char* fg_init_refusal(const void* state) {
    const nc_state_t* s = (const nc_state_t*)state;
    return s->init_refused ? s->init_message : NULL;
}

int fg_built(const void* state) { return ((const nc_state_t*)state)->built; }

/* the filter's time is the doStep's; the experiment's start is the time of the outputs after
   initialization (sample_start) */
int fg_start(void* state, double start, const fg_call_t* call) {
    (void)call;
    ((nc_state_t*)state)->time = start;
    return 0;
}

/* the messages of the sample at t0, at info level and named as the Python FMU names them
   (they are not the first step's warnings) */
typedef struct { const fg_call_t* call; double t0; } sample_ctx_t;

static void sample_log(void* ctx, int level, const char* text) {
    (void)level;
    const sample_ctx_t* c = (const sample_ctx_t*)ctx;
    fg_logf(c->call, 0, "the outputs at the start time t0 = %.6g (the step-0 sample, h = %.6g): %s", c->t0,
            NC_SAMPLE_STEP, text);
}

/* The outputs at the start time (rise_cbf.rise_cbf_fmu.controller_core.ControllerCore.sample_start):
   the step-0 sample, doStep(t0, NC_SAMPLE_STEP) from the inputs set now, computed on a copy of
   the state; only its outputs are kept (qp_events stays 0: no step was taken; u is 0 under a
   one-sample delay, as the Python FMU's), so the first
   doStep computes what it computed without the sample. Out of memory, or a refused sample:
   the outputs keep their start values (fault says why a sample was refused). */
static void sample_start(nc_state_t* s, const fg_call_t* call) {
    nc_state_t* twin = (nc_state_t*)malloc(sizeof *twin);
    if (!twin) {
        fg_logf(call, 0, "the outputs at the start time were not computed: out of memory");
        return;
    }
    memcpy(twin, s, sizeof *twin);
    sample_ctx_t ctx = {call, s->time};
    int rc = nc_step(twin, s->time, NC_SAMPLE_STEP, sample_log, &ctx);
    for (int q = 0; q < NC_NVAR; q++) {
        const nc_var_t* v = &NC_VARS[q];
        if (v->causality != 'o' || v->vr == VR_QP_EVENTS) continue;
        if (v->kind == 'r') s->rv[v->vr] = twin->rv[v->vr];
        else if (v->kind == 'i' || v->kind == 'b') s->iv[v->vr] = twin->iv[v->vr];
    }
    /* u at t0 is the input applied over [t0, t0 + h): 0 under a one-sample delay (the filter's
       u_prev before its first step) */
    if (rc != 2 && s->delay) for (int j = 0; j < NC_M; j++) s->rv[VR_U[j]] = 0.0;
    free(twin);
}

void fg_initialize(void* state, const fg_call_t* call) {
    nc_state_t* s = (nc_state_t*)state;
    char err[512];
    if (!nc_initialize(s, err, sizeof err)) {
        sample_start(s, call);
        return;
    }
    fg_logf(call, 2, "invalid %s", err);
    s->init_refused = 1;
    snprintf(s->init_message, sizeof s->init_message, "%s", err);
}

void fg_terminate(void* state, const fg_call_t* call) {
    nc_terminate_messages((nc_state_t*)state, call->log, call->ctx);
}

int fg_step(void* state, double t, double h, const fg_call_t* call) {
    nc_state_t* s = (nc_state_t*)state;
    int rc = nc_step(s, t, h, call->log, call->ctx);
    if (rc == 2) return FG_STEP_REFUSED;
    if (rc == 1) return FG_STEP_FAILED;  /* the QP failed: the previous u held, the step taken */
    return s->iv[VR_QP_STATUS] != NC_QP_OPTIMAL ? FG_STEP_WARNING : FG_STEP_OK;
}

/* --- variables ------------------------------------------------------------------------- */
/* the variable of value reference vr if it has the kind asked for (and, to set it, is not an
   output or the independent variable), else NULL (logged) */
static const nc_var_t* variable(unsigned vr, char kind, int set, const fg_call_t* call) {
    const nc_var_t* v = NULL;
    /* the table is in value-reference order (the Python FMU numbers them 0 .. n-1) */
    if (vr < (unsigned)NC_NVAR && NC_VARS[vr].vr == (int)vr) v = &NC_VARS[vr];
    for (int j = 0; !v && j < NC_NVAR; j++) if (NC_VARS[j].vr == (int)vr) v = &NC_VARS[j];
    if (!v) {
        fg_logf(call, 2, "%s: got value reference %u, expected one of this FMU's", call->fn, vr);
        return NULL;
    }
    if (v->kind != kind) {
        int k = v->kind == 'r' ? 0 : v->kind == 'i' ? 1 : v->kind == 'b' ? 2 : 3;
        fg_logf(call, 2, "%s: variable '%s' (value reference %u) is a %s", call->fn, v->name, vr, call->kinds[k]);
        return NULL;
    }
    if (set && (v->causality == 'o' || (int)vr == NC_VR_TIME)) {
        fg_logf(call, 2, "%s: variable '%s' is %s, it cannot be set", call->fn, v->name,
                v->causality == 'o' ? "an output" : "the independent variable");
        return NULL;
    }
    return v;
}

/* a parameter set after initialization goes through the filter's policy */
static int policy(const nc_state_t* s, const nc_var_t* v) { return v->causality == 'p' && s->built; }

int fg_get_float64(void* state, const unsigned* vr, size_t n, double* values, const fg_call_t* call) {
    nc_state_t* s = (nc_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        unsigned r = vr[i];
        if (r < (unsigned)NC_NVAR && NC_VARS[r].kind == 'r' && NC_VARS[r].vr == (int)r && (int)r != NC_VR_TIME) {
            values[i] = s->rv[r];  /* the hot path: every output read each step */
            continue;
        }
        if (!variable(r, 'r', 0, call)) return 1;
        values[i] = (int)r == NC_VR_TIME ? s->time : s->rv[r];
    }
    return 0;
}

int fg_set_float64(void* state, const unsigned* vr, size_t n, const double* values, const fg_call_t* call) {
    nc_state_t* s = (nc_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        const nc_var_t* v = variable(vr[i], 'r', 1, call);
        if (!v) return 1;
        if (policy(s, v)) nc_set_after_init(s, v->vr, values[i], 0, NULL, call->log, call->ctx);
        else s->rv[vr[i]] = values[i];
    }
    return 0;
}

int fg_get_int32(void* state, const unsigned* vr, size_t n, int* values, const fg_call_t* call) {
    nc_state_t* s = (nc_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        if (!variable(vr[i], 'i', 0, call)) return 1;
        values[i] = s->iv[vr[i]];
    }
    return 0;
}

int fg_set_int32(void* state, const unsigned* vr, size_t n, const int* values, const fg_call_t* call) {
    nc_state_t* s = (nc_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        const nc_var_t* v = variable(vr[i], 'i', 1, call);
        if (!v) return 1;
        if (policy(s, v)) nc_set_after_init(s, v->vr, 0.0, values[i], NULL, call->log, call->ctx);
        else s->iv[vr[i]] = values[i];
    }
    return 0;
}

int fg_get_boolean(void* state, const unsigned* vr, size_t n, int* values, const fg_call_t* call) {
    nc_state_t* s = (nc_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        if (!variable(vr[i], 'b', 0, call)) return 1;
        values[i] = s->iv[vr[i]] ? 1 : 0;
    }
    return 0;
}

int fg_set_boolean(void* state, const unsigned* vr, size_t n, const int* values, const fg_call_t* call) {
    nc_state_t* s = (nc_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        const nc_var_t* v = variable(vr[i], 'b', 1, call);
        if (!v) return 1;
        if (policy(s, v)) nc_set_after_init(s, v->vr, 0.0, values[i] ? 1 : 0, NULL, call->log, call->ctx);
        else s->iv[vr[i]] = values[i] ? 1 : 0;
    }
    return 0;
}

int fg_get_string(void* state, const unsigned* vr, size_t n, const char** values, const fg_call_t* call) {
    nc_state_t* s = (nc_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        if (!variable(vr[i], 's', 0, call)) return 1;
        values[i] = s->sv[vr[i]];
    }
    return 0;
}

int fg_set_string(void* state, const unsigned* vr, size_t n, const char* const* values, const fg_call_t* call) {
    nc_state_t* s = (nc_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        const nc_var_t* v = variable(vr[i], 's', 1, call);
        if (!v) return 1;
        const char* text = values[i] ? values[i] : "";
        if (!fg_string_fits(call, v->name, text, NC_STRLEN)) return 1;
        if (policy(s, v)) nc_set_after_init(s, v->vr, 0.0, 0, text, call->log, call->ctx);
        else snprintf(s->sv[vr[i]], NC_STRLEN, "%s", text);
    }
    return 0;
}
