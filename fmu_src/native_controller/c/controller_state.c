/* The native safety filter's FMU state checked field by field (fg_state_check, fmi_glue.h):
 * what a saved state handed back by a host, or deserialized from bytes whose header and
 * checksum passed (fmu_src/fmi_glue/glue_common.c), must hold before it replaces an instance's
 * state. Every check is one the filter's code relies on (filter.c, qp.c) or one that its own
 * steps keep:
 *
 *  - the state's magic, version and size are this build's; every string has its terminating 0;
 *  - the flags are 0 or 1, the choices (mode, bound form, QP status, fault) in their sets;
 *  - the sampled window's ring (meter.count, head, vcount, vhead) is within the window, the
 *    window within 1 .. NC_MAX_WINDOW, and its samples finite with h > 0;
 *  - the QP's warm active set has at most NC_M entries, distinct, each a row of the QP;
 *  - the observer's state and the held inputs are finite, the sample times finite and
 *    consistent (a state that has stepped ends where its next step must start: d.t_next = time);
 *  - a built filter's parameters pass the checks of its initialization again (nc_initialize on a
 *    copy) and its resolved configuration (mode, bound form, window, delay, rate, ...) is the one
 *    they give; a state not built has not stepped.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi_glue.h"
#include "nc_filter.h"

/* the rows of the QP a warm active set may name (qp.c: the one-sided rows, then both box sides) */
#define NC_QP_ROWS (NC_NC + 2 * NC_M)

static int check_nan_free(fg_check_t* c, const char* field, const double* v, size_t n) {
    for (size_t i = 0; i < n; i++)
        if (v[i] != v[i]) return fg_check_fail(c, "field '%s[%zu]': got nan, expected a number", field, i);
    return 1;
}

static void check_texts(const nc_state_t* s, fg_check_t* c) {
    char field[32];
    for (int i = 0; i < NC_NVR && !c->failed; i++) {
        snprintf(field, sizeof field, "sv[%d]", i);
        fg_check_text(c, field, s->sv[i], NC_STRLEN);
    }
    fg_check_text(c, "init_message", s->init_message, sizeof s->init_message);
    fg_check_text(c, "refused", s->refused, sizeof s->refused);
}

static void check_integers(const nc_state_t* s, fg_check_t* c) {
    char field[64];
    for (int j = 0; j < NC_NVAR && !c->failed; j++) {
        const nc_var_t* v = &NC_VARS[j];
        if (v->kind != 'b') continue;
        snprintf(field, sizeof field, "iv[%d] (%s)", v->vr, v->name);
        fg_check_flag(c, field, s->iv[v->vr]);
    }
    fg_check_int(c, "iv[qp_status]", s->iv[VR_QP_STATUS], 0, NC_QP_FAILED);
    fg_check_int(c, "iv[fault]", s->iv[VR_FAULT], NC_FAULT_NONE, NC_FAULT_EXCEPTION);
    fg_check_int(c, "iv[n_active]", s->iv[VR_N_ACTIVE], 0, 2 * (NC_R + NC_K + NC_M));
    fg_check_int(c, "iv[qp_events]", s->iv[VR_QP_EVENTS], 0, 2147483647LL);
    fg_check_int(c, "iv[monitor_trips]", s->iv[VR_MONITOR_TRIPS], 0, 2147483647LL);
    fg_check_flag(c, "iv[guarantee]", s->iv[VR_GUARANTEE]);
    fg_check_flag(c, "built", s->built);
    fg_check_flag(c, "init_refused", s->init_refused);
    if (s->built && s->init_refused) fg_check_fail(c, "field 'init_refused': got 1 with built = 1, expected 0");
    fg_check_int(c, "nrefused", s->nrefused, 0, NC_MSGLEN);
    if (!c->failed && (s->nrefused == 0) != (s->refused[0] == 0))
        fg_check_fail(c, "field 'nrefused': got %d with %s refused text, expected %s", s->nrefused,
                      s->refused[0] ? "a" : "no", s->refused[0] ? "at least 1" : "0");
    fg_check_int(c, "events", s->events, 0, 2147483647LL);
    fg_check_int(c, "ev_infeasible", s->ev_infeasible, 0, s->events);
    fg_check_int(c, "ev_inaccurate", s->ev_inaccurate, 0, s->events);
    fg_check_int(c, "ev_failed", s->ev_failed, 0, s->events);
    fg_check_flag(c, "has_ev", s->has_ev);
}

