/* The model of a native plant FMU (plant_core.h): plants/fmu/core.py in C. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmi_glue.h"
#include "plant_core.h"

#define NP_MAGIC 0x4e504c32u /* "NPL2" */

int np_eval(int which, double t, const double* x, const double* u, const double* p, double* out);

void np_reset(np_state_t* s) {
    memset(s, 0, sizeof *s);
    s->magic = NP_MAGIC;
    s->size = (unsigned)sizeof *s;
    for (int i = 0; i < NP_N; i++) { s->x0[i] = NP_X0_START[i]; s->x[i] = NP_X0_START[i]; }
    for (int i = 0; i < NP_NP; i++) s->p[i] = NP_P_START[i];
    snprintf(s->integrator, NP_STRLEN, "%s", NP_INTEGRATOR_START);
    s->substeps = NP_SUBSTEPS_START;
}

static int np_parameter_error(const np_state_t* s, char* msg, size_t size);

/* a cached evaluation (d_true or der(<state>)) is what the state's t, x, u, p give, bit for bit */
static void np_check_cache(const np_state_t* s, fg_check_t* c, int which, const double* cached, const char* field) {
    double again[NP_N];
    np_eval(which, s->t, s->x, s->u, s->p, again);
    if (memcmp(again, cached, sizeof again) != 0)
        fg_check_fail(c, "field '%s': got values other than the model gives at the state's t, x, u and p, expected "
                      "them (or the cache marked stale)", field);
}

void np_state_check(const np_state_t* s, fg_check_t* c) {
    if (s->magic != NP_MAGIC || s->size != (unsigned)sizeof *s) {
        fg_check_fail(c, "field 'magic/size': got %08x/%u, expected %08x/%u (a state of this FMU)", s->magic, s->size,
                      NP_MAGIC, (unsigned)sizeof *s);
        return;
    }
    fg_check_text(c, "integrator", s->integrator, NP_STRLEN);
    fg_check_text(c, "init_message", s->init_message, sizeof s->init_message);
    fg_check_flag(c, "built", s->built);
    fg_check_flag(c, "init_refused", s->init_refused);
    fg_check_flag(c, "d_valid", s->d_valid);
    fg_check_flag(c, "xdot_valid", s->xdot_valid);
    if (!c->failed && s->built && s->init_refused)
        fg_check_fail(c, "field 'init_refused': got 1 with built = 1, expected 0");
    if (!c->failed && s->init_refused && !s->init_message[0])
        fg_check_fail(c, "field 'init_message': got an empty text with init_refused = 1, expected the reason");
    fg_check_finite(c, "t", &s->t, 1);
    fg_check_finite(c, "x", s->x, NP_N);  /* x0 at the start, then only finite steps are taken */
    if (c->failed) return;
    if (s->built) {
        char err[600];
        if (np_parameter_error(s, err, sizeof err)) {
            fg_check_fail(c, "field 'p' (the parameters of a built plant): %s", err);
            return;
        }
    }
    if (s->d_valid) np_check_cache(s, c, 1, s->d, "d");
    if (s->xdot_valid && !c->failed) np_check_cache(s, c, 0, s->xdot, "xdot");
}

/* the values evaluated when read are stale (a set input or parameter, a new state or time) */
void np_invalidate(np_state_t* s) {
    s->d_valid = 0;
    s->xdot_valid = 0;
}

static const double* d_true(np_state_t* s) {
    if (!s->d_valid) {
        np_eval(1, s->t, s->x, s->u, s->p, s->d);
        s->d_valid = 1;
    }
    return s->d;
}

static const double* derivatives(np_state_t* s) {
    if (!s->xdot_valid) {
        np_eval(0, s->t, s->x, s->u, s->p, s->xdot);
        s->xdot_valid = 1;
    }
    return s->xdot;
}

/* the first invalid parameter, in PlantCore.parameter_error's order and words, or 0 */
static int np_parameter_error(const np_state_t* s, char* msg, size_t size) {
    char v[64];
    if (strcmp(s->integrator, "euler") != 0 && strcmp(s->integrator, "rk4") != 0) {
        snprintf(msg, size, "invalid parameter 'integrator': got '%s', expected one of euler, rk4", s->integrator);
        return 1;
    }
    if (s->substeps < 1) {
        snprintf(msg, size, "invalid parameter 'substeps': got %d, expected an integer >= 1", s->substeps);
        return 1;
    }
    for (int i = 0; i < NP_N; i++)
        if (!isfinite(s->x0[i])) {
            pyrepr(s->x0[i], v, sizeof v);
            snprintf(msg, size, "invalid parameter 'x0[%d]': got %s, expected a finite number", i + 1, v);
            return 1;
        }
    for (int i = 0; i < NP_NP; i++) {
        double p = s->p[i];
        pyrepr(p, v, sizeof v);
        if (!isfinite(p)) {
            snprintf(msg, size, "invalid parameter '%s': got %s, expected a finite number", NP_P_NAME[i], v);
            return 1;
        }
        if (NP_P_HAS_RANGE[i]) {
            int ok = 1;
            if (NP_P_HAS_LO[i]) ok = ok && (NP_P_LO_OPEN[i] ? p > NP_P_LO[i] : p >= NP_P_LO[i]);
            if (NP_P_HAS_HI[i]) ok = ok && (NP_P_HI_OPEN[i] ? p < NP_P_HI[i] : p <= NP_P_HI[i]);
            if (!ok) {
                snprintf(msg, size, "invalid parameter '%s': got %s, expected %s %s", NP_P_NAME[i], v, NP_P_NAME[i],
                         NP_P_RANGE_TEXT[i]);
                return 1;
            }
        }
    }
    return 0;
}

