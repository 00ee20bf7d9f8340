/* The native spiral tracker as a model of the FMI glue (fmu_src/fmi_glue), FMI 2 co-simulation
 * (harness/build/native_plants.py).
 *
 * The math of plants/models/paper_example.py (nominal_and_desired, spiral_values, f_k_values), in the
 * same operation order, so that it agrees with the Python tracker FMU to rounding:
 *
 *   xd(t) = r (sin t, -cos t),  r = 0.1 t while 0.1 t < 5, else 5 (r_dot = 0.1 or 0)
 *   u_nom = xd_dot - f_k(x) - gain (x - xd),
 *   f_k(x) = (cos x1 sin x2 tanh x2 + sech(x1)^2, sech(x1)^2).
 *
 * A sampled component: doStep(t, h) reads x(t) and outputs u_nom(t), xd(t), held over the
 * step. gain must be finite and > 0 (checked when initialization ends; refused as the
 * Python FMU does: logged, every later doStep refused until the instance is reset). A
 * non-finite input refuses the step. The value references come from tracker.h (generated
 * from the Python FMU's model description); it has Real variables only.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi_glue.h"
#include "tracker.h"

#define TR_MAGIC 0x54524b31u /* "TRK1" */

typedef struct {
    unsigned magic, size;
    double gain, x[2], u_nom[2], xd[2], time;
    int built, init_refused;
    char init_message[300];
} tr_state_t;

void fg_reset(void* state) {
    tr_state_t* s = (tr_state_t*)state;
    memset(s, 0, sizeof *s);
    s->magic = TR_MAGIC;
    s->size = (unsigned)sizeof *s;
    s->gain = TR_GAIN_START;
    for (int i = 0; i < 2; i++) {
        s->x[i] = TR_X_START[i];
        s->u_nom[i] = TR_U_START[i];
        s->xd[i] = TR_XD_START[i];
    }
}

/* paper_system.nominal_and_desired */
static void nominal_and_desired(double t, const double* x, double gain, double* u_nom, double* xd) {
    int growing = TR_SPIRAL_RATE * t < TR_SPIRAL_MAX_RADIUS;
    double r = growing ? TR_SPIRAL_RATE * t : TR_SPIRAL_MAX_RADIUS;
    double r_dot = growing ? TR_SPIRAL_RATE : 0.0;
    double s = sin(t), c = cos(t);
    double xd1 = r * s, xd2 = -r * c, xd1_dot = r_dot * s + r * c, xd2_dot = -r_dot * c + r * s;
    double x1 = x[0], x2 = x[1];
    double ch = cosh(x1);
    double sech2 = 1.0 / (ch * ch);
    double f1 = cos(x1) * sin(x2) * tanh(x2) + sech2, f2 = sech2;
    u_nom[0] = (xd1_dot - f1) - gain * (x1 - xd1);
    u_nom[1] = (xd2_dot - f2) - gain * (x2 - xd2);
    xd[0] = xd1;
    xd[1] = xd2;
}

const fg_model_t fg_model = {sizeof(tr_state_t), {'T', 'R', 'F', 'M', 'U', 'S', 'T', '1'}, 0, ""};

/* a saved state's fields: the flags, the message, xd on the spiral (|xd[i]| <= its largest
   radius), a built tracker's gain finite and > 0 */
void fg_state_check(const void* state, const void* other, fg_check_t* c) {
    const tr_state_t* o = (const tr_state_t*)other;
    (void)state;
    if (o->magic != TR_MAGIC || o->size != (unsigned)sizeof *o) {
        fg_check_fail(c, "field 'magic/size': got %08x/%u, expected %08x/%u (a state of this FMU)", o->magic, o->size,
                      TR_MAGIC, (unsigned)sizeof *o);
        return;
    }
    fg_check_text(c, "init_message", o->init_message, sizeof o->init_message);
    fg_check_flag(c, "built", o->built);
    fg_check_flag(c, "init_refused", o->init_refused);
    if (!c->failed && o->built && o->init_refused) fg_check_fail(c, "field 'init_refused': got 1 with built = 1, expected 0");
    for (int i = 0; i < 2 && !c->failed; i++)  /* nan after a doStep at t = nan */
        if (fabs(o->xd[i]) > TR_SPIRAL_MAX_RADIUS)
            fg_check_fail(c, "field 'xd[%d]': got %g, expected |xd| <= %g (a point of the spiral)", i, o->xd[i],
                          (double)TR_SPIRAL_MAX_RADIUS);
    if (!c->failed && o->built && !(isfinite(o->gain) && o->gain > 0.0))
        fg_check_fail(c, "field 'gain': got %g in a built tracker, expected a finite gain > 0", o->gain);
}

double fg_time(const void* state) { return ((const tr_state_t*)state)->time; }

const char* fg_init_refusal(const void* state) {
    const tr_state_t* s = (const tr_state_t*)state;
    return s->init_refused ? s->init_message : NULL;
}

int fg_built(const void* state) { return ((const tr_state_t*)state)->built; }

