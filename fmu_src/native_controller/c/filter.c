/* The native safety filter: RISE observer (5)-(6), bound chi, online monitor, CBF-QP (14).
 *
 * Mirrors rise_cbf.rise_cbf_filter.safety_filter.SafetyFilter.step_values operation by operation
 * (the same IEEE operations in the same order where the Python form fixes one; build
 * with -ffp-contract=off), so that outputs agree with the Python FMU to rounding before
 * the QP becomes active. nc_step runs step_values' stages in its order, one static
 * function each (sample, observer, monitor, bound, QP, observer update, outputs). The QP
 * is solved exactly by a dense dual active-set method (Goldfarb-Idnani for the identity
 * Hessian, qp.c) instead of OSQP at eps 1e-10: after the QP becomes active the two agree
 * to OSQP's accuracy.
 */
#include <complex.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "nc_filter.h"

#define INPUT_LIMIT 1e100
#define QP_DATA_LIMIT 1e20
#define TIME_TOLERANCE 1e-3
#define SLACK_PENALTY 1e3
#define ACTIVE_TOL 1e-7
#define EVENT_LOG_FIRST 10
#define EVENT_LOG_EVERY 1000
#define NC_MAGIC 0x4e435354u
#define NC_VERSION 2u  /* 2: the QP's warm active set in nc_dyn_t */

int nc_qp_solve(int nv, int nc, const double* C, const double* d, const double* lb, const double* ub,
                const double* w0, double* w, int max_iter, int* warm, int* n_warm);

/* --- small helpers -------------------------------------------------------------------- */
void nc_repr(double v, char* buf, int len) {
    /* Python's repr of a float: the shortest digits that round-trip, positional for
       1e-4 <= |v| < 1e16 (with ".0" on integers), else d.ddde+XX */
    if (v != v) { snprintf(buf, len, "nan"); return; }
    if (isinf(v)) { snprintf(buf, len, v > 0 ? "inf" : "-inf"); return; }
    if (v == 0.0) { snprintf(buf, len, signbit(v) ? "-0.0" : "0.0"); return; }
    char sci[40];
    int prec;
    for (prec = 1; prec <= 17; prec++) {
        snprintf(sci, sizeof sci, "%.*e", prec - 1, v);
        if (strtod(sci, NULL) == v) break;
    }
    char* e = strchr(sci, 'e');
    int exp10 = atoi(e + 1);
    if (exp10 >= -4 && exp10 < 16) {
        int decimals = prec - 1 - exp10;
        if (decimals < 1) decimals = 1;
        snprintf(buf, len, "%.*f", decimals, v);
        /* %.*f may show more digits than needed when decimals was raised to 1: fine ("100.0") */
    } else {
        char mant[40];
        int ml = (int)(e - sci);
        memcpy(mant, sci, ml);
        mant[ml] = 0;
        snprintf(buf, len, "%se%c%02d", mant, exp10 < 0 ? '-' : '+', exp10 < 0 ? -exp10 : exp10);
    }
}

static void repr_list(const double* v, int n, char* buf, int len) {
    int pos = snprintf(buf, len, "[");
    for (int i = 0; i < n && pos < len; i++) {
        char one[40];
        nc_repr(v[i], one, sizeof one);
        pos += snprintf(buf + pos, len - pos, "%s%s", i ? ", " : "", one);
    }
    if (pos < len) snprintf(buf + pos, len - pos, "]");
}

static void emit(nc_log_fn log, void* ctx, int level, const char* fmt, ...)
    __attribute__((format(printf, 4, 5)));
