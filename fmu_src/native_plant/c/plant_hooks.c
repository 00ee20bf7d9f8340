/* A native plant (plant_core.c) as a model of the FMI glue (fmu_src/fmi_glue): its hooks, the
 * FMI face of plants/fmu/fmi2_plant.py and fmi3_plant.py.
 *
 *  - variables: the inputs, the states, d_true[i] = D(t, x, u, p) (and, in FMI 3, the
 *    independent `time` and der(<state>) = F(t, x, u, p)) evaluated at the current values when
 *    read, so that a set input or parameter shows at once, as in the Python FMU; x0[i], the
 *    model parameters, `integrator` (String) and `substeps` (Integer);
 *  - inputs can be set at any time, parameters until initialization ends, nothing else ever;
 *  - the time starts at the experiment's start time, and x0 set before initialization shows in
 *    the states at once: the outputs after initialization (and read in initialization mode) are
 *    x0 and d_true(t0, x0, u), as in the Python FMUs.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmi_glue.h"
#include "plant_core.h"

const fg_model_t fg_model = {sizeof(np_state_t), {'N', 'P', 'F', 'M', 'U', 'S', 'T', '1'}, NP_CONTINUOUS_STATES,
                             " (the Python FMI 3 plant offers model exchange)"};

void fg_reset(void* state) { np_reset((np_state_t*)state); }

void fg_state_check(const void* state, const void* other, fg_check_t* check) {
    (void)state;
    np_state_check((const np_state_t*)other, check);
}

double fg_time(const void* state) { return ((const np_state_t*)state)->t; }

const char* fg_init_refusal(const void* state) {
    const np_state_t* s = (const np_state_t*)state;
    return s->init_refused ? s->init_message : NULL;
}

int fg_built(const void* state) { return ((const np_state_t*)state)->built; }

int fg_start(void* state, double start, const fg_call_t* call) {
    np_state_t* s = (np_state_t*)state;
    if (!isfinite(start)) {
        char v[64];
        pyrepr(start, v, sizeof v);
        fg_logf(call, 2, "%s: got startTime = %s, expected a finite time", call->fn, v);
        return 1;
    }
    s->t = start;
    np_invalidate(s);
    return 0;
}

void fg_initialize(void* state, const fg_call_t* call) { np_initialize((np_state_t*)state, call->log, call->ctx); }

void fg_terminate(void* state, const fg_call_t* call) { (void)state; (void)call; }

int fg_step(void* state, double t, double h, const fg_call_t* call) {
    return np_advance((np_state_t*)state, t, h, call->log, call->ctx) ? FG_STEP_REFUSED : FG_STEP_OK;
}

/* --- variables ------------------------------------------------------------------------- */
/* the variable of value reference vr if it has the kind asked for (and, to set it, may be set
   now), else NULL (logged) */
static const np_var_t* variable(const np_state_t* s, unsigned vr, char kind, int set, const fg_call_t* call) {
    static const char kinds[] = "riBs";
    if (vr >= (unsigned)NP_NVAR || NP_VARS[vr].vr != (int)vr) {
        fg_logf(call, 2, "%s: got value reference %u, expected one of this FMU's (0 .. %d)", call->fn, vr,
                NP_NVAR - 1);
        return NULL;
    }
    const np_var_t* v = &NP_VARS[vr];
    if (v->kind != kind) {
        const char* k = strchr(kinds, v->kind);
        fg_logf(call, 2, "%s: variable '%s' (value reference %u) is a %s", call->fn, v->name, vr,
                k && *k ? call->kinds[k - kinds] : "?");
        return NULL;
    }
    if (!set) return v;
    if (v->role == 'x' || v->role == 'd' || v->role == 'D' || v->role == 't') {
        fg_logf(call, 2, "%s: variable '%s' is %s, it cannot be set", call->fn, v->name,
                v->role == 't' ? "the independent variable" : v->role == 'D' ? "a derivative (calculated)" :
                "an output");
        return NULL;
    }
    if (v->role != 'u' && (s->built || s->init_refused)) {
        fg_logf(call, 2, "%s: parameter '%s' is fixed: it cannot be set after initialization (reset the instance "
                "first)", call->fn, v->name);
        return NULL;
    }
    return v;
}

int fg_get_float64(void* state, const unsigned* vr, size_t n, double* values, const fg_call_t* call) {
    np_state_t* s = (np_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        const np_var_t* v = variable(s, vr[i], 'r', 0, call);
        if (!v) return 1;
        values[i] = np_get_real(s, v);
    }
    return 0;
}

int fg_set_float64(void* state, const unsigned* vr, size_t n, const double* values, const fg_call_t* call) {
    np_state_t* s = (np_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        const np_var_t* v = variable(s, vr[i], 'r', 1, call);
        if (!v) return 1;
        np_set_real(s, v, values[i]);
    }
    return 0;
}

/* the one Integer: substeps */
int fg_get_int32(void* state, const unsigned* vr, size_t n, int* values, const fg_call_t* call) {
    np_state_t* s = (np_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        if (!variable(s, vr[i], 'i', 0, call)) return 1;
        values[i] = s->substeps;
    }
    return 0;
}

int fg_set_int32(void* state, const unsigned* vr, size_t n, const int* values, const fg_call_t* call) {
    np_state_t* s = (np_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        if (!variable(s, vr[i], 'i', 1, call)) return 1;
        s->substeps = values[i];
    }
    return 0;
}

/* no plant has a Boolean: these only check (and refuse) the value references */
int fg_get_boolean(void* state, const unsigned* vr, size_t n, int* values, const fg_call_t* call) {
    (void)values;
    for (size_t i = 0; i < n; i++) if (!variable((const np_state_t*)state, vr[i], 'B', 0, call)) return 1;
    return 0;
}

int fg_set_boolean(void* state, const unsigned* vr, size_t n, const int* values, const fg_call_t* call) {
    (void)values;
    for (size_t i = 0; i < n; i++) if (!variable((const np_state_t*)state, vr[i], 'B', 1, call)) return 1;
    return 0;
}

/* the one String: integrator */
int fg_get_string(void* state, const unsigned* vr, size_t n, const char** values, const fg_call_t* call) {
    np_state_t* s = (np_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        if (!variable(s, vr[i], 's', 0, call)) return 1;
        values[i] = s->integrator;
    }
    return 0;
}

int fg_set_string(void* state, const unsigned* vr, size_t n, const char* const* values, const fg_call_t* call) {
    np_state_t* s = (np_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        const np_var_t* v = variable(s, vr[i], 's', 1, call);
        if (!v) return 1;
        const char* text = values[i] ? values[i] : "";
        if (!fg_string_fits(call, v->name, text, NP_STRLEN)) return 1;
        snprintf(s->integrator, NP_STRLEN, "%s", text);
    }
    return 0;
}
