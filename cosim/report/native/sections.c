/* Second-order sections in transposed direct form II, for cosim/report/filters.py.
 *
 * The operations and their order are those of scipy.signal.sosfilt (its _sosfilt kernel),
 * so that the two give the same numbers bit for bit; compiled with -ffp-contract=off so
 * that no multiply-add is fused. No Python: loaded with ctypes.CDLL.
 */
#include <stddef.h>

/* Filter x[0..n) into y[0..n) through `sections` sections (b0 b1 b2 a0 a1 a2 each, a0 = 1),
 * carrying the state zi[sections][2] from chunk to chunk. */
void sos_filter(const double *sos, size_t sections, double *zi,
                const double *x, double *y, size_t n)
{
    for (size_t k = 0; k < n; k++) {
        double x_cur = x[k];
        for (size_t s = 0; s < sections; s++) {
            const double *c = sos + 6 * s;
            double *z = zi + 2 * s;
            double x_new = c[0] * x_cur + z[0];
            z[0] = c[1] * x_cur - c[4] * x_new + z[1];
            z[1] = c[2] * x_cur - c[5] * x_new;
            x_cur = x_new;
        }
        y[k] = x_cur;
    }
}
