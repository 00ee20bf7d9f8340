/* A fuzzing host for the native FMUs (tests/test_native_sanitizers.py): compiled together with
 * an FMU's sources/ (its model and the FMI glue), with FUZZ_FMI 2 or 3, under ASan/UBSan or
 * valgrind. It calls the FMU's FMI functions in random orders with random arguments: value
 * references in and far out of range, every variable kind, values NaN, +-inf, huge, -0.0,
 * counts that do not match, NULL arrays, strings too long or NULL, doStep at any time with
 * any t and h, terminate, reset, FMU states saved, restored and freed, serialized bytes cut,
 * mutated and made up. What the FMU returns is read (every string up to its end); a status
 * outside the FMI's is an error. Every array and byte buffer handed to the FMU is a heap block of
 * exactly the length the call gives, so that a read or write past it is seen. Every instance
 * and state is freed at the end (leak checks).
 *
 *   native_fuzz_host SEED OPERATIONS NVAR TOKEN   the fuzz (NVAR: the model's value references)
 *   native_fuzz_host --overflow                   the negative control: one heap read past a
 *                                                 block, which the sanitizer or valgrind must report
 *
 * With FUZZ_LIBFUZZER (clang -fsanitize=fuzzer; tests/test_native_fuzz.py, bench/fuzz_native.py)
 * it is a libFuzzer target instead: the input is the random stream, over 1 to 3 instances at
 * once, and one more kind of operation re-seals a state with changed payload bytes (its CRC-32C
 * recomputed) so that the model's field checks, not the checksum, judge it. FUZZ_PLANTED adds
 * the negative control: a heap read past a block behind a one-byte guard.
 *
 * Prints "fuzz done: N operations, S steps taken" and exits 0 when nothing was found. The FMI
 * version's calls are the adapters below (one per kind of call); the fuzz itself is one loop.
 */
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if FUZZ_FMI == 3
#include "fmi3Functions.h"
#else
#include "fmi2Functions.h"
#endif

#ifdef FUZZ_LIBFUZZER
/* libFuzzer's input is the random stream: 2 bytes a number (what below() needs), 0 once it is
   used up (the run ends) */
static const uint8_t* input;
static size_t input_left;
static uint64_t next(void) {
    uint64_t v = 0;
    size_t n = input_left < 2 ? input_left : 2;
    memcpy(&v, input, n);
    input += n;
    input_left -= n;
    return v;
}
#else
static uint64_t rng = 88172645463325252ull;
static uint64_t next(void) { rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17; return rng; }
#endif
static unsigned below(unsigned n) { return (unsigned)(next() % n); }

static double any_double(void) {
    static const double special[] = {0.0, -0.0, 1.0, -1.0, 0.5, 1e-3, 1e-4, 2.0, 1e100, -1e100, 1e300, -1e300,
                                     5e-324, 1.7976931348623157e308};
    switch (below(6)) {
        case 0: return NAN;
        case 1: return below(2) ? INFINITY : -INFINITY;
        case 2: return special[below(sizeof special / sizeof special[0])];
        default: return ((double)(next() % 2000001) - 1000000.0) / 250000.0;
    }
}

static unsigned any_vr(unsigned nvar) {
    switch (below(10)) {
        case 0: return 0xFFFFFFFFu;
        case 1: return 0x80000000u + below(4);
        case 2: return nvar + below(4);
        default: return below(nvar);
    }
}

static const char* any_string(void) {
    static char long_text[700];
    static const char* texts[] = {"", "rise", "robust", "model", "floored", "theorem", "sampled", "euler", "rk4",
                                  "matched", "%s%s%s%n", "x\n'\"\\"};
    if (below(8) == 0) {
        memset(long_text, 'y', sizeof long_text - 1);
        long_text[below(sizeof long_text)] = 0;
        return long_text;
    }
    if (below(10) == 0) return NULL;
    return texts[below(sizeof texts / sizeof texts[0])];
}