static void check_dynamics(const nc_state_t* s, fg_check_t* c) {
    const nc_dyn_t* d = &s->d;
    fg_check_flag(c, "d.started", d->started);
    fg_check_flag(c, "d.has_t0", d->has_t0);
    fg_check_flag(c, "d.has_next", d->has_next);
    fg_check_flag(c, "d.guarantee", d->guarantee);
    fg_check_int(c, "d.trips", d->trips, 0, 2147483647LL);
    fg_check_finite(c, "d.xh", d->xh, NC_N);
    fg_check_finite(c, "d.integ", d->integ, NC_N);
    fg_check_finite(c, "d.d0", d->d0, NC_N);
    fg_check_finite(c, "d.xt", d->xt, NC_N);
    fg_check_finite(c, "d.dh", d->dh, NC_N);
    fg_check_finite(c, "d.u_held", d->u_held, NC_M);
    fg_check_finite(c, "d.u_prev", d->u_prev, NC_M);
    fg_check_finite(c, "d.t0", &d->t0, 1);
    fg_check_finite(c, "d.t_next", &d->t_next, 1);
    fg_check_finite(c, "d.h_prev", &d->h_prev, 1);
    check_nan_free(c, "d.xt_sq", &d->xt_sq, 1);
    check_nan_free(c, "d.hold_until", &d->hold_until, 1);
    check_nan_free(c, "d.d_residual", &d->d_residual, 1);
    if (!c->failed && d->xt_sq < 0.0) fg_check_fail(c, "field 'd.xt_sq': got %g, expected a number >= 0", d->xt_sq);
    /* the warm active set: qp.c reads qp_warm[0 .. qp_warm_n) */
    fg_check_int(c, "d.qp_warm_n", d->qp_warm_n, 0, NC_M);
    for (int k = 0; k < d->qp_warm_n && !c->failed; k++) {
        char field[32];
        snprintf(field, sizeof field, "d.qp_warm[%d]", k);
        fg_check_int(c, field, d->qp_warm[k], 0, NC_QP_ROWS - 1);
        for (int j = 0; j < k && !c->failed; j++)
            if (d->qp_warm[j] == d->qp_warm[k])
                fg_check_fail(c, "field 'd.qp_warm[%d]': got row %d again (d.qp_warm[%d]), expected distinct rows", k,
                              d->qp_warm[k], j);
    }
    /* the sample times: a state that stepped ends where its next step starts */
    fg_check_finite(c, "time", &s->time, 1);
    if (c->failed) return;
    if (d->has_t0 != d->has_next)
        fg_check_fail(c, "field 'd.has_t0': got %d with d.has_next = %d, expected the same", d->has_t0, d->has_next);
    else if (d->has_next && d->t_next != s->time)
        fg_check_fail(c, "field 'd.t_next': got %.17g with time = %.17g, expected the time (the step ends there)",
                      d->t_next, s->time);
    else if (d->has_next && !(d->h_prev > 0.0))
        fg_check_fail(c, "field 'd.h_prev': got %g, expected the last step's size > 0", d->h_prev);
    else if (d->has_next && !(d->t0 <= s->time))
        fg_check_fail(c, "field 'd.t0': got %.17g with time = %.17g, expected the first sample's time <= time", d->t0,
                      s->time);
    else if (d->has_next != (s->meter.count > 0))
        fg_check_fail(c, "field 'meter.count': got %d with d.has_next = %d, expected one sample per step taken",
                      s->meter.count, d->has_next);
}

