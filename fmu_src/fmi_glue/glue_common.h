/* What the FMI 2 and the FMI 3 glue (fmi2_glue.c, fmi3_glue.c) share: the instance's
 * creation, the end of initialization, the refusals and the step of a doStep, and the FMU
 * state (a copy of the model's state; serialized behind a 32-byte header: the tag, the state's
 * size, the format version, the CRC-32C of the state and the build identity). Every message names the FMI function of the call (call->fn).
 */
#ifndef FMI_GLUE_COMMON_H
#define FMI_GLUE_COMMON_H

/* the build's GUID (FMI 3: instantiation token), written beside the sources by
   harness/build/native_platforms.py: every binary compiled from them carries it, in the
   GUID check at instantiation and in the build identity of a serialized state */
#if !defined(FG_GUID) && defined(__has_include)
#if __has_include("fg_identity.h")
#include "fg_identity.h"
#endif
#endif
#ifndef FG_GUID
#define FG_GUID ""
#endif

#include "fmi_glue.h"

/* a fresh model state and a copy of the instance name (NULL: ""): 1, or 0 when out of memory
   (nothing allocated) */
int fgi_create(void** state, char** name, const char* instance_name);

/* the arrays of a get or set of n values: 1 if both are given (or n = 0), else 0 (logged); the
   test inline, as it runs in every get and set */
int fgi_refuse_arrays(size_t n, const fg_call_t* call);
static inline int fgi_arrays_given(size_t n, const void* vr, const void* values, const fg_call_t* call) {
    return n == 0 || (vr && values) || fgi_refuse_arrays(n, call);
}

/* ExitInitializationMode: after a refused initialization the reason is logged again (the
   call succeeds: libcosim aborts its host on a failed initialization; every later doStep is
   refused until the instance is reset), else fg_initialize */
void fgi_exit_initialization(void* state, const fg_call_t* call);

/* the step of a doStep at t: the refusals (after a refused initialization FG_STEP_REFUSED,
   with the reason; after Terminate or before a successful initialization FGI_STEP_ERROR), then
   fg_step's outcome */
enum { FGI_STEP_ERROR = -1 };
int fgi_do_step(void* state, int terminated, double t, double h, const fg_call_t* call);

/* --- FMU state ------------------------------------------------------------------------- */
/* a copy of the model's state in *slot (reused when not NULL): 0, or 1 out of memory (logged) */
int fgi_state_get(void** slot, const void* state, const fg_call_t* call);
/* the saved state restored into state: 0, or 1 (NULL, or a field that breaks the model's
   invariants, fg_state_check: logged, unchanged) */
int fgi_state_set(void* state, const void* saved, const fg_call_t* call);
size_t fgi_serialized_size(void);
/* the saved state as bytes[0 .. fgi_serialized_size()): 0, or 1 (logged) */
int fgi_state_serialize(const void* saved, unsigned char* bytes, size_t size, const fg_call_t* call);
/* bytes[0 .. size) as a saved state in *slot (reused when not NULL), checked (the header, the
   build identity, the checksum, then every field: fg_state_check): 0, or 1 (logged, *slot
   unchanged) */
int fgi_state_deserialize(const void* state, const unsigned char* bytes, size_t size, void** slot,
                          const fg_call_t* call);

#endif /* FMI_GLUE_COMMON_H */
