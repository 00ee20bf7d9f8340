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
 * Prints "fuzz done: N operations, S steps taken" and exits 0 when nothing was found.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if FUZZ_FMI == 3
#include "fmi3Functions.h"
#else
#include "fmi2Functions.h"
#endif

static uint64_t rng = 88172645463325252ull;
static uint64_t next(void) { rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17; return rng; }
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

static unsigned long seen = 0;     /* characters of the messages read */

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
static void check_status(int st, const char* fn) {
    if (st < 0 || st > 4) { fprintf(stderr, "%s returned the status %d\n", fn, st); exit(3); }
}

#if FUZZ_FMI == 3
static void logger(fmi3InstanceEnvironment env, fmi3Status st, fmi3String cat, fmi3String msg) {
    (void)env; check_status(st, "a logged message"); seen += strlen(cat) + strlen(msg);
}
#else
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status st, fmi2String cat, fmi2String fmt, ...) {
    char text[16384];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    (void)env; check_status(st, "a logged message"); seen += strlen(name) + strlen(cat) + strlen(text);
}
#endif

#define MAXN 8
#define CHECK(call, fn) check_status((int)(call), fn)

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
    long operations = atol(argv[2]);
    unsigned nvar = (unsigned)atoi(argv[3]);
    const char* token = argv[4];
    long steps = 0, done = 0;
    unsigned vr[MAXN];
    double reals[MAXN];
    int ints[MAXN];
    const char* strs[MAXN];
    void* states[4] = {NULL, NULL, NULL, NULL};
    unsigned char bytes[1 << 17];
    size_t nbytes = 0;
    double t = 0.0;
#if FUZZ_FMI == 3
    bool bools[MAXN];
    fmi3Boolean a, b, e;
    fmi3Float64 last;
    /* instantiation refusals */
    if (fmi3InstantiateCoSimulation("i", "{not this token}", "", 0, 0, 0, 0, NULL, 0, NULL, logger, NULL) ||
        fmi3InstantiateCoSimulation("i", token, "", 0, 0, 1, 0, NULL, 0, NULL, logger, NULL) ||
        fmi3InstantiateModelExchange("i", token, "", 0, 0, NULL, logger) ||
        fmi3InstantiateScheduledExecution("i", token, "", 0, 0, NULL, logger, NULL, NULL, NULL)) {
        fprintf(stderr, "an instantiation that must be refused was not\n");
        return 4;
    }
    fmi3Instance c = fmi3InstantiateCoSimulation("i", token, "", 0, below(2), 0, 0, NULL, 0, NULL, logger, NULL);
#else
    int bools[MAXN];
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    if (fmi2Instantiate("i", fmi2CoSimulation, "{not this GUID}", "", &cb, 0, 0) ||
        fmi2Instantiate("i", fmi2ModelExchange, token, "", &cb, 0, 0)) {
        fprintf(stderr, "an instantiation that must be refused was not\n");
        return 4;
    }
    fmi2Component c = fmi2Instantiate("i", fmi2CoSimulation, token, "", &cb, 0, below(2));