/* the end of initialization: 0 with x = x0 and the model built, or 1 with the first invalid
   parameter logged, the initialization refused (init_refused, init_message) */
int np_initialize(np_state_t* s, np_log_fn log, void* ctx) {
    char err[600];
    if (np_parameter_error(s, err, sizeof err)) {
        log(ctx, 2, err);
        s->init_refused = 1;
        snprintf(s->init_message, sizeof s->init_message, "%s", err);
        return 1;
    }
    for (int i = 0; i < NP_N; i++) s->x[i] = s->x0[i];
    np_invalidate(s);
    s->built = 1;
    return 0;
}

/* one communication step from t with u held; 0, or 1 with the reason logged (state unchanged) */
static int np_step(np_state_t* s, double t, double h, char* text, size_t size) {
    char v[64];
    for (int i = 0; i < NP_M; i++)
        if (!isfinite(s->u[i])) {
            pyrepr(s->u[i], v, sizeof v);
            snprintf(text, size, "input '%s' is %s at t = %.6g: expected a finite number", NP_INPUT_NAME[i], v, t);
            return 1;
        }
    if (!(isfinite(h) && h > 0.0)) {
        pyrepr(h, v, sizeof v);
        snprintf(text, size, "invalid step at t = %.6g: got h = %s, expected a finite step > 0", t, v);
        return 1;
    }
    double x[NP_N], k1[NP_N], k2[NP_N], k3[NP_N], k4[NP_N], y[NP_N];
    memcpy(x, s->x, sizeof x);
    if (strcmp(s->integrator, "euler") == 0) {
        np_eval(0, t, x, s->u, s->p, k1);
        for (int i = 0; i < NP_N; i++) x[i] = x[i] + h * k1[i];
    } else {
        int n = s->substeps;
        double dt = h / (double)n;
        for (int k = 0; k < n; k++) {
            double tk = t + (double)k * dt, hh = dt / 2.0, h6 = dt / 6.0;
            np_eval(0, tk, x, s->u, s->p, k1);
            for (int i = 0; i < NP_N; i++) y[i] = x[i] + hh * k1[i];
            np_eval(0, tk + dt / 2.0, y, s->u, s->p, k2);
            for (int i = 0; i < NP_N; i++) y[i] = x[i] + hh * k2[i];
            np_eval(0, tk + dt / 2.0, y, s->u, s->p, k3);
            for (int i = 0; i < NP_N; i++) y[i] = x[i] + dt * k3[i];
            np_eval(0, tk + dt, y, s->u, s->p, k4);
            for (int i = 0; i < NP_N; i++) x[i] = x[i] + h6 * (((k1[i] + 2.0 * k2[i]) + 2.0 * k3[i]) + k4[i]);
        }
    }
    for (int i = 0; i < NP_N; i++)
        if (!isfinite(x[i])) {
            int len = snprintf(text, size, "state is not finite after the step from t = %.6g with h = ", t);
            pyrepr(h, v, sizeof v);
            len += snprintf(text + len, size - len, "%s: got [", v);
            for (int j = 0; j < NP_N && len < (int)size - 80; j++) {
                pyrepr(x[j], v, sizeof v);
                len += snprintf(text + len, size - len, "%s%s", j ? ", " : "", v);
            }
            snprintf(text + len, size - len, "], expected finite values (the dynamics diverged or returned nan)");
            return 1;
        }
    memcpy(s->x, x, sizeof x);
    s->t = t + h;
    np_invalidate(s);
    return 0;
}

int np_advance(np_state_t* s, double t, double h, np_log_fn log, void* ctx) {
    char text[1200];
    if (!np_step(s, t, h, text, sizeof text)) return 0;
    log(ctx, 2, text);
    return 1;
}

/* --- Real variables by role ------------------------------------------------------------ */
double np_get_real(np_state_t* s, const np_var_t* v) {
    switch (v->role) {
        case 't': return s->t;
        case 'u': return s->u[v->index];
        case 'x': return s->x[v->index];
        case 'D': return derivatives(s)[v->index];
        case 'd': return d_true(s)[v->index];
        case '0': return s->x0[v->index];
        default: return s->p[v->index];
    }
}

/* an input, x0[i] or a model parameter */
void np_set_real(np_state_t* s, const np_var_t* v, double value) {
    switch (v->role) {
        case 'u': s->u[v->index] = value; break;
        /* before initialization (the only time x0 can be set) the state shows x0 at once: the
           outputs in initialization mode are those after it */
        case '0': s->x0[v->index] = value; s->x[v->index] = value; break;
        default: s->p[v->index] = value; break;
    }
    np_invalidate(s);
}