static unsigned long seen = 0;     /* characters of the messages and strings read */
static void check_status(int st, const char* fn) {
    if (st < 0 || st > 4) { fprintf(stderr, "%s returned the status %d\n", fn, st); exit(3); }
}
#define CHECK(call, fn) check_status((int)(call), fn)

/* a heap copy of the first `size` bytes of `from` (the FMU must not go past it); freed by release */
static void* blocks[8];
static int nblocks = 0;
static void* exact(const void* from, size_t size) {
    void* block = malloc(size ? size : 1);
    if (!block) { fprintf(stderr, "out of memory\n"); exit(6); }
    memcpy(block, from, size);
    blocks[nblocks++] = block;
    return block;
}
static void release(void) {
    while (nblocks) free(blocks[--nblocks]);
}

/* --- the FMI version's calls: instantiation, variables, lifecycle, FMU state ------------- */
#include "fmi_host_calls.h"

#if FUZZ_FMI == 3
typedef bool boolean_t;
#define OK fmi3OK
#define WARNING fmi3Warning
static void logger(fmi3InstanceEnvironment env, fmi3Status st, fmi3String cat, fmi3String msg) {
    (void)env; check_status(st, "a logged message"); seen += strlen(cat) + strlen(msg);
}
/* the instantiations that must be refused: 1 if one was not */
static int refusals_fail(const char* token) {
    return fmi3InstantiateCoSimulation("i", "{not this token}", "", 0, 0, 0, 0, NULL, 0, NULL, logger, NULL) ||
           fmi3InstantiateCoSimulation("i", token, "", 0, 0, 1, 0, NULL, 0, NULL, logger, NULL) ||
           fmi3InstantiateModelExchange("i", token, "", 0, 0, NULL, logger) ||
           fmi3InstantiateScheduledExecution("i", token, "", 0, 0, NULL, logger, NULL, NULL, NULL);
}
static instance_t instantiate(const char* token, int logging) {
    return fmi3InstantiateCoSimulation("i", token, "", 0, logging, 0, 0, NULL, 0, NULL, logger, NULL);
}
#define SET_REAL(c, v, n, x, nv) fmi3SetFloat64(c, v, n, x, nv)
#define GET_REAL(c, v, n, x, nv) fmi3GetFloat64(c, v, n, x, nv)
#define SET_INT(c, v, n, x, nv) fmi3SetInt32(c, v, n, x, nv)
#define GET_INT(c, v, n, x, nv) fmi3GetInt32(c, v, n, x, nv)
#define SET_BOOL(c, v, n, x, nv) fmi3SetBoolean(c, v, n, x, nv)
#define GET_BOOL(c, v, n, x, nv) fmi3GetBoolean(c, v, n, x, nv)
#define SET_STRING(c, v, n, x, nv) fmi3SetString(c, v, n, x, nv)
#define GET_STRING(c, v, n, x, nv) fmi3GetString(c, v, n, x, nv)
static int enter_initialization(instance_t c, double start) {
    return fmi3EnterInitializationMode(c, 0, 0.0, start, 0, 0.0);
}
#define EXIT_INITIALIZATION fmi3ExitInitializationMode
static void the_rest(instance_t c, const unsigned* vr, size_t n) {
    size_t count = 0;
    CHECK(fmi3GetNumberOfContinuousStates(c, &count), "fmi3GetNumberOfContinuousStates");
    CHECK(fmi3GetFloat32(c, vr, n, NULL, n), "fmi3GetFloat32");
    CHECK(fmi3EnterEventMode(c), "fmi3EnterEventMode");
    CHECK(fmi3SetDebugLogging(c, below(2), 0, NULL), "fmi3SetDebugLogging");
}
#else
typedef fmi2Boolean boolean_t;
#define OK fmi2OK
#define WARNING fmi2Warning
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status st, fmi2String cat, fmi2String fmt, ...) {
    char text[16384];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    (void)env; check_status(st, "a logged message"); seen += strlen(name) + strlen(cat) + strlen(text);
}
static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
static int refusals_fail(const char* token) {
    return fmi2Instantiate("i", fmi2CoSimulation, "{not this GUID}", "", &callbacks, 0, 0) ||
           fmi2Instantiate("i", fmi2ModelExchange, token, "", &callbacks, 0, 0);
}
static instance_t instantiate(const char* token, int logging) {
    return fmi2Instantiate("i", fmi2CoSimulation, token, "", &callbacks, 0, logging);
}
/* FMI 2 has no count of values beside the count of value references */
#define SET_REAL(c, v, n, x, nv) fmi2SetReal(c, v, n, x)
#define GET_REAL(c, v, n, x, nv) fmi2GetReal(c, v, n, x)
#define SET_INT(c, v, n, x, nv) fmi2SetInteger(c, v, n, x)
#define GET_INT(c, v, n, x, nv) fmi2GetInteger(c, v, n, x)
#define SET_BOOL(c, v, n, x, nv) fmi2SetBoolean(c, v, n, x)
#define GET_BOOL(c, v, n, x, nv) fmi2GetBoolean(c, v, n, x)
#define SET_STRING(c, v, n, x, nv) fmi2SetString(c, v, n, x)
#define GET_STRING(c, v, n, x, nv) fmi2GetString(c, v, n, x)
static int enter_initialization(instance_t c, double start) {
    CHECK(fmi2SetupExperiment(c, 0, 0.0, start, 0, 0.0), "fmi2SetupExperiment");
    return fmi2EnterInitializationMode(c);
}
#define EXIT_INITIALIZATION fmi2ExitInitializationMode
static void the_rest(instance_t c, const unsigned* vr, size_t n) {
    fmi2Real time;
    fmi2Boolean terminated;
    fmi2Status status;
    double values[8] = {0};
    CHECK(fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &time), "fmi2GetRealStatus");
    CHECK(fmi2GetBooleanStatus(c, fmi2Terminated, &terminated), "fmi2GetBooleanStatus");
    CHECK(fmi2GetStatus(c, fmi2DoStepStatus, &status), "fmi2GetStatus");
    CHECK(fmi2SetDebugLogging(c, below(2), 0, NULL), "fmi2SetDebugLogging");
    CHECK(fmi2GetDirectionalDerivative(c, vr, n, vr, n, values, values), "fmi2GetDirectionalDerivative");
}
#endif

