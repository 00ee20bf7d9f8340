/* The model of a native plant FMU, FMI-free: the state, the parameter checks and the
 * integration of plants/fmu/core.py (plant_core.c). Its FMI face is plant_hooks.c, the hooks
 * of the FMI glue (fmu_src/fmi_glue), for FMI 2 and FMI 3 alike. The plant-specific parts are
 * generated at build time (harness/build/native_plants.py): model.h (sizes, the variable table
 * in value-reference order, start values, parameter ranges and their texts) and plantfun.c
 * (CasADi's C of the PlantModel's dynamics F(t, x, u, p) and ground truth D(t, x, u, p),
 * dispatched by np_eval in plantglue.c).
 *
 *  - 'euler': one explicit Euler step x + h F(t, x, u, p) per communication step; 'rk4':
 *    `substeps` classical RK4 steps of h / substeps, in plants/fmu/core.py's operation order
 *    (so that both FMUs agree to rounding);
 *  - np_advance refuses a non-finite input, a bad step size or a non-finite new state (logged,
 *    the state unchanged);
 *  - np_initialize refuses the first invalid parameter, in PlantCore.parameter_error's order and
 *    words ("invalid parameter 'X': got ..., expected ..."), logged;
 *  - the quantities evaluated when read (d_true, der(<state>)) are cached until an input, a
 *    parameter, the state or the time changes.
 *
 * Refusals are logged at error status (level 2) through the logger passed as (log, ctx).
 */
#ifndef NP_PLANT_CORE_H
#define NP_PLANT_CORE_H

#include "fmi_glue.h"
#include "model.h"

#define NP_STRLEN 256
#define NP_PALLOC (NP_NP > 0 ? NP_NP : 1)

/* the logger: level 2 error, 1 warning, 0 info */
typedef void (*np_log_fn)(void* ctx, int level, const char* text);

/* everything an FMU state saves: copied and serialized as it is */
typedef struct {
    unsigned magic, size;
    double t, x[NP_N], u[NP_M], x0[NP_N], p[NP_PALLOC], d[NP_N], xdot[NP_N];
    int d_valid, xdot_valid;
    int substeps, built, init_refused;
    char integrator[NP_STRLEN];
    char init_message[700];
} np_state_t;

void np_reset(np_state_t* s);
/* a saved state's fields against their invariants (fg_state_check, fmi_glue.h) */
void np_state_check(const np_state_t* s, fg_check_t* check);
void np_invalidate(np_state_t* s);                    /* the values evaluated when read are stale */
int np_initialize(np_state_t* s, np_log_fn log, void* ctx);
int np_advance(np_state_t* s, double t, double h, np_log_fn log, void* ctx);
double np_get_real(np_state_t* s, const np_var_t* v); /* a Real variable (evaluated when read) */
void np_set_real(np_state_t* s, const np_var_t* v, double value);

#endif /* NP_PLANT_CORE_H */
