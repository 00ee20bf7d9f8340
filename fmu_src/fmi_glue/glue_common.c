/* The FMI-version-independent part of the glue (glue_common.h) and the helpers it offers the
 * models (fmi_glue.h). */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "glue_common.h"

/* --- helpers of the models ------------------------------------------------------------- */
void fg_logf(const fg_call_t* call, int level, const char* fmt, ...) {
    char text[4608];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    call->log(call->ctx, level, text);
}

int fg_string_fits(const fg_call_t* call, const char* name, const char* text, size_t room) {
    if (strlen(text) < room) return 1;
    fg_logf(call, 2, "%s: parameter '%s': got a string of %zu characters, expected at most %d", call->fn, name,
            strlen(text), (int)room - 1);
    return 0;
}

void pyrepr(double v, char* out, size_t size) {
    if (isnan(v)) { snprintf(out, size, "nan"); return; }
    if (isinf(v)) { snprintf(out, size, v > 0 ? "inf" : "-inf"); return; }
    for (int prec = 1; prec <= 17; prec++) {
        snprintf(out, size, "%.*g", prec, v);
        if (strtod(out, NULL) == v) break;
    }
    if (!strchr(out, '.') && !strchr(out, 'e') && !strchr(out, 'n')) {
        size_t n = strlen(out);
        if (n + 2 < size) { out[n] = '.'; out[n + 1] = '0'; out[n + 2] = 0; }
    }
}

int fg_check_fail(fg_check_t* check, const char* fmt, ...) {
    if (check->failed) return 0;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(check->why, sizeof check->why, fmt, ap);
    va_end(ap);
    check->failed = 1;
    return 0;
}

int fg_check_int(fg_check_t* check, const char* field, long long value, long long lo, long long hi) {
    if (check->failed) return 0;
    if (value >= lo && value <= hi) return 1;
    return fg_check_fail(check, "field '%s': got %lld, expected %lld .. %lld", field, value, lo, hi);
}

int fg_check_flag(fg_check_t* check, const char* field, int value) {
    if (check->failed) return 0;
    if (value == 0 || value == 1) return 1;
    return fg_check_fail(check, "field '%s': got %d, expected 0 or 1", field, value);
}

int fg_check_finite(fg_check_t* check, const char* field, const double* values, size_t n) {
    if (check->failed) return 0;
    for (size_t i = 0; i < n; i++)
        if (!isfinite(values[i])) {
            char v[64];
            pyrepr(values[i], v, sizeof v);
            return fg_check_fail(check, "field '%s[%zu]': got %s, expected a finite number", field, i, v);
        }
    return 1;
}

int fg_check_text(fg_check_t* check, const char* field, const char* text, size_t room) {
    if (check->failed) return 0;
    if (memchr(text, 0, room)) return 1;
    return fg_check_fail(check, "field '%s': got no terminating 0 in its %zu characters, expected a string", field,
                         room);
}

int fg_no_such_variables(size_t n, const fg_call_t* call) {
    if (n == 0) return 0;
    fg_logf(call, 2, "%s: this FMU has no variables of that type", call->fn);
    return 1;
}

/* --- instances and initialization ------------------------------------------------------ */
int fgi_create(void** state, char** name, const char* instance_name) {
    const char* nm = instance_name ? instance_name : "";
    *state = calloc(1, fg_model.state_size);
    *name = (char*)malloc(strlen(nm) + 1);
    if (!*state || !*name) {
        free(*state);
        free(*name);
        return 0;
    }
    strcpy(*name, nm);
    fg_reset(*state);
    return 1;
}

int fgi_refuse_arrays(size_t n, const fg_call_t* call) {
    fg_logf(call, 2, "%s: got no array (NULL) for %zu value references, expected the value references and the values",
            call->fn, n);
    return 0;
}

void fgi_exit_initialization(void* state, const fg_call_t* call) {
    const char* refusal = fg_init_refusal(state);
    if (refusal) {
        fg_logf(call, 2, "initialization refused: %s", refusal);
        return;
    }
    fg_initialize(state, call);
}

/* "fmi2" or "fmi3": the prefix of the call's function, for the names of its siblings */
#define FGI_PREFIX(call) 4, (call)->fn

int fgi_do_step(void* state, int terminated, double t, double h, const fg_call_t* call) {
    const char* refusal = fg_init_refusal(state);
    if (refusal) {
        fg_logf(call, 2, "doStep at t = %.6g refused: the initialization was refused (%s); reset the instance and "
                "initialize it again", t, refusal);
        return FG_STEP_REFUSED;
    }
    if (terminated) {
        fg_logf(call, 2, "%s: called after %.*sTerminate; reset the instance (%.*sReset) first", call->fn,
                FGI_PREFIX(call), FGI_PREFIX(call));
        return FGI_STEP_ERROR;
    }
    if (!fg_built(state)) {
        fg_logf(call, 2, "%s: called before a successful %.*sExitInitializationMode", call->fn, FGI_PREFIX(call));
        return FGI_STEP_ERROR;
    }
    return fg_step(state, t, h, call);
}

/* --- FMU state ------------------------------------------------------------------------- */
/* A serialized state: the model's tag (8 bytes), the state's size (8), the format version (4),
 * the CRC-32C of the payload (4) and the build identity (8: FNV-1a of the FMU's GUID or
 * instantiation token, FG_GUID), then the payload (the state's bytes). The checksum refuses
 * every state whose bytes changed on a disk, a network or by hand (every error of up to 32 bits
 * in a row, and all but 1 in 2^32 of the others), the build identity a state of another build
 * of the same model; then the model's checks (fg_state_check) judge every field of it. */