/* --- the fuzz ------------------------------------------------------------------------------ */
#define MAXN 8

/* CRC-32C, as the glue seals a serialized state (bytes 20 .. 24 of its header, over the payload
   from byte 32): a fuzzed state re-sealed gets past the checksum to the field checks */
#define STATE_HEADER 32
static unsigned crc32c(const unsigned char* bytes, size_t n) {
    unsigned crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; i++) {
        crc ^= bytes[i];
        for (int k = 0; k < 8; k++) crc = (crc >> 1) ^ (0x82F63B78u & (0u - (crc & 1u)));
    }
    return crc ^ 0xFFFFFFFFu;
}

/* one instance under fuzz and what the fuzz keeps for it */
typedef struct {
    instance_t c;
    void* states[4];
    unsigned char bytes[1 << 17];
    size_t nbytes;
    double t;
} target_t;

static long steps = 0;

/* one FMI call (or a few) on the target with random arguments; 0, or an exit code */
static int operation(target_t* x, unsigned nvar) {
    instance_t c = x->c;
    unsigned vr[MAXN];
    double reals[MAXN];
    int ints[MAXN];
    boolean_t bools[MAXN];
    const char* strs[MAXN];
    size_t n = below(MAXN + 1), nv = below(5) ? n : below(MAXN + 1);
    memset(vr, 0, sizeof vr); memset(reals, 0, sizeof reals); memset(ints, 0, sizeof ints);
    memset(bools, 0, sizeof bools); memset(strs, 0, sizeof strs);
    for (size_t i = 0; i < (n > nv ? n : nv); i++) {  /* the entries a call may read */
        vr[i] = any_vr(nvar); reals[i] = any_double(); ints[i] = (int)(next() % 11) - 3;
        bools[i] = below(2); strs[i] = any_string();
    }
    /* the arrays as long as the call says: n value references, nv (FMI 3) or n values */
    size_t nvals = FUZZ_FMI == 3 ? nv : n;
    int null_arrays = below(25) == 0;
    unsigned* v = null_arrays && below(2) ? NULL : (unsigned*)exact(vr, n * sizeof vr[0]);
    double* vreal = null_arrays ? NULL : (double*)exact(reals, nvals * sizeof reals[0]);
    int* vint = (int*)exact(ints, nvals * sizeof ints[0]);
    boolean_t* vbool = (boolean_t*)exact(bools, nvals * sizeof bools[0]);
    const char** vstr = (const char**)exact(strs, nvals * sizeof strs[0]);
    int slot = below(4);
    switch (below(21)) {
        case 0: case 1: CHECK(SET_REAL(c, v, n, vreal, nv), "set Float64"); break;
        case 2: CHECK(GET_REAL(c, v, n, vreal, nv), "get Float64"); break;
        case 3: CHECK(SET_INT(c, v, n, vint, nv), "set Int32"); break;
        case 4: CHECK(GET_INT(c, v, n, vint, nv), "get Int32"); break;
        case 5: CHECK(SET_BOOL(c, v, n, vbool, nv), "set Boolean"); break;
        case 6: CHECK(GET_BOOL(c, v, n, vbool, nv), "get Boolean"); break;
        case 7: CHECK(SET_STRING(c, v, n, vstr, nv), "set String"); break;
        case 8:
            for (size_t i = 0; i < nvals; i++) vstr[i] = NULL;
            if (GET_STRING(c, v, n, vstr, nv) == OK)
                for (size_t i = 0; i < nvals; i++) seen += vstr[i] ? strlen(vstr[i]) : 0;
            break;
        case 9: CHECK(enter_initialization(c, below(3) ? 0.0 : any_double()), "enter initialization"); break;
        case 10: CHECK(EXIT_INITIALIZATION(c), "exit initialization"); break;
        case 11: case 12: case 13: {
            double h = below(4) ? 1e-3 : any_double(), at = below(4) ? x->t : any_double();
            int st = do_step(c, at, h);
            check_status(st, "doStep");
            if (st <= WARNING) { steps++; x->t = at + h; }
            break;
        }
        case 14: CHECK(below(2) ? TERMINATE(c) : RESET(c), "terminate / reset"); x->t = 0.0; break;
        case 15: CHECK(GET_STATE(c, &x->states[slot]), "get FMU state"); break;
        case 16:
            CHECK(SET_STATE(c, x->states[slot]), "set FMU state");
            if (below(3) == 0) CHECK(FREE_STATE(c, &x->states[slot]), "free FMU state");
            break;
        case 17: {
            size_t size = 0;
            CHECK(STATE_SIZE(c, x->states[slot], &size), "serialized FMU state size");
            if (size > sizeof x->bytes) { fprintf(stderr, "a serialized state of %zu bytes\n", size); return 5; }
            size_t room = below(4) ? size : below((unsigned)size + 1);
            unsigned char* out = (unsigned char*)exact(x->bytes, room);
            if (SERIALIZE(c, x->states[slot], out, room) == OK) { memcpy(x->bytes, out, size); x->nbytes = size; }
            break;
        }
        case 18: {
            size_t size = x->nbytes;
            if (below(2) && x->nbytes)
                for (int j = 0, m = below(4); j < m; j++)
                    x->bytes[below((unsigned)x->nbytes)] ^= (unsigned char)(1 + below(255));
            if (below(5) == 0) size = below((unsigned)sizeof x->bytes);
            CHECK(DESERIALIZE(c, exact(x->bytes, size), size, &x->states[slot]), "deserialize FMU state");
            break;
        }
        case 19: {  /* a few payload bytes changed and the state re-sealed: the field checks judge it */
            if (x->nbytes <= STATE_HEADER) break;
            size_t payload = x->nbytes - STATE_HEADER;
            for (int j = 0, m = 1 + below(4); j < m; j++) {
                size_t at = STATE_HEADER + (below(4) ? below((unsigned)payload) : below(64) * 4 % payload);
                x->bytes[at] = (unsigned char)next();
            }
            unsigned crc = crc32c(x->bytes + STATE_HEADER, payload);
            memcpy(x->bytes + 20, &crc, 4);
            if (DESERIALIZE(c, exact(x->bytes, x->nbytes), x->nbytes, &x->states[slot]) == OK) {
                CHECK(SET_STATE(c, x->states[slot]), "set a re-sealed FMU state");
                int st = do_step(c, x->t, 1e-3);
                check_status(st, "doStep after a re-sealed state");
            }
            break;
        }
        default: the_rest(c, vr, n);
    }
    release();
    return 0;
}

