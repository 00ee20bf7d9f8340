/* A small FMI host in C: loads FMU binaries (FMI 2 or FMI 3 co-simulation; dlopen, or LoadLibrary
 * on Windows), couples them at a fixed step in Gauss-Seidel order, drives their inputs from other
 * components' outputs or from a recorded trace, and writes the recorded variables of every step.
 * It is compiled for every platform the native FMUs carry a binary for
 * (harness/engines/platform_host.py builds it, writes its job and runs it: natively, under wine or
 * under qemu) and has no dependency but the C library.
 *
 *   fmi_host JOB OUT [JOB OUT ...]    the jobs one after the other, in one process (one start of
 *                                     wine or qemu for all of them)
 *
 * JOB is a text file, one directive a line (numbers in hex are the IEEE 754 bits of a double,
 * 16 hex digits, so that no value is rounded on its way in or out):
 *
 *   fmi-host 1                                 the format
 *   step HEX                                   the communication step h
 *   steps N                                    the number of steps (t_k = k h)
 *   component FMI TOKEN PATH                   FMI 2 or 3, the GUID / instantiation token, the binary
 *   refuse C                                   component C must refuse another token (instantiation NULL)
 *   set C r VR HEX | set C i VR INT | set C b VR 0|1 | set C s VR TEXT    before initialization
 *   input C VR trace COL | input C VR C2 VR2  C's input VR from trace column COL or C2's output VR2
 *   output C r VR | output C i VR              an output read after every step of C
 *   record C in|r|i VR                         a column of OUT: an input (the value set), an output
 *   trace NCOLS                                then `steps` lines of NCOLS HEX values
 *
 * OUT gets one line per step: the recorded columns, HEX for a Real, decimal for an Integer. Every
 * byte of JOB is checked (a bad line: exit 2, naming it); an FMI call that returns more than
 * Warning stops the run (exit 3, naming the component, the function, the step and the status);
 * a binary that does not load or lacks a function: exit 4; a token that should be refused and
 * was not: exit 5.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
typedef HMODULE lib_t;
static lib_t lib_open(const char* path) { return LoadLibraryA(path); }
static void* lib_sym(lib_t lib, const char* name) { return (void*)(size_t)GetProcAddress(lib, name); }
#else
#include <dlfcn.h>
typedef void* lib_t;
static lib_t lib_open(const char* path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void* lib_sym(lib_t lib, const char* name) { return dlsym(lib, name); }
#endif

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

#define MAX_COMPONENTS 4
#define MAX_VARIABLES 64
#define MAX_SETS 64
#define MAX_COLUMNS 128
#define LINE 4096

typedef struct {
    int fmi;
    char token[128];
    char path[1024];
    lib_t lib;
    void* instance;
    int refuse;
    /* FMI 2 */
    fmi2InstantiateTYPE* i2;
    fmi2SetupExperimentTYPE* setup2;
    fmi2EnterInitializationModeTYPE* enter2;
    fmi2ExitInitializationModeTYPE* exit2;
    fmi2SetRealTYPE* set_r2;
    fmi2SetIntegerTYPE* set_i2;
    fmi2SetBooleanTYPE* set_b2;
    fmi2SetStringTYPE* set_s2;
    fmi2GetRealTYPE* get_r2;
    fmi2GetIntegerTYPE* get_i2;
    fmi2DoStepTYPE* step2;
    fmi2TerminateTYPE* term2;
    fmi2FreeInstanceTYPE* free2;
    /* FMI 3 */
    fmi3InstantiateCoSimulationTYPE* i3;
    fmi3EnterInitializationModeTYPE* enter3;
    fmi3ExitInitializationModeTYPE* exit3;
    fmi3SetFloat64TYPE* set_r3;
    fmi3SetInt32TYPE* set_i3;
    fmi3SetBooleanTYPE* set_b3;
    fmi3SetStringTYPE* set_s3;
    fmi3GetFloat64TYPE* get_r3;
    fmi3GetInt32TYPE* get_i3;
    fmi3DoStepTYPE* step3;
    fmi3TerminateTYPE* term3;
    fmi3FreeInstanceTYPE* free3;
    /* the coupling */
    int n_in;
    unsigned in_vr[MAX_VARIABLES];
    int in_from[MAX_VARIABLES];    /* a component, or -1: the trace */
    int in_index[MAX_VARIABLES];   /* that component's output index, or the trace column */
    double in_value[MAX_VARIABLES];
    int n_out;
    unsigned out_vr[MAX_VARIABLES];
    double out_value[MAX_VARIABLES];
    int n_int;
    unsigned int_vr[MAX_VARIABLES];
    int int_value[MAX_VARIABLES];
} component_t;

