/* A lifecycle host for the native FMUs (tests/test_native_valgrind.py): compiled together with
 * an FMU's sources/ (its model and the FMI glue) with FUZZ_FMI 2 or 3, and run under valgrind's
 * memcheck. Each cycle: instantiate, initialize, set the Real inputs, step, get the FMU state,
 * serialize it, deserialize it (into a new state and into the one got), set it, step again,
 * reset, initialize and step once more, terminate, free the states and the instance.
 *
 *   native_lifecycle_host CYCLES TOKEN VR...         VR: the FMU's Real inputs' value references
 *   native_lifecycle_host --leak CYCLES TOKEN VR...  the negative control: the last instance is
 *                                                    not freed (a definite leak valgrind must see)
 *
 * Prints "lifecycle done: N cycles, S steps" and exits 0 when every call answered as it must.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if FUZZ_FMI == 3
#include "fmi3Functions.h"
#else
#include "fmi2Functions.h"
#endif

static int failures = 0;
static void expect(int status, int allowed, const char* what) {
    if (status > allowed) {
        fprintf(stderr, "%s returned %d\n", what, status);
        failures++;
    }
}

#include "fmi_host_calls.h"

#if FUZZ_FMI == 3
static void logger(fmi3InstanceEnvironment env, fmi3Status st, fmi3String cat, fmi3String msg) {
    (void)env; (void)st; (void)cat; (void)msg;
}
static instance_t instantiate(const char* token) {
    return fmi3InstantiateCoSimulation("l", token, "", 0, 0, 0, 0, NULL, 0, NULL, logger, NULL);
}
static void initialize(instance_t c) {
    expect(fmi3EnterInitializationMode(c, 0, 0.0, 0.0, 0, 0.0), fmi3OK, "fmi3EnterInitializationMode");
    expect(fmi3ExitInitializationMode(c), fmi3OK, "fmi3ExitInitializationMode");
}
#define STEP_OK fmi3Warning
#define SET_REAL(c, v, n, x) fmi3SetFloat64(c, v, n, x, n)
#define GET_REAL(c, v, n, x) fmi3GetFloat64(c, v, n, x, n)
#else
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status st, fmi2String cat, fmi2String fmt, ...) {
    (void)env; (void)name; (void)st; (void)cat; (void)fmt;
}
static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
static instance_t instantiate(const char* token) {
    return fmi2Instantiate("l", fmi2CoSimulation, token, "", &callbacks, 0, 0);
}
static void initialize(instance_t c) {
    expect(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), fmi2OK, "fmi2SetupExperiment");
    expect(fmi2EnterInitializationMode(c), fmi2OK, "fmi2EnterInitializationMode");
    expect(fmi2ExitInitializationMode(c), fmi2OK, "fmi2ExitInitializationMode");
}
#define STEP_OK fmi2OK
#define SET_REAL(c, v, n, x) fmi2SetReal(c, v, n, x)
#define GET_REAL(c, v, n, x) fmi2GetReal(c, v, n, x)
#endif

#define MAXVR 16

int main(int argc, char** argv) {
    int leak = argc > 1 && !strcmp(argv[1], "--leak");
    argv += leak;
    argc -= leak;
    if (argc < 3) { fprintf(stderr, "usage: %s [--leak] CYCLES TOKEN VR...\n", argv[0]); return 2; }
    long cycles = atol(argv[1]), steps = 0;
    const char* token = argv[2];
    unsigned vr[MAXVR];
    size_t n = 0;
    for (int i = 3; i < argc && n < MAXVR; i++) vr[n++] = (unsigned)strtoul(argv[i], NULL, 10);
    double inputs[MAXVR], outputs[MAXVR];
    const double h = 1e-3;
    for (long k = 0; k < cycles; k++) {
        instance_t c = instantiate(token);
        if (!c) { fprintf(stderr, "instantiation %ld failed\n", k); return 4; }
        initialize(c);
        double t = 0.0;
        for (int s = 0; s < 3; s++, t += h) {
            for (size_t i = 0; i < n; i++) inputs[i] = 0.01 * (double)(s + 1) * (double)(i + 1);
            expect(SET_REAL(c, vr, n, inputs), 0, "set inputs");
            expect(do_step(c, t, h), STEP_OK, "doStep");
            steps++;
        }
        void *got = NULL, *read = NULL;
        size_t size = 0;
        expect(GET_STATE(c, &got), 0, "get FMU state");
        expect(STATE_SIZE(c, got, &size), 0, "serialized FMU state size");
        unsigned char* bytes = (unsigned char*)malloc(size);
        if (!bytes) return 6;
        expect(SERIALIZE(c, got, bytes, size), 0, "serialize FMU state");
        expect(DESERIALIZE(c, bytes, size, &read), 0, "deserialize FMU state (new)");
        expect(DESERIALIZE(c, bytes, size, &got), 0, "deserialize FMU state (into the one got)");
        expect(do_step(c, t, h), STEP_OK, "doStep");
        expect(SET_STATE(c, read), 0, "set FMU state");
        expect(do_step(c, t, h), STEP_OK, "doStep after the state was set");
        expect(GET_REAL(c, vr, n, outputs), 0, "get Reals");
        steps += 2;
        free(bytes);
        expect(RESET(c), 0, "reset");
        initialize(c);
        expect(do_step(c, 0.0, h), STEP_OK, "doStep after reset");
        steps++;
        expect(TERMINATE(c), 0, "terminate");
        expect(FREE_STATE(c, &got), 0, "free FMU state");
        expect(FREE_STATE(c, &read), 0, "free FMU state");
        if (!(leak && k == cycles - 1)) FREE_INSTANCE(c);
    }
    printf("lifecycle done: %ld cycles, %ld steps, %d failures\n", cycles, steps, failures);
    return failures ? 3 : 0;
}