int fg_start(void* state, double start, const fg_call_t* call) {
    (void)call;
    ((tr_state_t*)state)->time = start;
    return 0;
}

void fg_initialize(void* state, const fg_call_t* call) {
    tr_state_t* s = (tr_state_t*)state;
    double g = s->gain;
    if (!(isfinite(g) && g > 0.0)) {
        char v[64];
        pyrepr(g, v, sizeof v);
        snprintf(s->init_message, sizeof s->init_message, "invalid parameter 'gain': got %s, expected gain > 0", v);
        call->log(call->ctx, 2, s->init_message);
        s->init_refused = 1;
        return;
    }
    s->built = 1;
    /* the outputs at the start time: u_nom(t0) and xd(t0) from the x set now (what the first
       doStep outputs from the same x); a non-finite x leaves them at their start values */
    if (isfinite(s->x[0]) && isfinite(s->x[1])) nominal_and_desired(s->time, s->x, s->gain, s->u_nom, s->xd);
}

void fg_terminate(void* state, const fg_call_t* call) { (void)state; (void)call; }

int fg_step(void* state, double t, double h, const fg_call_t* call) {
    tr_state_t* s = (tr_state_t*)state;
    char v[64];
    for (int i = 0; i < 2; i++)
        if (!isfinite(s->x[i])) {
            pyrepr(s->x[i], v, sizeof v);
            fg_logf(call, 2, "input 'x[%d]' is %s at t = %.6g: expected a finite number", i + 1, v, t);
            return FG_STEP_REFUSED;
        }
    nominal_and_desired(t, s->x, s->gain, s->u_nom, s->xd);
    s->time = t + h;
    return FG_STEP_OK;
}

/* --- variables: Reals only ------------------------------------------------------------- */
static double* slot(tr_state_t* s, unsigned vr, int* role, const fg_call_t* call) {
    for (int j = 0; j < TR_NVAR; j++) {
        if (TR_VARS[j].vr != (int)vr) continue;
        *role = TR_VARS[j].role;
        switch (TR_VARS[j].role) {
            case 'g': return &s->gain;
            case 'x': return &s->x[TR_VARS[j].index];
            case 'u': return &s->u_nom[TR_VARS[j].index];
            default: return &s->xd[TR_VARS[j].index];
        }
    }
    fg_logf(call, 2, "%s: got value reference %u, expected one of this FMU's Real variables", call->fn, vr);
    return NULL;
}

int fg_get_float64(void* state, const unsigned* vr, size_t n, double* values, const fg_call_t* call) {
    for (size_t i = 0; i < n; i++) {
        int role;
        double* p = slot((tr_state_t*)state, vr[i], &role, call);
        if (!p) return 1;
        values[i] = *p;
    }
    return 0;
}

int fg_set_float64(void* state, const unsigned* vr, size_t n, const double* values, const fg_call_t* call) {
    tr_state_t* s = (tr_state_t*)state;
    for (size_t i = 0; i < n; i++) {
        int role;
        double* p = slot(s, vr[i], &role, call);
        if (!p) return 1;
        if (role == 'u' || role == 'd') {
            fg_logf(call, 2, "%s: u_nom and xd are outputs, they cannot be set", call->fn);
            return 1;
        }
        if (role == 'g' && (s->built || s->init_refused)) {
            fg_logf(call, 2, "%s: parameter 'gain' is fixed: it cannot be set after initialization (reset the "
                    "instance first)", call->fn);
            return 1;
        }
        *p = values[i];
    }
    /* before initialization ends the outputs follow the inputs (initial unknowns: a host that
       propagates initial values through its connections, as libcosim does, reads them) */
    if (!s->built && !s->init_refused && isfinite(s->x[0]) && isfinite(s->x[1]) && isfinite(s->gain) && s->gain > 0.0)
        nominal_and_desired(s->time, s->x, s->gain, s->u_nom, s->xd);
    return 0;
}

int fg_get_int32(void* state, const unsigned* vr, size_t n, int* values, const fg_call_t* call) {
    (void)state; (void)vr; (void)values; return fg_no_such_variables(n, call);
}
int fg_set_int32(void* state, const unsigned* vr, size_t n, const int* values, const fg_call_t* call) {
    (void)state; (void)vr; (void)values; return fg_no_such_variables(n, call);
}
int fg_get_boolean(void* state, const unsigned* vr, size_t n, int* values, const fg_call_t* call) {
    (void)state; (void)vr; (void)values; return fg_no_such_variables(n, call);
}
int fg_set_boolean(void* state, const unsigned* vr, size_t n, const int* values, const fg_call_t* call) {
    (void)state; (void)vr; (void)values; return fg_no_such_variables(n, call);
}
int fg_get_string(void* state, const unsigned* vr, size_t n, const char** values, const fg_call_t* call) {
    (void)state; (void)vr; (void)values; return fg_no_such_variables(n, call);
}
int fg_set_string(void* state, const unsigned* vr, size_t n, const char* const* values, const fg_call_t* call) {
    (void)state; (void)vr; (void)values; return fg_no_such_variables(n, call);
}