typedef struct {
    int comp;
    char kind;
    unsigned vr;
    double real;
    int integer;
    char text[256];
} set_t;

typedef struct { int comp; char kind; int index; } column_t;   /* kind: 'n' input, 'r' output, 'i' integer */

static component_t comps[MAX_COMPONENTS];
static int n_comps = 0;
static set_t sets[MAX_SETS];
static int n_sets = 0;
static column_t columns[MAX_COLUMNS];
static int n_columns = 0;
static double h = 0.0;
static long steps = -1;
static int trace_cols = -1;
static double* trace = NULL;
static long line_no = 0;

static void fail(int code, const char* fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "fmi_host: ");
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
    exit(code);
}
#define BAD(...) fail(2, __VA_ARGS__)

/* --- numbers: every character checked ------------------------------------------------- */
static double parse_hex_double(const char* s) {
    unsigned long long bits = 0;
    if (!s || strlen(s) != 16)
        BAD("line %ld: got %s, expected 16 hex digits (the bits of a double)", line_no, s ? s : "nothing");
    for (int i = 0; i < 16; i++) {
        char c = s[i];
        int d = (c >= '0' && c <= '9') ? c - '0' : (c >= 'a' && c <= 'f') ? c - 'a' + 10 : -1;
        if (d < 0) BAD("line %ld: got %s, expected 16 lower-case hex digits", line_no, s);
        bits = (bits << 4) | (unsigned long long)d;
    }
    double v;
    memcpy(&v, &bits, sizeof v);
    return v;
}

static void format_hex_double(double v, char* out) {
    unsigned long long bits;
    memcpy(&bits, &v, sizeof bits);
    for (int i = 15; i >= 0; i--) { out[i] = "0123456789abcdef"[bits & 15u]; bits >>= 4; }
    out[16] = 0;
}

static long parse_long(const char* s, long lo, long hi, const char* what) {
    if (!s || !*s) BAD("line %ld: got nothing, expected %s", line_no, what);
    char* end = NULL;
    long v = strtol(s, &end, 10);
    if (*end || v < lo || v > hi) BAD("line %ld: got %s, expected %s (%ld .. %ld)", line_no, s, what, lo, hi);
    return v;
}

static int parse_comp(const char* s) { return (int)parse_long(s, 0, n_comps - 1, "a component index"); }

/* --- loading --------------------------------------------------------------------------- */
static void* need(component_t* c, const char* name) {
    void* f = lib_sym(c->lib, name);
    if (!f) fail(4, "%s: no function %s", c->path, name);
    return f;
}