static void finish(target_t* x) {
    for (int slot = 0; slot < 4; slot++) FREE_STATE(x->c, &x->states[slot]);
    FREE_INSTANCE(x->c);
}

#ifdef FUZZ_LIBFUZZER
/* libFuzzer: the first 2 bytes choose the number of instances (1 .. 3) and whether the first
   logs; the rest drives operations on them, each on an instance the stream picks, until it is
   used up (at most 400 operations) */
#ifndef FUZZ_NVAR
#define FUZZ_NVAR 64
#endif
static target_t targets[3];
int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
#ifdef FUZZ_PLANTED
    /* the negative control: a read past a heap block behind a one-byte guard the fuzzer must find */
    if (size >= 2 && data[0] == 'F') {
        volatile char* block = (volatile char*)malloc(16);
        seen += (unsigned long)block[16];
        free((void*)block);
    }
#endif
    input = data;
    input_left = size;
    unsigned ninst = 1 + below(3);
    for (unsigned i = 0; i < ninst; i++) {
        memset(&targets[i], 0, sizeof targets[i]);
        targets[i].c = instantiate(FG_GUID, i == 0 && below(2));
        if (!targets[i].c) { fprintf(stderr, "instantiation failed\n"); abort(); }
    }
    for (int k = 0; k < 400 && input_left > 0; k++) {
        int rc = operation(&targets[below(ninst)], FUZZ_NVAR);
        if (rc) abort();
    }
    for (unsigned i = 0; i < ninst; i++) finish(&targets[i]);
    return 0;
}
#else
int main(int argc, char** argv) {
    if (argc == 2 && !strcmp(argv[1], "--overflow")) {
        volatile char* block = (volatile char*)malloc(16);
        char c = block[16];  /* the planted error */
        printf("read %d\n", c);
        free((void*)block);
        return 0;
    }
    if (argc != 5) { fprintf(stderr, "usage: %s SEED OPERATIONS NVAR TOKEN\n", argv[0]); return 2; }
    rng += strtoull(argv[1], NULL, 10) * 2654435761ull;
    long operations = atol(argv[2]), done = 0;
    unsigned nvar = (unsigned)atoi(argv[3]);
    const char* token = argv[4];
    if (refusals_fail(token)) { fprintf(stderr, "an instantiation that must be refused was not\n"); return 4; }
    static target_t x;
    x.c = instantiate(token, below(2));
    if (!x.c) { fprintf(stderr, "instantiation failed\n"); return 4; }
    for (long k = 0; k < operations; k++, done++) {
        int rc = operation(&x, nvar);
        if (rc) return rc;
    }
    finish(&x);
    printf("fuzz done: %ld operations, %ld steps taken (%lu characters of messages read)\n", done, steps, seen);
    return 0;
}
#endif
