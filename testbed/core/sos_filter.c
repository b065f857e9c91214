/* One sample of a cascade of second-order sections (direct form II transposed) on a vector
 * signal: the step of the streaming Butterworth filter (testbed/core/sos_filter.py,
 * ButterworthFilter), the one source of its arithmetic; the same recursion, in the same order, as
 * scipy.signal.sosfilt, its fallback (built with -ffp-contract=off: no fused multiply-adds).
 *
 * coef: n_sections x 6 (b0, b1, b2, a0 = 1, a1, a2); state: n_sections x 2 x dim (z0, z1 per
 * section, updated in place); x: the input sample (dim); y: the output sample (dim). */
void sos_step(int n_sections, int dim, const double *coef, double *state, const double *x, double *y)
{
    for (int i = 0; i < dim; ++i) {
        double v = x[i];
        for (int s = 0; s < n_sections; ++s) {
            const double *c = coef + 6 * s;
            double *z0 = state + (2 * s) * dim, *z1 = state + (2 * s + 1) * dim;
            double out = c[0] * v + z0[i];
            z0[i] = c[1] * v - c[4] * out + z1[i];
            z1[i] = c[2] * v - c[5] * out;
            v = out;
        }
        y[i] = v;
    }
}