#define FGI_HEADER 32
#define FGI_FORMAT 3u

/* CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), a byte at a time with a table made on
   the stack for the call (no global state; 2 K operations against the state's 75 K bytes) */
static unsigned fgi_crc32c(const unsigned char* bytes, size_t n) {
    unsigned table[256], crc = 0xFFFFFFFFu;
    for (unsigned b = 0; b < 256; b++) {
        unsigned r = b;
        for (int k = 0; k < 8; k++) r = (r >> 1) ^ (0x82F63B78u & (0u - (r & 1u)));
        table[b] = r;
    }
    for (size_t i = 0; i < n; i++) crc = table[(crc ^ bytes[i]) & 0xFFu] ^ (crc >> 8);
    return crc ^ 0xFFFFFFFFu;
}

/* the build identity: 64-bit FNV-1a of FG_GUID */
static unsigned long long fgi_build_id(void) {
    unsigned long long h = 0xcbf29ce484222325ull;
    for (const char* c = FG_GUID; *c; c++) h = (h ^ (unsigned char)*c) * 0x100000001b3ull;
    return h;
}

/* the model's checks of a saved state's fields: 0, or 1 (logged: the field and the reason) */
static int fgi_refuse_fields(const void* state, const void* saved, const fg_call_t* call) {
    fg_check_t check;
    check.failed = 0;
    check.why[0] = 0;
    fg_state_check(state, saved, &check);
    if (!check.failed) return 0;
    fg_logf(call, 2, "%s: refused the state: %s", call->fn, check.why);
    return 1;
}

int fgi_state_get(void** slot, const void* state, const fg_call_t* call) {
    void* copy = *slot ? *slot : malloc(fg_model.state_size);
    if (!copy) {
        fg_logf(call, 2, "%s: out of memory (%zu bytes)", call->fn, fg_model.state_size);
        return 1;
    }
    memcpy(copy, state, fg_model.state_size);
    *slot = copy;
    return 0;
}

int fgi_state_set(void* state, const void* saved, const fg_call_t* call) {
    if (!saved) {
        fg_logf(call, 2, "%s: got no state (NULL)", call->fn);
        return 1;
    }
    if (fgi_refuse_fields(state, saved, call)) return 1;
    memcpy(state, saved, fg_model.state_size);
    return 0;
}

size_t fgi_serialized_size(void) { return FGI_HEADER + fg_model.state_size; }

int fgi_state_serialize(const void* saved, unsigned char* bytes, size_t size, const fg_call_t* call) {
    unsigned long long n = fg_model.state_size;
    if (!saved || !bytes) {
        fg_logf(call, 2, "%s: got no %s (NULL)", call->fn, saved ? "buffer" : "state");
        return 1;
    }
    if (size < fgi_serialized_size()) {
        fg_logf(call, 2, "%s: the buffer is too small, expected %zu bytes", call->fn, fgi_serialized_size());
        return 1;
    }
    unsigned format = FGI_FORMAT, crc = fgi_crc32c((const unsigned char*)saved, fg_model.state_size);
    memcpy(bytes, fg_model.state_tag, 8);
    memcpy(bytes + 8, &n, 8);
    memcpy(bytes + 16, &format, 4);
    memcpy(bytes + 20, &crc, 4);
    unsigned long long build = fgi_build_id();
    memcpy(bytes + 24, &build, 8);
    memcpy(bytes + FGI_HEADER, saved, fg_model.state_size);
    return 0;
}

/* the state is checked in a heap copy (the controller's is large), then handed over */
int fgi_state_deserialize(const void* state, const unsigned char* bytes, size_t size, void** slot,
                          const fg_call_t* call) {
    unsigned long long stored = 0, build = 0;
    unsigned format = 0, crc = 0;
    if (bytes && size == fgi_serialized_size()) {
        memcpy(&stored, bytes + 8, 8);
        memcpy(&format, bytes + 16, 4);
        memcpy(&crc, bytes + 20, 4);
        memcpy(&build, bytes + 24, 8);
    }
    if (!bytes || size != fgi_serialized_size() || memcmp(bytes, fg_model.state_tag, 8) != 0 ||
        stored != fg_model.state_size) {
        fg_logf(call, 2, "%s: got bytes that are not a state of this FMU (%zu bytes, expected %zu)", call->fn, size,
                fgi_serialized_size());
        return 1;
    }
    if (format != FGI_FORMAT) {
        fg_logf(call, 2, "%s: got a state of format version %u, expected %u (saved by another release)", call->fn,
                format, FGI_FORMAT);
        return 1;
    }
    if (build != fgi_build_id()) {
        fg_logf(call, 2, "%s: got a state of another build (build identity %016llx, expected %016llx: this FMU's "
                "GUID / instantiation token '%s')", call->fn, build, fgi_build_id(), FG_GUID);
        return 1;
    }
    if (crc != fgi_crc32c(bytes + FGI_HEADER, fg_model.state_size)) {
        fg_logf(call, 2, "%s: the state's checksum (CRC-32C) does not match its bytes: they were changed after it "
                "was saved", call->fn);
        return 1;
    }
    void* probe = malloc(fg_model.state_size);
    if (!probe) {
        fg_logf(call, 2, "%s: out of memory (%zu bytes)", call->fn, fg_model.state_size);
        return 1;
    }
    memcpy(probe, bytes + FGI_HEADER, fg_model.state_size);
    if (fgi_refuse_fields(state, probe, call)) {
        free(probe);
        return 1;
    }
    if (*slot) {
        memcpy(*slot, probe, fg_model.state_size);
        free(probe);
    } else {
        *slot = probe;
    }
    return 0;
}