static void load(component_t* c) {
    c->lib = lib_open(c->path);
    if (!c->lib) fail(4, "%s: could not be loaded", c->path);
    if (c->fmi == 2) {
        c->i2 = (fmi2InstantiateTYPE*)need(c, "fmi2Instantiate");
        c->setup2 = (fmi2SetupExperimentTYPE*)need(c, "fmi2SetupExperiment");
        c->enter2 = (fmi2EnterInitializationModeTYPE*)need(c, "fmi2EnterInitializationMode");
        c->exit2 = (fmi2ExitInitializationModeTYPE*)need(c, "fmi2ExitInitializationMode");
        c->set_r2 = (fmi2SetRealTYPE*)need(c, "fmi2SetReal");
        c->set_i2 = (fmi2SetIntegerTYPE*)need(c, "fmi2SetInteger");
        c->set_b2 = (fmi2SetBooleanTYPE*)need(c, "fmi2SetBoolean");
        c->set_s2 = (fmi2SetStringTYPE*)need(c, "fmi2SetString");
        c->get_r2 = (fmi2GetRealTYPE*)need(c, "fmi2GetReal");
        c->get_i2 = (fmi2GetIntegerTYPE*)need(c, "fmi2GetInteger");
        c->step2 = (fmi2DoStepTYPE*)need(c, "fmi2DoStep");
        c->term2 = (fmi2TerminateTYPE*)need(c, "fmi2Terminate");
        c->free2 = (fmi2FreeInstanceTYPE*)need(c, "fmi2FreeInstance");
    } else {
        c->i3 = (fmi3InstantiateCoSimulationTYPE*)need(c, "fmi3InstantiateCoSimulation");
        c->enter3 = (fmi3EnterInitializationModeTYPE*)need(c, "fmi3EnterInitializationMode");
        c->exit3 = (fmi3ExitInitializationModeTYPE*)need(c, "fmi3ExitInitializationMode");
        c->set_r3 = (fmi3SetFloat64TYPE*)need(c, "fmi3SetFloat64");
        c->set_i3 = (fmi3SetInt32TYPE*)need(c, "fmi3SetInt32");
        c->set_b3 = (fmi3SetBooleanTYPE*)need(c, "fmi3SetBoolean");
        c->set_s3 = (fmi3SetStringTYPE*)need(c, "fmi3SetString");
        c->get_r3 = (fmi3GetFloat64TYPE*)need(c, "fmi3GetFloat64");
        c->get_i3 = (fmi3GetInt32TYPE*)need(c, "fmi3GetInt32");
        c->step3 = (fmi3DoStepTYPE*)need(c, "fmi3DoStep");
        c->term3 = (fmi3TerminateTYPE*)need(c, "fmi3Terminate");
        c->free3 = (fmi3FreeInstanceTYPE*)need(c, "fmi3FreeInstance");
    }
}