#include <stdarg.h>
static void emit(nc_log_fn log, void* ctx, int level, const char* fmt, ...) {
    char text[NC_MSGLEN + 512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    if (log) log(ctx, level, text);
}

static double hypot_n(const double* v, int n) {
    /* sqrt(sum v_i^2) without overflow (math.hypot's value to rounding) */
    double scale = 0.0;
    for (int i = 0; i < n; i++) {
        double a = fabs(v[i]);
        if (a != a) return NAN;
        if (a > scale) scale = a;
    }
    if (scale == 0.0 || isinf(scale)) return scale;
    double s = 0.0;
    for (int i = 0; i < n; i++) { double q = v[i] / scale; s += q * q; }
    return scale * sqrt(s);
}

static double dot(const double* a, const double* b, int n) {
    double s = 0.0;
    for (int i = 0; i < n; i++) s += a[i] * b[i];
    return s;
}

/* --- configuration ------------------------------------------------------------------- */
static void error_eigen(double alpha, double kd, double complex* s1, double complex* s2) {
    double tr = alpha + kd;
    double complex disc = (alpha - kd) * (alpha - kd) - 4.0;
    double complex root = csqrt(disc);
    *s1 = (-tr + root) / 2.0;
    *s2 = (-tr - root) / 2.0;
}

static double euler_limit(double alpha, double kd) {
    double complex s[2];
    error_eigen(alpha, kd, &s[0], &s[1]);
    double lim = INFINITY;
    for (int i = 0; i < 2; i++) {
        double re = creal(s[i]), im = cimag(s[i]);
        double l = -2.0 * re / (re * re + im * im);
        if (l < lim) lim = l;
    }
    return lim;
}

static double euler_radius(double alpha, double kd, double h) {
    double complex s[2];
    error_eigen(alpha, kd, &s[0], &s[1]);
    double r0 = cabs(1.0 + h * s[0]), r1 = cabs(1.0 + h * s[1]);
    return r0 > r1 ? r0 : r1;
}

static void matched_coefficients(double alpha, double kd, double h, double* a_x, double* c_i) {
    double complex s1, s2;
    error_eigen(alpha, kd, &s1, &s2);
    double tr = creal(cexp(s1 * h) + cexp(s2 * h));
    double det = exp(creal(s1 + s2) * h);
    double phi11 = tr - (1.0 - kd * h);
    double phi21 = (phi11 * (1.0 - kd * h) - det) / h;
    *a_x = 1.0 - phi11;
    *c_i = kd * *a_x - phi21;
}

#define RV(name) (s->rv[VR_##name])
#define IV(name) (s->iv[VR_##name])

void nc_reset(nc_state_t* s) {
    memset(s, 0, sizeof *s);
    s->magic = NC_MAGIC;
    s->version = NC_VERSION;
    s->size = (unsigned)sizeof *s;
    for (int j = 0; j < NC_NVAR; j++) {
        const nc_var_t* v = &NC_VARS[j];
        if (v->kind == 'r') s->rv[v->vr] = v->start_r;
        else if (v->kind == 's') snprintf(s->sv[v->vr], NC_STRLEN, "%s", v->start_s);
        else s->iv[v->vr] = v->start_i;
    }
    s->d.hold_until = -INFINITY;
}

static int config_error(char* err, int len, const char* name, const char* got, const char* expected) {
    snprintf(err, len, "parameter '%s': got %s, expected %s", name, got, expected);
    return 1;
}

/* The configuration's checks are generated from the variable table (model.h: NC_CONFIG_*,
   rise_cbf.rise_cbf_filter.variables); the C's choice numbering must be the table's order. */
typedef char nc_choice_order_matches_the_table[
    (NC_MODE_RISE == NC_CHOICE_MODE_RISE && NC_MODE_ROBUST == NC_CHOICE_MODE_ROBUST &&
     NC_MODE_MODEL == NC_CHOICE_MODE_MODEL && NC_BOUND_FLOORED == NC_CHOICE_BOUND_FORM_FLOORED &&
     NC_BOUND_THEOREM == NC_CHOICE_BOUND_FORM_THEOREM && NC_BOUND_SAMPLED == NC_CHOICE_BOUND_FORM_SAMPLED &&
     NC_CHOICE_OBSERVER_INTEGRATOR_EULER == 0 && NC_CHOICE_OBSERVER_INTEGRATOR_MATCHED == 1 &&
     NC_MAX_WINDOW >= NC_CONFIG_MAX_SAMPLED_WINDOW) ? 1 : -1];

static const char* var_name(int vr) {
    for (int j = 0; j < NC_NVAR; j++) if (NC_VARS[j].vr == vr) return NC_VARS[j].name;
    return "?";
}

static int in_range(const nc_range_t* r, double v) {
    int ok = v == v;
    if (r->has_lo) ok = ok && (r->lo_open ? v > r->lo : v >= r->lo);
    if (r->has_up) ok = ok && (r->up_open ? v < r->up : v <= r->up);
    return ok;
}

/* a tunable gain's new value: finite and in its range (the table's NC_CONFIG_RANGES) */
static int check_tunable(int vr, double v, char* err, int len) {
    char got[40];
    nc_repr(v, got, sizeof got);
    if (!isfinite(v)) return config_error(err, len, var_name(vr), got, "a finite real number");
    for (int j = 0; j < NC_NCONFIG_RANGE; j++) {
        const nc_range_t* r = &NC_CONFIG_RANGES[j];
        if (r->vr == vr && !in_range(r, v)) return config_error(err, len, var_name(vr), got, r->text);
    }
    return 0;
}

/* one row of NC_CONFIG_RANGES or NC_RANGES on the stored value of its variable (Real or Integer) */
static int check_range(const nc_state_t* s, const nc_range_t* r, char* err, int len) {
    char got[40];
    char kind = 'r';
    for (int q = 0; q < NC_NVAR; q++) if (NC_VARS[q].vr == r->vr) kind = NC_VARS[q].kind;
    double v = kind == 'r' ? s->rv[r->vr] : (double)s->iv[r->vr];
    if (kind == 'r') nc_repr(v, got, sizeof got);
    else snprintf(got, sizeof got, "%d", s->iv[r->vr]);
    return in_range(r, v) ? 0 : config_error(err, len, var_name(r->vr), got, r->text);
}

int nc_initialize(nc_state_t* s, char* err, int len) {
    char got[NC_STRLEN + 8];
    /* FilterConfig's order: every real field finite, then the choices, then the ranges */
    for (int j = 0; j < NC_NCONFIG_REAL; j++) {
        int vr = NC_CONFIG_REAL_VR[j];
        if (!isfinite(s->rv[vr])) {
            nc_repr(s->rv[vr], got, sizeof got);
            return config_error(err, len, var_name(vr), got, "a finite real number");
        }
    }
    int chosen[NC_NCONFIG_CHOICE];
    for (int j = 0; j < NC_NCONFIG_CHOICE; j++) {
        const nc_choice_t* c = &NC_CONFIG_CHOICES[j];
        chosen[j] = -1;
        for (int k = 0; k < c->n; k++) if (!strcmp(s->sv[c->vr], c->values[k])) chosen[j] = k;
        if (chosen[j] < 0) {
            snprintf(got, sizeof got, "'%s'", s->sv[c->vr]);
            return config_error(err, len, var_name(c->vr), got, c->expected);
        }
    }
    s->mode = chosen[NC_CHOICE_MODE];
    s->bound_form = chosen[NC_CHOICE_BOUND_FORM];
    s->matched = chosen[NC_CHOICE_OBSERVER_INTEGRATOR] == NC_CHOICE_OBSERVER_INTEGRATOR_MATCHED;
    /* residual_tol is not an FMU parameter (1e-8) */
    for (int j = 0; j < NC_NCONFIG_RANGE; j++)
        if (check_range(s, &NC_CONFIG_RANGES[j], err, len)) return 1;
    /* the description's ranges, then its traced-at-default integer and string parameters */
    for (int j = 0; j < NC_NRANGE; j++)
        if (check_range(s, &NC_RANGES[j], err, len)) return 1;
    /* the description's check_params is Python (not translated): what every shipped one checks
       beyond its ranges, finite float parameters, is checked here */
    for (int j = 0; j < NC_NREAL_P; j++) {
        double v = s->rv[VR_REAL_P[j]];
        if (!isfinite(v)) {
            const char* name = 0;
            for (int q = 0; q < NC_NVAR; q++) if (NC_VARS[q].vr == VR_REAL_P[j]) name = NC_VARS[q].name;
            nc_repr(v, got, sizeof got);
            return config_error(err, len, name, got, "a finite number");
        }
    }
    for (int j = 0; j < NC_NFIXED; j++) {
        const nc_fixed_t* f = &NC_FIXED[j];
        const char* name = 0;
        for (int q = 0; q < NC_NVAR; q++) if (NC_VARS[q].vr == f->vr) name = NC_VARS[q].name;
        if (f->kind == 's' ? strcmp(s->sv[f->vr], f->value_s) != 0 : s->iv[f->vr] != f->value_i) {
            char expected[NC_STRLEN + 128];
            if (f->kind == 's') { snprintf(got, sizeof got, "'%s'", s->sv[f->vr]);
                snprintf(expected, sizeof expected, "'%s' (the native FMU was generated with this value; rebuild "
                         "it for another)", f->value_s); }
            else { snprintf(got, sizeof got, "%d", s->iv[f->vr]);
                snprintf(expected, sizeof expected, "%d (the native FMU was generated with this value; rebuild it "
                         "for another)", f->value_i); }
            return config_error(err, len, name, got, expected);
        }
    }
    /* build: the resolved configuration and a fresh filter state */
    s->delay = IV(INPUT_DELAY);
    s->window = IV(SAMPLED_WINDOW);
    double alpha = RV(ALPHA), kd = RV(K_D);
    s->rate = ((alpha - 1.0) < kd ? (alpha - 1.0) : kd) / 2.0;
    s->euler_limit = (s->mode == NC_MODE_RISE && !s->matched) ? euler_limit(alpha, kd) : INFINITY;
    s->m_h = 0.0;
    s->variant = 0;
    for (int j = 0; j < NC_NBOOL_P; j++) if (s->iv[VR_BOOL_P[j]]) s->variant |= 1 << j;
    for (int j = 0; j < NC_NREAL_P; j++) s->p[j] = s->rv[VR_REAL_P[j]];
    memset(&s->d, 0, sizeof s->d);
    s->d.hold_until = -INFINITY;
    s->d.guarantee = s->mode == NC_MODE_MODEL ? 0 : 1;
    s->meter.count = s->meter.head = s->meter.vcount = s->meter.vhead = 0;
    IV(QP_EVENTS) = 0;
    IV(FAULT) = NC_FAULT_NONE;
    IV(GUARANTEE) = s->d.guarantee;
    IV(MONITOR_TRIPS) = 0;
    RV(D_RESIDUAL) = 0.0;
    s->nrefused = 0;
    s->refused[0] = 0;
    s->events = s->ev_infeasible = s->ev_inaccurate = s->ev_failed = s->has_ev = 0;
    s->built = 1;
    return 0;
}

/* --- parameters after initialization ------------------------------------------------ */
static void refuse(nc_state_t* s, const char* text, nc_log_fn log, void* ctx) {
    size_t used = strlen(s->refused);
    snprintf(s->refused + used, NC_MSGLEN - used, "%s%s", s->nrefused ? " | " : "", text);
    s->nrefused++;
    IV(FAULT) = NC_FAULT_PARAMETER;
    emit(log, ctx, 2, "%s", text);
}

static void value_text(const nc_state_t* s, int vr, char kind, char* buf, int len) {
    if (kind == 'r') nc_repr(s->rv[vr], buf, len);
    else if (kind == 'i') snprintf(buf, len, "%d", s->iv[vr]);
    else if (kind == 'b') snprintf(buf, len, "%s", s->iv[vr] ? "True" : "False");
    else snprintf(buf, len, "'%s'", s->sv[vr]);
}

void nc_set_after_init(nc_state_t* s, int vr, double v_r, int v_i, const char* v_s, nc_log_fn log, void* ctx) {
    const nc_var_t* var = 0;
    for (int j = 0; j < NC_NVAR; j++) if (NC_VARS[j].vr == vr) var = &NC_VARS[j];
    char old[NC_STRLEN + 8], val[NC_STRLEN + 8], text[NC_MSGLEN];
    value_text(s, vr, var->kind, old, sizeof old);
    int same;
    if (var->kind == 'r') { same = v_r == s->rv[vr]; nc_repr(v_r, val, sizeof val); }
    else if (var->kind == 'i') { same = v_i == s->iv[vr]; snprintf(val, sizeof val, "%d", v_i); }
    else if (var->kind == 'b') { same = (!!v_i) == (!!s->iv[vr]); snprintf(val, sizeof val, "%s", v_i ? "True" : "False"); }
    else { same = !strcmp(v_s, s->sv[vr]); snprintf(val, sizeof val, "'%.*s'", NC_STRLEN - 1, v_s); }
    if (same) return;
    char when[64];
    snprintf(when, sizeof when, "t = %.6g", s->time);
    if (!var->tunable) {
        snprintf(text, sizeof text, "%s: parameter '%s' is fixed: set to %s after initialization refused, value %s "
                 "kept (fixed parameters are set before initialization ends; tunable are " NC_TUNABLE_TEXT ")",
                 when, var->name, val, old);
        refuse(s, text, log, ctx);
        return;
    }
    char err[512];
    if (check_tunable(vr, v_r, err, sizeof err)) {
        snprintf(text, sizeof text, "%s: %s: set refused, value %s kept", when, err, old);
        refuse(s, text, log, ctx);
        return;
    }
    s->rv[vr] = v_r;
    emit(log, ctx, 0, "%s: parameter '%s' set to %s (was %s); it acts from the next step", when, var->name, val, old);
}

/* --- the step ------------------------------------------------------------------------- */
typedef struct { int fault; char text[NC_MSGLEN]; } refusal_t;

static int refuse_step(refusal_t* r, int fault, const char* fmt, ...) __attribute__((format(printf, 3, 4)));
static int refuse_step(refusal_t* r, int fault, const char* fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(r->text, sizeof r->text, fmt, ap);
    va_end(ap);
    r->fault = fault;
    return 1;
}

static int check_input(double t, const char* name, const double* v, int n, refusal_t* r) {
    double s2 = dot(v, v, n);
    if (s2 <= INPUT_LIMIT * INPUT_LIMIT) return 0;
    char got[40];
    for (int i = 0; i < n; i++) {
        if (!isfinite(v[i])) {
            nc_repr(v[i], got, sizeof got);
            return refuse_step(r, NC_FAULT_NONFINITE, "input '%s[%d]' is %s at t = %.6g: expected a finite number",
                               name, i + 1, got, t);
        }
        if (fabs(v[i]) > INPUT_LIMIT) {
            nc_repr(v[i], got, sizeof got);
            return refuse_step(r, NC_FAULT_RANGE, "input '%s[%d]' is %s at t = %.6g: expected |%s[%d]| <= 1e+100",
                               name, i + 1, got, t, name, i + 1);
        }
    }
    int k = 0;
    for (int i = 1; i < n; i++) if (fabs(v[i]) > fabs(v[k])) k = i;
    nc_repr(v[k], got, sizeof got);
    return refuse_step(r, NC_FAULT_RANGE, "input '%s[%d]' is %s at t = %.6g: expected |%s[%d]| <= 1e+100",
                       name, k + 1, got, t, name, k + 1);
}

static int first_bad(const double* v, int n, double limit) {
    for (int i = 0; i < n; i++) if (!(fabs(v[i]) <= limit)) return i;
    return -1;
}

static int computed_error(refusal_t* r, double t, const double* x, const char* what, double value) {
    char got[40], xs[512];
    nc_repr(value, got, sizeof got);
    repr_list(x, NC_N, xs, sizeof xs);
    return refuse_step(r, NC_FAULT_COMPUTED, "t = %.6g: %s = %s at x = %s: expected %s", t, what, got, xs,
                       isfinite(value) ? "a value the QP solver can handle" : "a finite number");
}

static int sys_eval(nc_state_t* s, int fun, double t, const double* x, double* out, refusal_t* r) {
    if (nc_sys_eval(fun, s->variant, t, x, s->p, out) != 0)
        return refuse_step(r, NC_FAULT_EXCEPTION, "t = %.6g: the generated system function %d failed", t, fun);
    return 0;
}

typedef struct {
    int n_rows;                     /* two-sided rows: r barrier, k input, m box (if any) */
    double A[NC_R + NC_K + NC_M][NC_M];
    double lo[NC_R + NC_K + NC_M], up[NC_R + NC_K + NC_M];
} qp_data_t;

/* A u; the box rows (the last NC_M when NC_HAS_BOX) are the identity: their products are u */
static void products(const qp_data_t* q, const double* u, double* au) {
    for (int i = 0; i < NC_R + NC_K; i++) au[i] = dot(q->A[i], u, NC_M);
    for (int i = NC_R + NC_K; i < q->n_rows; i++) au[i] = u[i - NC_R - NC_K];
}

/* the largest violation of any row (inf if a product is NaN) and the rows active at u */
static double assess(const qp_data_t* q, const double* u, int* n_active) {
    double au[NC_R + NC_K + NC_M], v = 0.0;
    int n = 0, nan = 0;
    products(q, u, au);
    for (int i = 0; i < q->n_rows; i++) {
        double a = au[i] - q->up[i], b = q->lo[i] - au[i];
        if (a != a || b != b) nan = 1;
        if (a > v) v = a;
        if (b > v) v = b;
        if (fabs(au[i] - q->up[i]) <= ACTIVE_TOL) n++;
        if (fabs(au[i] - q->lo[i]) <= ACTIVE_TOL) n++;
    }
    if (n_active) *n_active = n;
    return nan ? INFINITY : v;
}

static double barrier_violation(const qp_data_t* q, const double* u) {
    double v = -INFINITY;
    for (int i = 0; i < NC_R; i++) {
        double a = dot(q->A[i], u, NC_M) - q->up[i];
        if (a != a) return INFINITY;
        if (a > v) v = a;
    }
    return v > 0.0 ? v : 0.0;
}

/* the QP's general rows as one-sided rows C w <= d (w = u; relaxed: w = (u, s sqrt(rho)))
   and its simple bounds lb <= w <= ub: the input box, and s >= 0 when relaxed */
static int one_sided(const qp_data_t* q, int relaxed, double* C, double* d, double* lb, double* ub) {
    int nv = relaxed ? NC_M + NC_R : NC_M, nc = 0;
    double inv = 1.0 / sqrt(SLACK_PENALTY);
    for (int i = 0; i < NC_R + NC_K; i++) {
        for (int side = 0; side < 2; side++) {
            double b = side ? -q->lo[i] : q->up[i];
            if (!isfinite(b)) continue;
            double* row = C + nc * nv;
            for (int j = 0; j < NC_M; j++) row[j] = side ? -q->A[i][j] : q->A[i][j];
            for (int j = NC_M; j < nv; j++) row[j] = 0.0;
            if (relaxed && i < NC_R && !side) row[NC_M + i] = -inv;
            d[nc++] = b;
        }
    }
    for (int j = 0; j < nv; j++) {
        int box = j < NC_M && NC_HAS_BOX;
        lb[j] = box ? q->lo[NC_R + NC_K + j] : (j < NC_M ? -INFINITY : 0.0);
        ub[j] = box ? q->up[NC_R + NC_K + j] : INFINITY;
    }
    return nc;
}

typedef struct { double u[NC_M]; int status; double residual; int n_active; double slack; } qp_result_t;

/* the QP (14) at u_nom; dyn: the input held when a solve fails, the warm active set */
static void solve_qp(int max_iter, nc_dyn_t* dyn, const qp_data_t* q, const double* u_nom, qp_result_t* res) {
    double au[NC_R + NC_K + NC_M];
    if (NC_HAS_BOX) {
        for (int j = 0; j < NC_M; j++) {
            if (!(q->lo[NC_R + NC_K + j] <= q->up[NC_R + NC_K + j])) {
                goto failed;  /* inconsistent input bounds */
            }
        }
    }
    products(q, u_nom, au);
    int feasible = 1;
    for (int i = 0; i < q->n_rows && feasible; i++)
        if (!(au[i] - q->up[i] <= 0.0) || !(q->lo[i] - au[i] <= 0.0)) feasible = 0;
    if (feasible) {
        memcpy(res->u, u_nom, sizeof res->u);
        res->status = NC_QP_OPTIMAL;
        res->residual = 0.0;
        res->slack = 0.0;
        assess(q, u_nom, &res->n_active);
        memcpy(dyn->u_held, res->u, sizeof res->u);
        return;
    }
    {
        double C[NC_NC * NC_NV], d[NC_NC], w[NC_NV], w0[NC_NV], lb[NC_NV], ub[NC_NV];
        int nc = one_sided(q, 0, C, d, lb, ub);
        int st = nc_qp_solve(NC_M, nc, C, d, lb, ub, u_nom, w, max_iter, dyn->qp_warm, &dyn->qp_warm_n);
        int n_active = 0;
        double residual = st == 1 ? INFINITY : assess(q, w, &n_active);
        res->slack = 0.0;
        if (st == 0 && residual <= 1e-8) {
            res->status = NC_QP_OPTIMAL;
        } else if (st != 0 && residual <= 1e-8) {
            res->status = NC_QP_INACCURATE;
        } else {
            res->status = st == 1 ? NC_QP_INFEASIBLE : NC_QP_INACCURATE;
            /* the slack-relaxed QP: input constraints hard, barrier rows with slack */
            nc = one_sided(q, 1, C, d, lb, ub);
            for (int j = 0; j < NC_NV; j++) w0[j] = j < NC_M ? u_nom[j] : 0.0;
            int st2 = nc_qp_solve(NC_NV, nc, C, d, lb, ub, w0, w, 5 * max_iter, NULL, NULL);
            int ok = st2 == 0;
            for (int j = 0; j < NC_NV && ok; j++) ok = isfinite(w[j]);
            if (ok) {  /* the input rows and the box met to residual_tol */
                double a2[NC_R + NC_K + NC_M];
                products(q, w, a2);
                for (int i = NC_R; i < q->n_rows && ok; i++)
                    if (a2[i] - q->up[i] > 1e-8 || q->lo[i] - a2[i] > 1e-8) ok = 0;
            }
            if (!ok) goto failed;
            res->slack = barrier_violation(q, w);
            residual = assess(q, w, &n_active);
        }
        memcpy(res->u, w, sizeof res->u);
        res->residual = residual;
        res->n_active = n_active;
        memcpy(dyn->u_held, res->u, sizeof res->u);
        return;
    }
failed:
    memcpy(res->u, dyn->u_held, sizeof res->u);
    res->status = NC_QP_FAILED;
    res->residual = assess(q, res->u, &res->n_active);
    res->slack = barrier_violation(q, res->u);
}

typedef struct { double residual, reach, last_step, variation, span, v_new; } measure_t;

static void meter_measure(const nc_state_t* s, const double* x, const double* f, const double* gu_last,
                          const double* d_hat, measure_t* o) {
    const nc_meter_t* m = &s->meter;
    int W = s->window, hd = m->head;
    double tmp[NC_N];
    for (int i = 0; i < NC_N; i++) tmp[i] = (f[i] + gu_last[i]) - m->F[hd][i];
    o->v_new = hypot_n(tmp, NC_N);
    for (int i = 0; i < NC_N; i++) tmp[i] = x[i] - m->x[hd][i];
    o->last_step = hypot_n(tmp, NC_N);
    if (m->count == 1) {
        for (int i = 0; i < NC_N; i++) tmp[i] = ((x[i] - m->x[hd][i]) / m->h[hd] - m->F[hd][i]) - d_hat[i];
        o->residual = hypot_n(tmp, NC_N);
        o->reach = o->last_step;
        o->variation = o->v_new;
        o->span = m->h[hd];
        return;
    }
    double span = 0.0, weighted[NC_N] = {0}, reach = 0.0;
    int oldest = (hd - m->count + 1 + W) % W;
    for (int q = 0; q < m->count; q++) {
        int j = (oldest + q) % W;
        span += m->h[j];
        for (int i = 0; i < NC_N; i++) weighted[i] = weighted[i] + m->h[j] * m->F[j][i];
        for (int i = 0; i < NC_N; i++) tmp[i] = x[i] - m->x[j][i];
        double dist = hypot_n(tmp, NC_N);
        if (dist > reach) reach = dist;
    }
    for (int i = 0; i < NC_N; i++) tmp[i] = ((x[i] - m->x[oldest][i]) - weighted[i]) / span - d_hat[i];
    o->residual = hypot_n(tmp, NC_N);
    o->reach = reach;
    o->span = span;
    double var = o->v_new;
    if (m->vcount) {
        double vmax = m->var[0];
        for (int q = 1; q < m->vcount; q++) if (m->var[q] > vmax) vmax = m->var[q];
        if (vmax > var) var = vmax;
    }
    o->variation = var;
}

static void meter_push(nc_state_t* s, const double* x, double h, const double* rate, const double* ua,
                       int has_v, double v_new) {
    nc_meter_t* m = &s->meter;
    int W = s->window;
    m->head = m->count ? (m->head + 1) % W : 0;
    if (m->count < W) m->count++;
    memcpy(m->x[m->head], x, sizeof m->x[0]);
    m->h[m->head] = h;
    memcpy(m->F[m->head], rate, sizeof m->F[0]);
    memcpy(m->ua[m->head], ua, sizeof m->ua[0]);
    if (has_v) {
        int V = W > 1 ? W - 1 : 1;
        m->vhead = m->vcount ? (m->vhead + 1) % V : 0;
        if (m->vcount < V) m->vcount++;
        m->var[m->vhead] = v_new;
    }
}

static void gain_times(nc_state_t* s, const double* g, const double* u, double* out) {
    (void)s;
    if (!NC_HAS_G) { for (int i = 0; i < NC_N; i++) out[i] = u[i < NC_M ? i : 0]; return; }
    for (int i = 0; i < NC_N; i++) out[i] = dot(g + i * NC_M, u, NC_M);
}

/* --- the step, stage by stage, in the order of SafetyFilter.step_values ------------------ */
/* What one step computes. The filter's dynamic state is worked on in d and committed by the
   last stage, when the step is taken: a refused step changes nothing. */
typedef struct {
    double t, h;
    nc_dyn_t d;
    refusal_t r;
    /* the sample */
    double x[NC_N], u_nom[NC_M], f[NC_N], g[NC_N * NC_M > 0 ? NC_N * NC_M : 1], t0;
    int measured;
    /* the observer's estimate */
    double d_hat[NC_N], x_tilde_norm;
    /* the monitor */
    measure_t ms;
    double d_residual, v_new;
    int guarantee, trips, fallback;
    /* the bound: where the constraint is imposed (tq, xq; f and g there), B, dB/dx, chi */
    int sampled;
    double tq, xq[NC_N], fq_buf[NC_N], gq_buf[NC_N * NC_M > 0 ? NC_N * NC_M : 1];
    const double* fq;
    const double* gq;
    double b[NC_R], J[NC_R * NC_N], norms[NC_R], chi[NC_R], d_ub;
    int have_chi;
    /* the QP */
    qp_data_t q;
    qp_result_t res;
    /* the input applied and the observer's update */
    double applied[NC_M], known_rate[NC_N], x_hat_out[NC_N];
} step_t;

/* The sample (t, x, u_nom, h) checked, then f and g at (t, x). SafetyFilter.check_input of x,
   the description's nominal law (ControllerCore.step), check_input of u_nom, _check_timing,
   known_drift and input_gain. 1: refused (w->r says why). */
static int step_sample(nc_state_t* s, step_t* w) {
    double t = w->t, h = w->h;
    refusal_t* r = &w->r;
    const nc_dyn_t* d = &w->d;
    for (int i = 0; i < NC_N; i++) w->x[i] = s->rv[VR_X[i]];
    for (int j = 0; j < NC_M; j++) w->u_nom[j] = s->rv[VR_UNOM[j]];
    if (check_input(t, "x", w->x, NC_N, r)) return 1;
    if (NC_HAS_NOMINAL_LAW) {
        if (sys_eval(s, NC_FUN_NOM, t, w->x, w->u_nom, r)) return 1;
        int bad = first_bad(w->u_nom, NC_M, INFINITY);
        if (bad >= 0) {
            char what[96];
            snprintf(what, sizeof what, "u_nom[%d] (the description's nominal law)", bad + 1);
            return computed_error(r, t, w->x, what, w->u_nom[bad]);
        }
        for (int j = 0; j < NC_M; j++) s->rv[VR_UNOM[j]] = w->u_nom[j];
    }
    if (check_input(t, "u_nom", w->u_nom, NC_M, r)) return 1;
    if (!(h > 0.0 && isfinite(h))) {
        char hs[40], ts[40];
        nc_repr(h, hs, sizeof hs); nc_repr(t, ts, sizeof ts);
        return refuse_step(r, NC_FAULT_TIMING, "step size: got %s at t = %s, expected a finite h > 0", hs, ts);
    }
    if (!isfinite(t)) {
        char ts[40];
        nc_repr(t, ts, sizeof ts);
        return refuse_step(r, NC_FAULT_TIMING, "sample time: got t = %s, expected a finite number", ts);
    }
    if (h >= s->euler_limit) {
        char hs[40], ts[40];
        nc_repr(h, hs, sizeof hs); nc_repr(t, ts, sizeof ts);
        return refuse_step(r, NC_FAULT_TIMING, "step size: got h = %s at t = %s with alpha = %g, k_d = %g (alpha h = "
                           "%.4g): the Euler observer (5)-(6) is unstable for h >= %.4g (its error grows by %.3g per "
                           "step); expected h < %.4g, or observer_integrator = 'matched' (stable at every h)", hs, ts,
                           RV(ALPHA), RV(K_D), RV(ALPHA) * h, s->euler_limit, euler_radius(RV(ALPHA), RV(K_D), h),
                           s->euler_limit);
    }
    if (s->bound_form == NC_BOUND_SAMPLED && RV(K_B) * h > 1.0) {
        char hs[40], ts[40];
        nc_repr(h, hs, sizeof hs); nc_repr(t, ts, sizeof ts);
        return refuse_step(r, NC_FAULT_TIMING, "step size: got h = %s at t = %s with k_b = %g (k_b h = %.4g): the "
                           "sampled bound needs k_b h <= 1 (B_k+1 <= (1 - k_b h) B_k keeps B <= 0 only then); expected "
                           "a smaller step or k_b", hs, ts, RV(K_B), RV(K_B) * h);
    }
    if (d->has_next && !(fabs(t - d->t_next) <= TIME_TOLERANCE * d->h_prev)) {
        char ts[40], es[40];
        nc_repr(t, ts, sizeof ts); nc_repr(d->t_next, es, sizeof es);
        return refuse_step(r, NC_FAULT_TIMING, "sample time: got t = %s, expected t = %s (the previous step ended "
                           "there; a step must start where the last one ended, to 0.001 h: reset the filter, or "
                           "restore a saved state, to jump in time)", ts, es);
    }
    w->t0 = d->has_t0 ? d->t0 : t;
    if (sys_eval(s, NC_FUN_F, t, w->x, w->f, r)) return 1;
    if (NC_HAS_G && sys_eval(s, NC_FUN_G, t, w->x, w->g, r)) return 1;
    w->measured = s->meter.count > 0;
    return 0;
}

/* The observer's estimate at x: observer.start on the first step, then estimate_list
   (x_tilde = x - x_hat, d_hat = k_d x_tilde + d0 + integral) and ||x_tilde||; mode 'rise'
   only, else d_hat = 0. */
static void step_observer(const nc_state_t* s, step_t* w) {
    nc_dyn_t* d = &w->d;
    const double* x = w->x;
    if (s->mode == NC_MODE_RISE) {
        if (!d->started) {
            for (int i = 0; i < NC_N; i++) { d->xh[i] = x[i]; d->integ[i] = 0.0; d->d0[i] = 0.0; d->xt[i] = 0.0; }
            d->xt_sq = 0.0;
            for (int i = 0; i < NC_N; i++) d->dh[i] = d->d0[i];
            d->started = 1;
        }
        double kd = RV(K_D);
        for (int i = 0; i < NC_N; i++) d->xt[i] = x[i] - d->xh[i];
        d->xt_sq = dot(d->xt, d->xt, NC_N);
        for (int i = 0; i < NC_N; i++) d->dh[i] = (d->xt[i] * kd + d->d0[i]) + d->integ[i];
        memcpy(w->d_hat, d->dh, sizeof w->d_hat);
        w->x_tilde_norm = d->xt_sq < INFINITY ? sqrt(d->xt_sq) : hypot_n(d->xt, NC_N);
    } else {
        for (int i = 0; i < NC_N; i++) w->d_hat[i] = 0.0;
        w->x_tilde_norm = 0.0;
    }
}

/* The residual ||d_m - d_hat|| of the disturbance measured from the state increments
   (meter.measure, increment.py) and the online monitor of Remark 6 (monitor.check: the
   guarantee, its trips and the fallback to d_bar while it holds off). */
static void step_monitor(nc_state_t* s, step_t* w) {
    double t = w->t;
    const nc_dyn_t* d = &w->d;
    w->d_residual = 0.0;
    w->v_new = 0.0;
    w->ms = (measure_t){0};
    if (w->measured) {
        double gu_last[NC_N];
        gain_times(s, w->g, s->meter.ua[s->meter.head], gu_last);
        meter_measure(s, w->x, w->f, gu_last, w->d_hat, &w->ms);
        w->d_residual = w->ms.residual;
        w->v_new = w->ms.v_new;
    }
    double floor_ = RV(MONITOR_FLOOR), hold = RV(MONITOR_HOLD), x_tilde_norm = w->x_tilde_norm;
    if (x_tilde_norm <= floor_ && d->guarantee && t >= d->hold_until) {
        w->guarantee = 1; w->trips = d->trips; w->fallback = 0;
    } else if (s->mode != NC_MODE_RISE) {
        w->guarantee = d->guarantee; w->trips = d->trips; w->fallback = 0;
    } else {
        double env = RV(D_BAR) * exp(-s->rate * (t - w->t0));
        if (env < floor_) env = floor_;
        int inside = x_tilde_norm <= floor_ || x_tilde_norm <= env;
        if (inside && d->guarantee) {
            w->guarantee = 1; w->trips = d->trips; w->fallback = t < d->hold_until;
        } else {
            w->trips = d->trips + ((d->guarantee && !inside) ? 1 : 0);
            double hold_until = d->hold_until;
            if (!inside && hold > 0.0) hold_until = t + hold;
            w->guarantee = inside ? 1 : 0;
            w->fallback = t < hold_until;
        }
    }
}

/* The bound: e_k of the sampled form (sampled_bound), the point where the constraint is
   imposed (x_k, or the one-step prediction of x_k+1 under a one-sample delay), B and dB/dx
   there with the row norms (_jacobian_terms), d_UB (disturbance_bound) and chi (with
   _sampled_margins). 1: refused (w->r). */
static int step_bound(nc_state_t* s, step_t* w) {
    double t = w->t, h = w->h, d_bar = RV(D_BAR);
    int mode = s->mode, measured = w->measured;
    const measure_t* ms = &w->ms;
    const double* x = w->x;
    refusal_t* r = &w->r;
    int sampled = w->sampled = s->bound_form == NC_BOUND_SAMPLED && mode == NC_MODE_RISE;
    double L_d = RV(LIPSCHITZ_D), eps = RV(NOISE_BOUND), e_k = 0.0;
    if (sampled) {
        if (!measured) e_k = d_bar;
        else e_k = (ms->residual + L_d * (ms->reach + 2.0 * eps) + L_d * (ms->last_step + 2.0 * eps) + ms->variation
                    + 2.0 * eps / ms->span);
    }
    w->tq = t;
    w->fq = w->f;
    w->gq = w->g;
    memcpy(w->xq, x, sizeof w->xq);
    if (sampled && s->delay) {
        double gun[NC_N], dxq[NC_N];
        gain_times(s, w->g, w->d.u_prev, gun);
        for (int i = 0; i < NC_N; i++) w->xq[i] = x[i] + h * ((w->f[i] + gun[i]) + w->d_hat[i]);
        w->tq = t + h;
        if (sys_eval(s, NC_FUN_F, w->tq, w->xq, w->fq_buf, r)) return 1;
        w->fq = w->fq_buf;
        if (NC_HAS_G) { if (sys_eval(s, NC_FUN_G, w->tq, w->xq, w->gq_buf, r)) return 1; w->gq = w->gq_buf; }
        double spread = h * e_k;
        for (int i = 0; i < NC_N; i++) dxq[i] = w->xq[i] - x[i];
        e_k = e_k + L_d * (hypot_n(dxq, NC_N) + spread) + RV(K_B) * spread;
    }
    double* b = w->b;
    double* J = w->J;
    double* norms = w->norms;
    double* chi = w->chi;
    double d_ub;
    if (sys_eval(s, NC_FUN_B, w->tq, w->xq, b, r)) return 1;
    if (sys_eval(s, NC_FUN_J, w->tq, w->xq, J, r)) return 1;
    for (int i = 0; i < NC_R; i++) {
        double sq = 0.0;
        for (int j = 0; j < NC_N; j++) sq += J[i * NC_N + j] * J[i * NC_N + j];
        norms[i] = sqrt(sq);
    }
    w->have_chi = 1;
    if (mode == NC_MODE_RISE) {
        double decay = exp(-s->rate * (t - w->t0));
        if (sampled) {
            double dn = d_bar + hypot_n(w->d_hat, NC_N);
            d_ub = dn < e_k ? dn : e_k;  /* never above what d_bar alone gives */
        } else if (s->bound_form == NC_BOUND_THEOREM) d_ub = 2.0 * d_bar * decay;
        else { d_ub = d_bar * decay; if (RV(D_UB_FLOOR) > d_ub) d_ub = RV(D_UB_FLOOR); }
        if (w->fallback) {
            d_ub = d_bar;
            for (int i = 0; i < NC_R; i++) chi[i] = d_bar * norms[i];
        } else {
            for (int i = 0; i < NC_R; i++) {
                double gd = dot(J + i * NC_N, w->d_hat, NC_N);
                double lo_ = d_bar * norms[i], hi_ = gd + d_ub * norms[i];
                chi[i] = (lo_ < hi_ || lo_ != lo_) ? lo_ : hi_;
            }
        }
        if (sampled) {
            double extra_grad = RV(K_B) * eps, curvature = 0.0, L_dB = RV(BARRIER_CURVATURE);
            if (L_dB > 0.0 && measured) {
                double step = (ms->last_step + 2.0 * eps) * (h / w->d.h_prev);
                curvature = 0.5 * L_dB * step * step / h;
            }
            if (!(extra_grad == 0.0 && curvature == 0.0))
                for (int i = 0; i < NC_R; i++) chi[i] = chi[i] + extra_grad * norms[i] + curvature;
        }
    } else if (mode == NC_MODE_ROBUST) {
        d_ub = d_bar;
        for (int i = 0; i < NC_R; i++) chi[i] = d_bar * norms[i];
    } else {
        d_ub = 0.0;
        w->have_chi = 0;
    }
    w->d_ub = d_ub;
    return 0;
}

/* The QP (14): b_bar = -k_b B - dB/dx f - chi (and - dB/dt for a time-varying B), A_bar = dB/dx g,
   the input rows and box (input_constraints), the data checked (what SafetyFilter._diagnose
   names) and solved (SafetyQP.solve_values: u, its status, residual and slack). 1: refused
   (w->r). */
static int step_qp(nc_state_t* s, step_t* w) {
    double t = w->t;
    const double *x = w->x, *b = w->b, *J = w->J, *f = w->f, *g = w->g, *u_nom = w->u_nom;
    refusal_t* r = &w->r;
    qp_data_t* q = &w->q;
    double k_b = RV(K_B);
    q->n_rows = NC_R + NC_K + (NC_HAS_BOX ? NC_M : 0);
    for (int i = 0; i < NC_R; i++) {
        double jf = dot(J + i * NC_N, w->fq, NC_N);
        q->up[i] = (-(k_b * b[i]) - jf) - (w->have_chi ? w->chi[i] : 0.0);
        q->lo[i] = -INFINITY;
        for (int j = 0; j < NC_M; j++) {
            if (NC_HAS_G) {
                double a = 0.0;
                for (int l = 0; l < NC_N; l++) a += J[i * NC_N + l] * w->gq[l * NC_M + j];
                q->A[i][j] = a;
            } else {
                q->A[i][j] = J[i * NC_N + j];
            }
        }
    }
#if NC_TIME_VARYING
    {
        double dbdt[NC_R];
        if (sys_eval(s, NC_FUN_DBDT, w->tq, w->xq, dbdt, r)) return 1;
        for (int i = 0; i < NC_R; i++) q->up[i] = q->up[i] - dbdt[i];
    }
#endif
#if NC_HAS_ROWS
    {
        double rows[NC_K * NC_M + NC_K];
        if (sys_eval(s, NC_FUN_ROWS, w->tq, w->xq, rows, r)) return 1;
        for (int i = 0; i < NC_K; i++) {
            for (int j = 0; j < NC_M; j++) q->A[NC_R + i][j] = rows[i * NC_M + j];
            q->up[NC_R + i] = rows[NC_K * NC_M + i];
            q->lo[NC_R + i] = -INFINITY;
        }
    }
#endif
    if (NC_HAS_BOX) {
        for (int j = 0; j < NC_M; j++) {
            int row = NC_R + NC_K + j;  /* A's box rows are the identity, never stored (products) */
            q->lo[row] = NC_BOX_LO[j];
            q->up[row] = NC_BOX_UP[j];
        }
    }
    /* data the QP cannot be trusted with: name the quantity */
    int bad;
    char what[96];
    if ((bad = first_bad(b, NC_R, INFINITY)) >= 0) {
        snprintf(what, sizeof what, "B(x)[%d]", bad + 1);
        return computed_error(r, t, x, what, b[bad]);
    }
    if ((bad = first_bad(J, NC_R * NC_N, INFINITY)) >= 0) {
        snprintf(what, sizeof what, "dB/dx(x)[%d, %d]", bad / NC_N + 1, bad % NC_N + 1);
        return computed_error(r, t, x, what, J[bad]);
    }
    if ((bad = first_bad(f, NC_N, INFINITY)) >= 0) {
        snprintf(what, sizeof what, "f(t, x), the known drift[%d]", bad + 1);
        return computed_error(r, t, x, what, f[bad]);
    }
    if (NC_HAS_G && (bad = first_bad(g, NC_N * NC_M, INFINITY)) >= 0) {
        snprintf(what, sizeof what, "g(t, x)[%d, %d]", bad / NC_M + 1, bad % NC_M + 1);
        return computed_error(r, t, x, what, g[bad]);
    }
    for (int i = 0; i < NC_R + NC_K; i++) {
        for (int j = 0; j < NC_M; j++) if (!(fabs(q->A[i][j]) <= QP_DATA_LIMIT)) {
            snprintf(what, sizeof what, i < NC_R ? "QP data 'A_bar[%d, %d]'" : "QP data 'A_u[%d, %d]'",
                     i < NC_R ? i + 1 : i - NC_R + 1, j + 1);
            return computed_error(r, t, x, what, q->A[i][j]);
        }
    }
    for (int i = 0; i < NC_R; i++) if (!(fabs(q->up[i]) <= QP_DATA_LIMIT)) {
        snprintf(what, sizeof what, "QP data 'b_bar[%d]'", i + 1);
        return computed_error(r, t, x, what, q->up[i]);
    }
    for (int j = 0; j < NC_M; j++) if (!(fabs(u_nom[j]) <= 0.5 * QP_DATA_LIMIT)) {
        snprintf(what, sizeof what, "QP data 'u_nom[%d]'", j + 1);
        return computed_error(r, t, x, what, u_nom[j]);
    }
    for (int i = NC_R; i < q->n_rows; i++) if (q->up[i] != q->up[i] || q->lo[i] != q->lo[i]) {
        snprintf(what, sizeof what, "QP data 'b_u[%d]'", i - NC_R + 1);
        return computed_error(r, t, x, what, NAN);
    }
    solve_qp(IV(QP_MAX_ITER), &w->d, q, u_nom, &w->res);
    return 0;
}

/* The input the plant applies over [t_k, t_k+1) (u_k, or u_k-1 under a one-sample delay),
   f + g u there, and the observer's update to t + h (observer.advance_list: (5)-(6), Euler or
   matched; mode 'rise' only). 1: refused (an update that overflows). */
static int step_advance(nc_state_t* s, step_t* w) {
    double t = w->t, h = w->h;
    nc_dyn_t* d = &w->d;
    double gu[NC_N];
    memcpy(w->applied, s->delay ? d->u_prev : w->res.u, sizeof w->applied);
    gain_times(s, w->g, w->applied, gu);
    for (int i = 0; i < NC_N; i++) w->known_rate[i] = w->f[i] + gu[i];
    if (s->mode != NC_MODE_RISE) {
        memcpy(w->x_hat_out, w->x, sizeof w->x_hat_out);
        w->x_tilde_norm = 0.0;
        return 0;
    }
    memcpy(w->x_hat_out, d->xh, sizeof w->x_hat_out);
    double alpha = RV(ALPHA), beta = RV(BETA), dx[NC_N], di[NC_N];
    double norm = sqrt(d->xt_sq);
    const double* known_rate = w->known_rate;
    if (!s->matched) {
        double c = RV(K_D) * alpha + 1.0;
        for (int i = 0; i < NC_N; i++) dx[i] = ((known_rate[i] + d->dh[i]) + d->xt[i] * alpha) * h + d->xh[i];
        for (int i = 0; i < NC_N; i++)
            di[i] = norm != 0.0 ? (d->xt[i] * c + (d->xt[i] / norm) * beta) * h + d->integ[i]
                                : (d->xt[i] * c + 0.0) * h + d->integ[i];
    } else {
        if (s->m_h != h) { s->m_h = h; matched_coefficients(alpha, RV(K_D), h, &s->m_ax, &s->m_ci); }
        double a_x = s->m_ax, c_i = s->m_ci, bh = beta * h;
        for (int i = 0; i < NC_N; i++) dx[i] = ((known_rate[i] + d->dh[i]) * h + d->xt[i] * a_x) + d->xh[i];
        for (int i = 0; i < NC_N; i++)
            di[i] = norm != 0.0 ? (d->xt[i] * c_i + (d->xt[i] / norm) * bh) + d->integ[i] : d->xt[i] * c_i + d->integ[i];
    }
    double both[2 * NC_N];
    memcpy(both, dx, sizeof dx);
    memcpy(both + NC_N, di, sizeof di);
    if (!(dot(both, both, 2 * NC_N) < INFINITY)) {
        char hs[40];
        nc_repr(h, hs, sizeof hs);
        computed_error(&w->r, t, w->x, "the observer update x_hat + h (f + g u + d_hat + alpha x_tilde)", INFINITY);
        size_t l = strlen(w->r.text);
        snprintf(w->r.text + l, sizeof w->r.text - l, " (h = %s: it overflows)", hs);
        return 1;
    }
    memcpy(d->xh, dx, sizeof dx);
    memcpy(d->integ, di, sizeof di);
    return 0;
}

/* The step taken: the history committed (the sample times, meter.push, the input kept for a
   one-sample delay, monitor.commit), the outputs written (StepValues: u, x_hat, d_hat, f_hat,
   B, d_UB, ||u - u_nom||, ...) and a QP that was not optimal counted and logged. 0, or 1: the
   QP failed (the previous u held and applied). */
static int step_outputs(nc_state_t* s, step_t* w, nc_log_fn log, void* ctx) {
    double t = w->t, h = w->h;
    nc_dyn_t* d = &w->d;
    const qp_result_t* res = &w->res;
    const double *x = w->x, *u_nom = w->u_nom;
    d->has_t0 = 1; d->t0 = w->t0;
    d->has_next = 1; d->t_next = t + h; d->h_prev = h;
    meter_push(s, x, h, w->known_rate, w->applied, w->measured, w->v_new);
    memcpy(d->u_prev, res->u, sizeof d->u_prev);
    if (w->guarantee != d->guarantee || !w->guarantee) {
        double hold = RV(MONITOR_HOLD);
        if (s->mode == NC_MODE_RISE && !w->guarantee && hold > 0.0) d->hold_until = t + hold;
        d->guarantee = w->guarantee;
        d->trips = w->trips;
    }
    d->d_residual = w->d_residual;
    double du[NC_M];
    int any = 0;
    for (int j = 0; j < NC_M; j++) { du[j] = res->u[j] - u_nom[j]; any |= du[j] != 0.0; }
    double du_norm = 0.0;
    if (any) { double s2 = dot(du, du, NC_M); du_norm = s2 < INFINITY ? sqrt(s2) : hypot_n(du, NC_M); }
    s->d = *d;
    s->time = t + h;
    for (int j = 0; j < NC_M; j++) s->rv[VR_U[j]] = res->u[j];
    for (int i = 0; i < NC_N; i++) {
        s->rv[VR_XHAT[i]] = w->x_hat_out[i];
        s->rv[VR_DHAT[i]] = w->d_hat[i];
        s->rv[VR_FHAT[i]] = w->f[i];
    }
    for (int i = 0; i < NC_R; i++) s->rv[VR_B[i]] = w->b[i];
    RV(D_UB) = w->d_ub; RV(DU_NORM) = du_norm; RV(X_TILDE_NORM) = w->x_tilde_norm;
    RV(QP_RESIDUAL) = res->residual; RV(SLACK) = res->slack; RV(D_RESIDUAL) = w->d_residual;
    IV(QP_STATUS) = res->status; IV(N_ACTIVE) = res->n_active;
    IV(GUARANTEE) = d->guarantee; IV(MONITOR_TRIPS) = d->trips;
    if (res->status == NC_QP_OPTIMAL) { IV(FAULT) = NC_FAULT_NONE; return 0; }
    int events = ++IV(QP_EVENTS);
    s->events = events;
    if (res->status == NC_QP_INFEASIBLE) s->ev_infeasible++;
    else if (res->status == NC_QP_INACCURATE) s->ev_inaccurate++;
    else s->ev_failed++;
    s->ev_last = t;
    if (!s->has_ev) { s->has_ev = 1; s->ev_first = t; }
    int failed = res->status == NC_QP_FAILED;
    IV(FAULT) = failed ? NC_FAULT_QP_FAILED : NC_FAULT_NONE;
    if (failed || events <= EVENT_LOG_FIRST || events % EVENT_LOG_EVERY == 0) {
        static const char* names[] = {"", "optimal", "infeasible", "inaccurate", "failed"};
        char xs[512], us[512], bs[512], uo[512], note[256] = "";
        repr_list(x, NC_N, xs, sizeof xs); repr_list(u_nom, NC_M, us, sizeof us);
        repr_list(w->b, NC_R, bs, sizeof bs); repr_list(res->u, NC_M, uo, sizeof uo);
        if (events == EVENT_LOG_FIRST)
            snprintf(note, sizeof note, "; further events are logged every %dth (qp_status reports each step, "
                     "qp_events counts them)", EVENT_LOG_EVERY);
        emit(log, ctx, failed ? 2 : 1, "t = %.6g: QP %s (event %d); x = %s, u_nom = %s, B = %s, u = %s, slack = %.3g, "
             "residual = %.3g%s%s", t, names[res->status], events, xs, us, bs, uo, res->slack, res->residual,
             failed ? "; previous u held and applied (the step is taken: do not retry it)" : "; slack-relaxed u returned",
             note);
    }
    return failed ? 1 : 0;
}

/* One step of the filter at sample time t (SafetyFilter.step_values): 0 taken, 1 taken with
   the QP failed, 2 refused (logged; nothing changed but the fault output). */
int nc_step(nc_state_t* s, double t, double h, nc_log_fn log, void* ctx) {
    if (!s->built) { emit(log, ctx, 2, "doStep before a successful initialization"); return 2; }
    if (s->nrefused) {
        emit(log, ctx, 2, "doStep at t = %.6g refused (not taken; retry it): %d parameter set(s) refused since the "
             "previous step: %s", t, s->nrefused, s->refused);
        s->nrefused = 0;
        s->refused[0] = 0;
        return 2;
    }
    step_t w;
    w.t = t;
    w.h = h;
    w.d = s->d;
    if (step_sample(s, &w)) goto refused;
    step_observer(s, &w);
    step_monitor(s, &w);
    if (step_bound(s, &w) || step_qp(s, &w) || step_advance(s, &w)) goto refused;
    return step_outputs(s, &w, log, ctx);
refused:
    IV(FAULT) = w.r.fault;
    emit(log, ctx, 2, "%s; the step is not taken", w.r.text);
    return 2;
}

void nc_terminate_messages(nc_state_t* s, nc_log_fn log, void* ctx) {
    if (s->events)
        emit(log, ctx, 1, "%d QP steps were not optimal (infeasible: %d, inaccurate: %d, failed: %d) between t = %.6g "
             "and t = %.6g; the first %d and every %dth were logged (qp_status reports each step)", s->events,
             s->ev_infeasible, s->ev_inaccurate, s->ev_failed, s->ev_first, s->ev_last, EVENT_LOG_FIRST,
             EVENT_LOG_EVERY);
}
