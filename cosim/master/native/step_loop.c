/* The master's step loop in C: the same Gauss-Seidel and Jacobi schemes as
 * cosim/master/algorithms.py, over the FMI 2.0 functions of each slave, with no Python in
 * between (see cosim/master/native/loop.py, which builds, loads and calls it).
 *
 * No Python headers: the FMI functions come in as plain function pointers. The library is
 * loaded with ctypes.PyDLL, so the caller keeps the GIL and a pythonfmu FMU's
 * PyGILState_Ensure finds it held (a counter, not a lock handoff).
 *
 * Build: cc -O2 -shared -fPIC -ffp-contract=off (no fused multiply-add: t = t0 + k*h must
 * round exactly as Python computes it).
 */
#include <stddef.h>
#include <string.h>

typedef int (*set_real_fn)(void *, const unsigned int *, size_t, const double *);
typedef int (*get_real_fn)(void *, const unsigned int *, size_t, double *);
typedef int (*do_step_fn)(void *, double, double, int);

/* One slave and its buffers; the layout is mirrored by cosim/master/native/loop.py (_Port). */
typedef struct {
    void *component;
    set_real_fn set_real;
    do_step_fn do_step;
    get_real_fn get_real;
    const unsigned int *in_vrs;
    size_t n_in;
    double *in_values;
    const unsigned int *out_vrs;
    size_t n_out;
    double *out_values;
    size_t n_links;          /* connections into this slave */
    const size_t *link_input;      /* input index of each */
    double *const *link_source;    /* the source output value of each */
    size_t n_signals;        /* scenario signals into this slave */
    const size_t *signal_input;    /* input index of each */
    const size_t *signal_column;   /* its column in the signal table */
} port_t;

/* Where a run stopped on an FMI status above fmi2Warning. */
typedef struct {
    long step;
    int port;
    int call; /* 0 fmi2SetReal, 1 fmi2DoStep, 2 fmi2GetReal */
    int status;
} fault_t;

static void load_inputs(const port_t *p, const double *row)
{
    size_t i;
    for (i = 0; i < p->n_links; i++)
        p->in_values[p->link_input[i]] = *p->link_source[i];
    for (i = 0; i < p->n_signals; i++)
        p->in_values[p->signal_input[i]] = row[p->signal_column[i]];
}

#define CHECK(call_status, which)                                   \
    do {                                                            \
        int s_ = (call_status);                                     \
        if (s_ > 1) {                                               \
            fault->step = k; fault->port = (int)j;                  \
            fault->call = (which); fault->status = s_;              \
            return k;                                               \
        }                                                           \
    } while (0)

/* Steps k = k_begin .. k_end - 1 at t_k = t0 + k*h, with the signals of step k in row
 * k - k_begin of signals. After step k the frame (every port's buffers) is copied to row
 * k - k_begin of record when record is not NULL: the caller hands one chunk at a time.
 * Returns the number of the first step not completed (k_end when all were). */
long run_steps(const port_t *ports, size_t n_ports, int jacobi, double t0, double h,
               long k_begin, long k_end, const double *signals, size_t n_columns,
               const double *frame, size_t frame_size, double *record, fault_t *fault)
{
    long k;
    size_t j;
    for (k = k_begin; k < k_end; k++) {
        const double t = t0 + (double)k * h;
        const double *row = signals + (size_t)(k - k_begin) * n_columns;
        if (jacobi) {
            for (j = 0; j < n_ports; j++)
                load_inputs(&ports[j], row);
            for (j = 0; j < n_ports; j++) {
                const port_t *p = &ports[j];
                CHECK(p->set_real(p->component, p->in_vrs, p->n_in, p->in_values), 0);
                CHECK(p->do_step(p->component, t, h, 1), 1);
            }
            for (j = 0; j < n_ports; j++) {
                const port_t *p = &ports[j];
                CHECK(p->get_real(p->component, p->out_vrs, p->n_out, p->out_values), 2);
            }
        } else {
            for (j = 0; j < n_ports; j++) {
                const port_t *p = &ports[j];
                load_inputs(p, row);
                CHECK(p->set_real(p->component, p->in_vrs, p->n_in, p->in_values), 0);
                CHECK(p->do_step(p->component, t, h, 1), 1);
                CHECK(p->get_real(p->component, p->out_vrs, p->n_out, p->out_values), 2);
            }
        }
        if (record != NULL)
            memcpy(record + (size_t)(k - k_begin) * frame_size, frame, frame_size * sizeof(double));
    }
    return k;
}