static void check_meter(const nc_state_t* s, fg_check_t* c) {
    const nc_meter_t* m = &s->meter;
    int W = s->built ? s->window : NC_MAX_WINDOW, V = W > 1 ? W - 1 : 1;
    if (s->built) fg_check_int(c, "window", s->window, 1, NC_MAX_WINDOW);
    if (c->failed) return;
    fg_check_int(c, "meter.count", m->count, 0, W);
    fg_check_int(c, "meter.head", m->head, 0, m->count > 0 ? W - 1 : 0);
    fg_check_int(c, "meter.vcount", m->vcount, 0, V);
    fg_check_int(c, "meter.vhead", m->vhead, 0, m->vcount > 0 ? V - 1 : 0);
    if (c->failed) return;
    for (int q = 0; q < m->count && !c->failed; q++) {
        int j = (m->head - q + W) % W;
        char field[40];
        snprintf(field, sizeof field, "meter.x[%d]", j);
        fg_check_finite(c, field, m->x[j], NC_N);
        snprintf(field, sizeof field, "meter.F[%d]", j);
        fg_check_finite(c, field, m->F[j], NC_N);
        snprintf(field, sizeof field, "meter.ua[%d]", j);
        fg_check_finite(c, field, m->ua[j], NC_M);
        if (!c->failed && !(m->h[j] > 0.0 && isfinite(m->h[j])))
            fg_check_fail(c, "field 'meter.h[%d]': got %g, expected a finite step size > 0", j, m->h[j]);
    }
    check_nan_free(c, "meter.var", m->var, (size_t)m->vcount);
}

/* a built filter: its parameters pass the initialization's checks again, and resolve to its
   configuration */
static void check_configuration(const nc_state_t* s, fg_check_t* c) {
    fg_check_int(c, "mode", s->mode, NC_MODE_RISE, NC_MODE_MODEL);
    fg_check_int(c, "bound_form", s->bound_form, NC_BOUND_FLOORED, NC_BOUND_SAMPLED);
    fg_check_flag(c, "matched", s->matched);
    fg_check_int(c, "variant", s->variant, 0, NC_NVARIANT - 1);
    fg_check_finite(c, "p", s->p, NC_NREAL_P > 0 ? NC_NREAL_P : 1);
    fg_check_finite(c, "m_h", &s->m_h, 1);
    fg_check_finite(c, "m_ax", &s->m_ax, 1);
    fg_check_finite(c, "m_ci", &s->m_ci, 1);
    if (c->failed) return;
    nc_state_t* again = (nc_state_t*)malloc(sizeof *again);
    if (!again) {
        fg_check_fail(c, "out of memory (%zu bytes) checking the state's configuration", sizeof *again);
        return;
    }
    memcpy(again, s, sizeof *again);
    char err[512];
    if (nc_initialize(again, err, sizeof err)) {
        fg_check_fail(c, "field 'rv' (the parameters of a built filter): %s", err);
    } else {
        const char* differs = again->mode != s->mode ? "mode" : again->bound_form != s->bound_form ? "bound_form"
            : again->matched != s->matched ? "matched" : again->delay != s->delay ? "delay"
            : again->window != s->window ? "window" : again->variant != s->variant ? "variant"
            : memcmp(&again->rate, &s->rate, sizeof s->rate) ? "rate"
            : memcmp(&again->euler_limit, &s->euler_limit, sizeof s->euler_limit) ? "euler_limit"
            : memcmp(again->p, s->p, sizeof s->p) ? "p" : NULL;
        if (differs)
            fg_check_fail(c, "field '%s': got another value than the state's parameters resolve to, expected the "
                          "configuration of its parameters", differs);
    }
    free(again);
}

void fg_state_check(const void* state, const void* other, fg_check_t* c) {
    const nc_state_t *s = (const nc_state_t*)state, *o = (const nc_state_t*)other;
    if (o->magic != s->magic || o->version != s->version || o->size != s->size) {
        fg_check_fail(c, "field 'magic/version/size': got %08x/%u/%u, expected %08x/%u/%u (a state of this FMU)",
                      o->magic, o->version, o->size, s->magic, s->version, s->size);
        return;
    }
    check_texts(o, c);
    check_integers(o, c);
    check_dynamics(o, c);
    check_meter(o, c);
    if (c->failed) return;
    if (o->built) {
        check_configuration(o, c);
    } else if (o->time != 0.0 || o->d.started || o->d.has_next) {
        fg_check_fail(c, "field 'built': got 0 with time = %.17g, d.started = %d, expected a filter not built to "
                      "have taken no step", o->time, o->d.started);
    }
}