#endif
    if (!c) { fprintf(stderr, "instantiation failed\n"); return 4; }
    for (long k = 0; k < operations; k++, done++) {
        size_t n = below(MAXN + 1), nv = below(5) ? n : below(MAXN + 1);
        for (size_t i = 0; i < MAXN; i++) {
            vr[i] = any_vr(nvar); reals[i] = any_double(); ints[i] = (int)(next() % 11) - 3;
            bools[i] = below(2); strs[i] = any_string();
        }
        int null_arrays = below(25) == 0;
        /* the arrays as long as the call says: n value references, nv (FMI 3) or n values */
        size_t nvals = FUZZ_FMI == 3 ? nv : n;
        unsigned* v = null_arrays && below(2) ? NULL : (unsigned*)exact(vr, n * sizeof vr[0]);
        double* vreal = (double*)exact(reals, nvals * sizeof reals[0]);
        int* vint = (int*)exact(ints, nvals * sizeof ints[0]);
        void* vbool = exact(bools, nvals * sizeof bools[0]);
        const char** vstr = (const char**)exact(strs, nvals * sizeof strs[0]);
        unsigned op = below(20);
#if FUZZ_FMI == 3
        switch (op) {
            case 0: case 1: CHECK(fmi3SetFloat64(c, v, n, null_arrays ? NULL : vreal, nv), "fmi3SetFloat64"); break;
            case 2: CHECK(fmi3GetFloat64(c, v, n, null_arrays ? NULL : vreal, nv), "fmi3GetFloat64"); break;
            case 3: CHECK(fmi3SetInt32(c, v, n, vint, nv), "fmi3SetInt32"); break;
            case 4: CHECK(fmi3GetInt32(c, v, n, vint, nv), "fmi3GetInt32"); break;
            case 5: CHECK(fmi3SetBoolean(c, v, n, (const bool*)vbool, nv), "fmi3SetBoolean"); break;
            case 6: CHECK(fmi3GetBoolean(c, v, n, (bool*)vbool, nv), "fmi3GetBoolean"); break;
            case 7: CHECK(fmi3SetString(c, v, n, vstr, nv), "fmi3SetString"); break;
            case 8:
                for (size_t i = 0; i < nvals; i++) vstr[i] = NULL;
                if (fmi3GetString(c, v, n, vstr, nv) == fmi3OK)
                    for (size_t i = 0; i < nvals; i++) seen += vstr[i] ? strlen(vstr[i]) : 0;
                break;
            case 9: CHECK(fmi3EnterInitializationMode(c, 0, 0.0, below(3) ? 0.0 : any_double(), 0, 0.0), "enter"); break;
            case 10: CHECK(fmi3ExitInitializationMode(c), "fmi3ExitInitializationMode"); break;
            case 11: case 12: case 13: {
                double h = below(4) ? 1e-3 : any_double();
                double at = below(4) ? t : any_double();
                int st = fmi3DoStep(c, at, h, 1, &a, &b, &e, &last);
                check_status(st, "fmi3DoStep");
                if (st <= fmi3Warning) { steps++; t = at + h; }
                break;
            }
            case 14: CHECK(below(2) ? fmi3Terminate(c) : fmi3Reset(c), "terminate/reset"); t = 0.0; break;
            case 15: {
                int slot = below(4);
                CHECK(fmi3GetFMUState(c, &states[slot]), "fmi3GetFMUState");
                break;
            }
            case 16: {
                int slot = below(4);
                CHECK(fmi3SetFMUState(c, states[slot]), "fmi3SetFMUState");
                if (below(3) == 0) CHECK(fmi3FreeFMUState(c, &states[slot]), "fmi3FreeFMUState");
                break;
            }
            case 17: {
                int slot = below(4);
                size_t size = 0;
                CHECK(fmi3SerializedFMUStateSize(c, states[slot], &size), "fmi3SerializedFMUStateSize");
                if (size > sizeof bytes) { fprintf(stderr, "a serialized state of %zu bytes\n", size); return 5; }
                size_t room = below(4) ? size : below((unsigned)size + 1);
                unsigned char* out = (unsigned char*)exact(bytes, room);
                if (fmi3SerializeFMUState(c, states[slot], out, room) == fmi3OK) { memcpy(bytes, out, size); nbytes = size; }
                break;
            }
            case 18: {
                int slot = below(4);
                size_t size = nbytes;
                if (below(2) && nbytes) {
                    for (int j = 0, m = below(4); j < m; j++) bytes[below((unsigned)nbytes)] ^= (unsigned char)(1 + below(255));
                }
                if (below(5) == 0) size = below((unsigned)sizeof bytes);
                CHECK(fmi3DeserializeFMUState(c, (const fmi3Byte*)exact(bytes, size), size, &states[slot]),
                      "fmi3DeserializeFMUState");
                break;
            }
            default: {
                size_t count = 0;
                CHECK(fmi3GetNumberOfContinuousStates(c, &count), "fmi3GetNumberOfContinuousStates");
                CHECK(fmi3GetFloat32(c, vr, n, NULL, nv), "fmi3GetFloat32");
                CHECK(fmi3EnterEventMode(c), "fmi3EnterEventMode");
                CHECK(fmi3SetDebugLogging(c, below(2), 0, NULL), "fmi3SetDebugLogging");
            }
        }
#else
        (void)nv;
        switch (op) {
            case 0: case 1: CHECK(fmi2SetReal(c, v, n, null_arrays ? NULL : vreal), "fmi2SetReal"); break;
            case 2: CHECK(fmi2GetReal(c, v, n, null_arrays ? NULL : vreal), "fmi2GetReal"); break;
            case 3: CHECK(fmi2SetInteger(c, v, n, vint), "fmi2SetInteger"); break;
            case 4: CHECK(fmi2GetInteger(c, v, n, vint), "fmi2GetInteger"); break;
            case 5: CHECK(fmi2SetBoolean(c, v, n, (const fmi2Boolean*)vbool), "fmi2SetBoolean"); break;
            case 6: CHECK(fmi2GetBoolean(c, v, n, (fmi2Boolean*)vbool), "fmi2GetBoolean"); break;
            case 7: CHECK(fmi2SetString(c, v, n, vstr), "fmi2SetString"); break;
            case 8:
                for (size_t i = 0; i < nvals; i++) vstr[i] = NULL;
                if (fmi2GetString(c, v, n, vstr) == fmi2OK)
                    for (size_t i = 0; i < nvals; i++) seen += vstr[i] ? strlen(vstr[i]) : 0;
                break;
            case 9:
                CHECK(fmi2SetupExperiment(c, 0, 0.0, below(3) ? 0.0 : any_double(), 0, 0.0), "setup");
                CHECK(fmi2EnterInitializationMode(c), "fmi2EnterInitializationMode");
                break;
            case 10: CHECK(fmi2ExitInitializationMode(c), "fmi2ExitInitializationMode"); break;
            case 11: case 12: case 13: {
                double h = below(4) ? 1e-3 : any_double();
                double at = below(4) ? t : any_double();
                int st = fmi2DoStep(c, at, h, 1);
                check_status(st, "fmi2DoStep");
                if (st <= fmi2Warning) { steps++; t = at + h; }
                break;
            }
            case 14: CHECK(below(2) ? fmi2Terminate(c) : fmi2Reset(c), "terminate/reset"); t = 0.0; break;
            case 15: {
                int slot = below(4);
                CHECK(fmi2GetFMUstate(c, &states[slot]), "fmi2GetFMUstate");
                break;
            }
            case 16: {
                int slot = below(4);
                CHECK(fmi2SetFMUstate(c, states[slot]), "fmi2SetFMUstate");
                if (below(3) == 0) CHECK(fmi2FreeFMUstate(c, &states[slot]), "fmi2FreeFMUstate");
                break;
            }
            case 17: {
                int slot = below(4);
                size_t size = 0;
                CHECK(fmi2SerializedFMUstateSize(c, states[slot], &size), "fmi2SerializedFMUstateSize");
                if (size > sizeof bytes) { fprintf(stderr, "a serialized state of %zu bytes\n", size); return 5; }
                size_t room = below(4) ? size : below((unsigned)size + 1);
                fmi2Byte* out = (fmi2Byte*)exact(bytes, room);
                if (fmi2SerializeFMUstate(c, states[slot], out, room) == fmi2OK) { memcpy(bytes, out, size); nbytes = size; }
                break;
            }
            case 18: {
                int slot = below(4);
                size_t size = nbytes;
                if (below(2) && nbytes) {
                    for (int j = 0, m = below(4); j < m; j++) bytes[below((unsigned)nbytes)] ^= (unsigned char)(1 + below(255));
                }
                if (below(5) == 0) size = below((unsigned)sizeof bytes);
                CHECK(fmi2DeSerializeFMUstate(c, (const fmi2Byte*)exact(bytes, size), size, &states[slot]),
                      "fmi2DeSerializeFMUstate");
                break;
            }
            default: {
                fmi2Real time;
                fmi2Boolean terminated;
                fmi2Status status;
                CHECK(fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &time), "fmi2GetRealStatus");
                CHECK(fmi2GetBooleanStatus(c, fmi2Terminated, &terminated), "fmi2GetBooleanStatus");
                CHECK(fmi2GetStatus(c, fmi2DoStepStatus, &status), "fmi2GetStatus");
                CHECK(fmi2SetDebugLogging(c, below(2), 0, NULL), "fmi2SetDebugLogging");
                CHECK(fmi2GetDirectionalDerivative(c, vr, n, vr, n, reals, reals), "fmi2GetDirectionalDerivative");
            }
        }
#endif
        release();
    }
    for (int slot = 0; slot < 4; slot++) {
#if FUZZ_FMI == 3
        fmi3FreeFMUState(c, &states[slot]);
#else
        fmi2FreeFMUstate(c, &states[slot]);
#endif
    }
#if FUZZ_FMI == 3
    fmi3FreeInstance(c);
#else
    fmi2FreeInstance(c);
#endif
    printf("fuzz done: %ld operations, %ld steps taken (%lu characters of messages read)\n", done, steps, seen);
    return 0;
}
