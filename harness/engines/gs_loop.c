/* The Gauss-Seidel stepping loop of harness/engines/master.py (Master.run, no sensor noise) in C.
 *
 * c_loop.py (beside it) fills one gs_comp_t per component, in calling order, from the
 * master's prepared ports (value references, the FMU's fmi2Get/SetReal/Integer and
 * fmi2DoStep, the instance pointer, the numpy buffers the ports read into) and calls
 * gs_run for a block of steps. Per step k, for each component in order: set its inputs
 * (gathered from `buffer` by index), fmi2DoStep(t_k, h_k), then read a sampled
 * component's outputs (they belong to t_k), or an integrating one's that a later
 * component reads within the step (saving its values at t_k for the record first). The
 * row of step k is the values at t_k (the early reads restored), then the Integer outputs
 * read now; afterwards the other integrating components' outputs are read (t_k + h_k).
 * Exactly the calls, in the order, of the Python loop: the records are identical.
 *
 * Returns the number of steps completed; on a status > fmi2Warning it stops and writes
 * the component index, the function (0 set, 1 doStep, 2 get, 3 get integer) and the status.
 */
#include <stddef.h>
#include <string.h>

typedef int (*gs_real_fn)(void*, const unsigned int*, size_t, double*);
typedef int (*gs_int_fn)(void*, const unsigned int*, size_t, int*);
typedef int (*gs_step_fn)(void*, double, double, int);

typedef struct {
    void* comp;
    gs_real_fn set_real, get_real;
    gs_int_fn get_int;
    gs_step_fn do_step;
    long n_in;
    const unsigned int* in_vr;
    const long* in_index;   /* into buffer */
    double* in_values;      /* the input port's values */
    long n_out;
    const unsigned int* out_vr;
    long out_first;         /* the outputs live in values[out_first .. out_first + n_out) */
    long n_int;
    const unsigned int* int_vr;
    int* int_values;
    long int_col;           /* first record column of the Integer outputs */
    int mode;               /* 0 sampled, 1 integrating read early, 2 integrating read at the end */
} gs_comp_t;

long gs_run(int nc, const gs_comp_t* comps, long n, const double* t_list, const double* h_list, long n_real,
            double* buffer, double* saved, double* data, long n_cols, int* fail) {
    double* values = buffer;
    for (long k = 0; k < n; k++) {
        double t = t_list[k], h = h_list[k];
        for (int i = 0; i < nc; i++) {
            const gs_comp_t* c = &comps[i];
            int st;
            if (c->n_in) {
                for (long j = 0; j < c->n_in; j++) c->in_values[j] = buffer[c->in_index[j]];
                st = c->set_real(c->comp, c->in_vr, (size_t)c->n_in, c->in_values);
                if (st > 1) { fail[0] = i; fail[1] = 0; fail[2] = st; return k; }
            }
            st = c->do_step(c->comp, t, h, 1);
            if (st > 1) { fail[0] = i; fail[1] = 1; fail[2] = st; return k; }
            if (c->mode == 0 && c->n_out) {
                st = c->get_real(c->comp, c->out_vr, (size_t)c->n_out, values + c->out_first);
                if (st > 1) { fail[0] = i; fail[1] = 2; fail[2] = st; return k; }
            } else if (c->mode == 1) {
                memcpy(saved + c->out_first, values + c->out_first, (size_t)c->n_out * sizeof(double));
                st = c->get_real(c->comp, c->out_vr, (size_t)c->n_out, values + c->out_first);
                if (st > 1) { fail[0] = i; fail[1] = 2; fail[2] = st; return k; }
            }
        }
        double* row = data + k * n_cols;
        memcpy(row, values, (size_t)n_real * sizeof(double));
        for (int i = 0; i < nc; i++) {
            const gs_comp_t* c = &comps[i];
            if (c->mode == 1)
                memcpy(row + c->out_first, saved + c->out_first, (size_t)c->n_out * sizeof(double));
        }
        for (int i = 0; i < nc; i++) {
            const gs_comp_t* c = &comps[i];
            if (!c->n_int) continue;
            int st = c->get_int(c->comp, c->int_vr, (size_t)c->n_int, c->int_values);
            if (st > 1) { fail[0] = i; fail[1] = 3; fail[2] = st; return k; }
            for (long j = 0; j < c->n_int; j++) row[c->int_col + j] = (double)c->int_values[j];
        }
        for (int i = 0; i < nc; i++) {
            const gs_comp_t* c = &comps[i];
            if (c->mode != 2 || !c->n_out) continue;
            int st = c->get_real(c->comp, c->out_vr, (size_t)c->n_out, values + c->out_first);
            if (st > 1) { fail[0] = i; fail[1] = 2; fail[2] = st; return k; }
        }
    }
    return n;
}
