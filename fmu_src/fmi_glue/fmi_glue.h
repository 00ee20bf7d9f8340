/* The contract between the FMI glue and a model of a native FMU (the safety filter, a plant,
 * the spiral tracker): the hooks every model defines, and the helpers the glue offers them.
 *
 * The glue is fmi2_glue.c (every FMI 2 co-simulation function) or fmi3_glue.c (every FMI 3
 * one), with glue_common.c (what both share); an FMU's binary is one of them, glue_common.c
 * and the model's own sources. The glue owns the instance (its logger, its name, the
 * lifecycle flags) and the FMU-state functions; the model owns its state, a plain struct
 * without pointers that an FMU state copies byte for byte (fg_model.state_size bytes). No FMI
 * type appears here: the hooks see the model's state, value references as unsigned, values as
 * double, int and const char*, and an fg_call_t for their messages.
 */
#ifndef FMI_GLUE_H
#define FMI_GLUE_H

#include <stddef.h>

/* a message of the model: level 2 error (always logged), 1 warning, 0 info (1 and 0 only with
   logging on) */
typedef void (*fg_log_fn)(void* ctx, int level, const char* text);

/* the FMI call a hook serves */
typedef struct {
    fg_log_fn log;
    void* ctx;
    const char* fn;            /* the FMI function's name, for messages ("fmi2GetReal") */
    const char* const* kinds;  /* the names of the kinds 'r', 'i', 'b', 's' in this FMI version */
} fg_call_t;

/* --- what the glue needs to know of a model (each model defines fg_model) ------------- */
typedef struct {
    size_t state_size;                /* bytes of the model's state */
    char state_tag[8];                /* the first 8 bytes of a serialized FMU state */
    size_t continuous_states;         /* what fmi3GetNumberOfContinuousStates reports */
    const char* model_exchange_note;  /* added to the refusal of model exchange ("" or " (...)") */
} fg_model_t;
extern const fg_model_t fg_model;

/* --- the hooks: the model's lifecycle ------------------------------------------------- */
void fg_reset(void* state);                                /* the fresh state (instantiation, reset) */
/* a saved state (other: a copy the host handed back, or deserialized bytes whose header and
   checksum passed) checked field by field against the model's invariants before it replaces
   state: the first broken one is recorded in *check (fg_check_fail), nothing else happens */
typedef struct fg_check fg_check_t;
void fg_state_check(const void* state, const void* other, fg_check_t* check);
double fg_time(const void* state);                         /* the time the state is at */
const char* fg_init_refusal(const void* state);            /* why initialization was refused, or NULL */
int fg_built(const void* state);                           /* initialization ended successfully */
/* the experiment's start time: 0, or 1 refused (logged) */
int fg_start(void* state, double start, const fg_call_t* call);
/* the end of initialization: a refusal is logged and kept in the state (fg_init_refusal) */
void fg_initialize(void* state, const fg_call_t* call);
void fg_terminate(void* state, const fg_call_t* call);    /* the model's closing messages */

/* one communication step from t to t + h, after the glue's refusals */
enum {
    FG_STEP_OK,       /* taken */
    FG_STEP_WARNING,  /* taken, with a warning logged (FMI 3: fmi3Warning; FMI 2: fmi2OK) */
    FG_STEP_FAILED,   /* taken (the time advanced), but failed: fmi2Discard / fmi3Discard */
    FG_STEP_REFUSED   /* not taken, nothing changed: fmi2Discard / fmi3Discard */
};
int fg_step(void* state, double t, double h, const fg_call_t* call);

/* --- the hooks: variables by value reference; 0, or 1 refused (logged) ---------------- */
int fg_get_float64(void* state, const unsigned* vr, size_t n, double* values, const fg_call_t* call);
int fg_set_float64(void* state, const unsigned* vr, size_t n, const double* values, const fg_call_t* call);
int fg_get_int32(void* state, const unsigned* vr, size_t n, int* values, const fg_call_t* call);
int fg_set_int32(void* state, const unsigned* vr, size_t n, const int* values, const fg_call_t* call);
int fg_get_boolean(void* state, const unsigned* vr, size_t n, int* values, const fg_call_t* call);
int fg_set_boolean(void* state, const unsigned* vr, size_t n, const int* values, const fg_call_t* call);
int fg_get_string(void* state, const unsigned* vr, size_t n, const char** values, const fg_call_t* call);
int fg_set_string(void* state, const unsigned* vr, size_t n, const char* const* values, const fg_call_t* call);

/* --- helpers the glue offers the models (glue_common.c) -------------------------------- */
/* a printf-formatted message through the call's logger */
void fg_logf(const fg_call_t* call, int level, const char* fmt, ...) __attribute__((format(printf, 3, 4)));
/* a string for a store of `room` characters (with the terminating 0): 1 if it fits, else 0
   (logged: the parameter `name`, the length and the most accepted) */
int fg_string_fits(const fg_call_t* call, const char* name, const char* text, size_t room);
/* Python's repr of a float: the shortest %.*g that reads back exactly ('nan', 'inf' as Python) */
void pyrepr(double v, char* out, size_t size);
/* the checks of a saved state's fields (fg_state_check): each returns 1 when the field holds,
   else records the field's name and the reason in check (the first failure only; every later
   check then returns 0) and returns 0 */
struct fg_check {
    int failed;
    char why[512];
};
int fg_check_fail(fg_check_t* check, const char* fmt, ...) __attribute__((format(printf, 2, 3)));
int fg_check_int(fg_check_t* check, const char* field, long long value, long long lo, long long hi);
int fg_check_flag(fg_check_t* check, const char* field, int value);              /* 0 or 1 */
int fg_check_finite(fg_check_t* check, const char* field, const double* values, size_t n);
int fg_check_text(fg_check_t* check, const char* field, const char* text, size_t room);  /* 0-terminated */
/* a model without variables of a kind: n = 0 is fine, else 1 (logged) */
int fg_no_such_variables(size_t n, const fg_call_t* call);

#endif /* FMI_GLUE_H */