static void logger2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status st, fmi2String cat, fmi2String msg, ...) {
    (void)env;
    va_list ap;
    va_start(ap, msg);
    fprintf(stderr, "[%s] status %d %s: ", name ? name : "?", (int)st, cat ? cat : "");
    if (msg) vfprintf(stderr, msg, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status st, fmi3String cat, fmi3String msg) {
    fprintf(stderr, "[%s] status %d %s: %s\n", env ? (const char*)env : "?", (int)st, cat ? cat : "", msg ? msg : "");
}

static fmi2CallbackFunctions callbacks = {logger2, calloc, free, NULL, NULL};
static char names[MAX_COMPONENTS][16];

static void* instantiate(component_t* c, int index, const char* token) {
    if (c->fmi == 2)
        return c->i2(names[index], fmi2CoSimulation, token, "", &callbacks, fmi2False, fmi2False);
    return c->i3(names[index], token, "", fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, names[index], logger3,
                 NULL);
}

static void check(int status, int index, const char* fn, long k) {
    if (status > 1) fail(3, "component %d: %s returned status %d at step %ld", index, fn, status, k);
}

static void set_real(component_t* c, int index, const unsigned* vr, size_t n, const double* v, long k) {
    check(c->fmi == 2 ? (int)c->set_r2(c->instance, vr, n, v) : (int)c->set_r3(c->instance, vr, n, v, n), index,
          "set real", k);
}

static void read_outputs(component_t* c, int index, long k) {
    if (c->n_out)
        check(c->fmi == 2 ? (int)c->get_r2(c->instance, c->out_vr, (size_t)c->n_out, c->out_value)
                          : (int)c->get_r3(c->instance, c->out_vr, (size_t)c->n_out, c->out_value, (size_t)c->n_out),
              index, "get real", k);
    if (c->n_int)
        check(c->fmi == 2 ? (int)c->get_i2(c->instance, c->int_vr, (size_t)c->n_int, c->int_value)
                          : (int)c->get_i3(c->instance, c->int_vr, (size_t)c->n_int, c->int_value, (size_t)c->n_int),
              index, "get integer", k);
}

static void apply_set(const set_t* s) {
    component_t* c = &comps[s->comp];
    int st;
    const char* text = s->text;
    if (s->kind == 'r') {
        st = c->fmi == 2 ? (int)c->set_r2(c->instance, &s->vr, 1, &s->real)
                         : (int)c->set_r3(c->instance, &s->vr, 1, &s->real, 1);
    } else if (s->kind == 'i') {
        st = c->fmi == 2 ? (int)c->set_i2(c->instance, &s->vr, 1, &s->integer)
                         : (int)c->set_i3(c->instance, &s->vr, 1, &s->integer, 1);
    } else if (s->kind == 'b') {
        fmi2Boolean b2 = s->integer ? fmi2True : fmi2False;
        fmi3Boolean b3 = s->integer ? fmi3True : fmi3False;
        st = c->fmi == 2 ? (int)c->set_b2(c->instance, &s->vr, 1, &b2) : (int)c->set_b3(c->instance, &s->vr, 1, &b3, 1);
    } else {
        st = c->fmi == 2 ? (int)c->set_s2(c->instance, &s->vr, 1, &text)
                         : (int)c->set_s3(c->instance, &s->vr, 1, &text, 1);
    }
    check(st, s->comp, "set parameter", -1);
}

/* --- the job ---------------------------------------------------------------------------- */
static int find_output(component_t* c, unsigned vr, char kind) {
    int n = kind == 'r' ? c->n_out : c->n_int;
    const unsigned* vrs = kind == 'r' ? c->out_vr : c->int_vr;
    for (int i = 0; i < n; i++)
        if (vrs[i] == vr) return i;
    return -1;
}

static int add_output(component_t* c, unsigned vr, char kind) {
    int i = find_output(c, vr, kind);
    if (i >= 0) return i;
    if ((kind == 'r' ? c->n_out : c->n_int) >= MAX_VARIABLES)
        BAD("line %ld: more than %d outputs", line_no, MAX_VARIABLES);
    if (kind == 'r') { c->out_vr[c->n_out] = vr; return c->n_out++; }
    c->int_vr[c->n_int] = vr;
    return c->n_int++;
}

static unsigned parse_vr(const char* s) { return (unsigned)parse_long(s, 0, 0x7fffffffL, "a value reference"); }

static void read_job(FILE* f) {
    char line[LINE];
    int header = 0;
    while (fgets(line, sizeof line, f)) {
        line_no++;
        size_t len = strlen(line);
        if (len == sizeof line - 1 && line[len - 1] != '\n')
            BAD("line %ld: longer than %d characters", line_no, LINE - 2);
        while (len && (line[len - 1] == '\n' || line[len - 1] == '\r')) line[--len] = 0;
        if (!len) continue;
        char* rest = NULL;
        char* word = strtok(line, " ");
        if (!header) {
            char* version = strtok(NULL, " ");
            if (strcmp(word, "fmi-host") || !version || strcmp(version, "1") || strtok(NULL, " "))
                BAD("line %ld: got '%s', expected 'fmi-host 1'", line_no, word);
            header = 1;
        } else if (!strcmp(word, "step")) {
            h = parse_hex_double(strtok(NULL, " "));
            if (!(h > 0.0 && h < 1e300)) BAD("line %ld: step must be finite and > 0", line_no);
        } else if (!strcmp(word, "steps")) {
            steps = parse_long(strtok(NULL, " "), 1, 100000000L, "a number of steps");
        } else if (!strcmp(word, "component")) {
            if (n_comps == MAX_COMPONENTS) BAD("line %ld: more than %d components", line_no, MAX_COMPONENTS);
            component_t* c = &comps[n_comps];
            c->fmi = (int)parse_long(strtok(NULL, " "), 2, 3, "an FMI version");
            char* token = strtok(NULL, " ");
            rest = strtok(NULL, "");
            if (!token || strlen(token) >= sizeof c->token || !rest || strlen(rest) >= sizeof c->path)
                BAD("line %ld: expected 'component FMI TOKEN PATH'", line_no);
            strcpy(c->token, token);
            strcpy(c->path, rest);
            snprintf(names[n_comps], sizeof names[n_comps], "c%d", n_comps);
            n_comps++;
        } else if (!strcmp(word, "refuse")) {
            comps[parse_comp(strtok(NULL, " "))].refuse = 1;
        } else if (!strcmp(word, "set")) {
            if (n_sets == MAX_SETS) BAD("line %ld: more than %d sets", line_no, MAX_SETS);
            set_t* s = &sets[n_sets++];
            s->comp = parse_comp(strtok(NULL, " "));
            char* kind = strtok(NULL, " ");
            s->vr = parse_vr(strtok(NULL, " "));
            rest = strtok(NULL, "");
            if (!kind || strlen(kind) != 1 || !strchr("ribs", kind[0]))
                BAD("line %ld: expected a kind r, i, b or s", line_no);
            s->kind = kind[0];
            if (s->kind == 'r') s->real = parse_hex_double(rest);
            else if (s->kind == 'i') s->integer = (int)parse_long(rest, -2147483647L, 2147483647L, "an Integer");
            else if (s->kind == 'b') s->integer = (int)parse_long(rest, 0, 1, "a Boolean 0 or 1");
            else {
                if (!rest || strlen(rest) >= sizeof s->text)
                    BAD("line %ld: expected a text of < 256 characters", line_no);
                strcpy(s->text, rest);
            }
        } else if (!strcmp(word, "input")) {
            component_t* c = &comps[parse_comp(strtok(NULL, " "))];
            if (c->n_in == MAX_VARIABLES) BAD("line %ld: more than %d inputs", line_no, MAX_VARIABLES);
            int i = c->n_in++;
            c->in_vr[i] = parse_vr(strtok(NULL, " "));
            char* from = strtok(NULL, " ");
            if (from && !strcmp(from, "trace")) {
                c->in_from[i] = -1;
                c->in_index[i] = (int)parse_long(strtok(NULL, " "), 0, MAX_COLUMNS - 1, "a trace column");
            } else {
                int j = parse_comp(from);
                c->in_from[i] = j;
                c->in_index[i] = add_output(&comps[j], parse_vr(strtok(NULL, " ")), 'r');
            }
        } else if (!strcmp(word, "output")) {
            component_t* c = &comps[parse_comp(strtok(NULL, " "))];
            char* kind = strtok(NULL, " ");
            if (!kind || (strcmp(kind, "r") && strcmp(kind, "i")))
                BAD("line %ld: expected an output kind r or i", line_no);
            add_output(c, parse_vr(strtok(NULL, " ")), kind[0]);
        } else if (!strcmp(word, "record")) {
            if (n_columns == MAX_COLUMNS) BAD("line %ld: more than %d recorded columns", line_no, MAX_COLUMNS);
            column_t* col = &columns[n_columns++];
            col->comp = parse_comp(strtok(NULL, " "));
            component_t* c = &comps[col->comp];
            char* kind = strtok(NULL, " ");
            unsigned vr = parse_vr(strtok(NULL, " "));
            if (kind && !strcmp(kind, "in")) {
                col->kind = 'n';
                col->index = -1;
                for (int i = 0; i < c->n_in; i++)
                    if (c->in_vr[i] == vr) col->index = i;
                if (col->index < 0)
                    BAD("line %ld: %u is not an input of component %d (declare inputs first)", line_no, vr, col->comp);
            } else if (kind && (!strcmp(kind, "r") || !strcmp(kind, "i"))) {
                col->kind = kind[0];
                col->index = add_output(c, vr, kind[0]);
            } else {
                BAD("line %ld: expected a record kind in, r or i", line_no);
            }
        } else if (!strcmp(word, "trace")) {
            trace_cols = (int)parse_long(strtok(NULL, " "), 1, MAX_COLUMNS, "a number of trace columns");
            if (steps < 1) BAD("line %ld: 'steps' must come before 'trace'", line_no);
            trace = (double*)malloc(sizeof(double) * (size_t)steps * (size_t)trace_cols);
            if (!trace) BAD("out of memory for the trace");
            for (long k = 0; k < steps; k++) {
                if (!fgets(line, sizeof line, f)) BAD("the trace ends after %ld of %ld rows", k, steps);
                line_no++;
                len = strlen(line);
                while (len && (line[len - 1] == '\n' || line[len - 1] == '\r')) line[--len] = 0;
                char* tok = strtok(line, " ");
                for (int j = 0; j < trace_cols; j++) {
                    trace[k * trace_cols + j] = parse_hex_double(tok);
                    tok = strtok(NULL, " ");
                }
                if (tok) BAD("line %ld: more than %d trace values", line_no, trace_cols);
            }
        } else {
            BAD("line %ld: unknown directive '%s'", line_no, word);
        }
    }
    if (!header || steps < 1 || !(h > 0.0) || !n_comps)
        BAD("the job needs 'fmi-host 1', 'step', 'steps' and a component");
    for (int i = 0; i < n_comps; i++)
        for (int j = 0; j < comps[i].n_in; j++)
            if (comps[i].in_from[j] < 0 && comps[i].in_index[j] >= trace_cols)
                BAD("component %d reads trace column %d of %d",
                    i, comps[i].in_index[j], trace_cols < 0 ? 0 : trace_cols);
}

static void run_job(const char* job, const char* out_path) {
    memset(comps, 0, sizeof comps);
    n_comps = n_sets = n_columns = 0;
    h = 0.0;
    steps = -1;
    trace_cols = -1;
    trace = NULL;
    line_no = 0;
    FILE* f = fopen(job, "r");
    if (!f) fail(2, "cannot read the job %s", job);
    read_job(f);
    fclose(f);
    FILE* out = fopen(out_path, "w");
    if (!out) fail(2, "cannot write %s", out_path);

    for (int i = 0; i < n_comps; i++) {
        component_t* c = &comps[i];
        load(c);
        if (c->refuse) {
            void* other = instantiate(c, i, "{00000000-0000-0000-0000-000000000000}");
            if (other) fail(5, "component %d: instantiated with another token (expected NULL)", i);
            printf("component %d: another token refused\n", i);
        }
        c->instance = instantiate(c, i, c->token);
        if (!c->instance) fail(3, "component %d: instantiation with the token %s failed", i, c->token);
    }
    for (int s = 0; s < n_sets; s++) apply_set(&sets[s]);
    for (int i = 0; i < n_comps; i++) {
        component_t* c = &comps[i];
        if (c->fmi == 2) {
            check((int)c->setup2(c->instance, fmi2False, 0.0, 0.0, fmi2False, 0.0), i, "setup experiment", -1);
            check((int)c->enter2(c->instance), i, "enter initialization", -1);
            check((int)c->exit2(c->instance), i, "exit initialization", -1);
        } else {
            check((int)c->enter3(c->instance, fmi3False, 0.0, 0.0, fmi3False, 0.0), i, "enter initialization", -1);
            check((int)c->exit3(c->instance), i, "exit initialization", -1);
        }
        read_outputs(c, i, -1);
    }

    char hex[17];
    for (long k = 0; k < steps; k++) {
        double t = (double)k * h;
        for (int i = 0; i < n_comps; i++) {
            component_t* c = &comps[i];
            for (int j = 0; j < c->n_in; j++)
                c->in_value[j] = c->in_from[j] < 0 ? trace[k * trace_cols + c->in_index[j]]
                                                   : comps[c->in_from[j]].out_value[c->in_index[j]];
            if (c->n_in) set_real(c, i, c->in_vr, (size_t)c->n_in, c->in_value, k);
            if (c->fmi == 2) {
                check((int)c->step2(c->instance, t, h, fmi2True), i, "doStep", k);
            } else {
                fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
                fmi3Float64 last = t;
                check((int)c->step3(c->instance, t, h, fmi3True, &event, &terminate, &early, &last), i, "doStep", k);
            }
            read_outputs(c, i, k);
        }
        for (int j = 0; j < n_columns; j++) {
            const column_t* col = &columns[j];
            const component_t* c = &comps[col->comp];
            if (j) fputc(' ', out);
            if (col->kind == 'i') {
                fprintf(out, "%d", c->int_value[col->index]);
            } else {
                format_hex_double(col->kind == 'n' ? c->in_value[col->index] : c->out_value[col->index], hex);
                fputs(hex, out);
            }
        }
        fputc('\n', out);
    }
    for (int i = 0; i < n_comps; i++) {
        component_t* c = &comps[i];
        if (c->fmi == 2) { c->term2(c->instance); c->free2(c->instance); }
        else { c->term3(c->instance); c->free3(c->instance); }
    }
    free(trace);
    trace = NULL;
    if (fclose(out)) fail(2, "cannot write %s", out_path);
    printf("fmi_host: %s: %ld steps of %d components\n", job, steps, n_comps);
}

int main(int argc, char** argv) {
    if (argc < 3 || argc % 2 != 1) fail(2, "usage: fmi_host JOB OUT [JOB OUT ...]");
    for (int i = 1; i < argc; i += 2) run_job(argv[i], argv[i + 1]);
    fflush(stdout);
    return 0;
}
