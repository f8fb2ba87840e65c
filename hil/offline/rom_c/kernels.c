/* ROM evaluators: C ports of models.rom.evaluator (evaluate_packed, narx_step) and
 * models.rom.blackbox_narx (blackbox_narx_step), operation for operation, on the packed array
 * PACKED (layouts documented in those modules). Included by the generated FMU source. */

#define HEADER 14
#define NARX_HEADER 12
#define MAX_NARX_DEGREE 6
#define BB_HEADER 12

#if ROM_KIND == 1
static double pce_kernel(double u0, double u1) {
    int n_terms = (int)PACKED[7];
    double acc = 0.0, p0_prev = 0.0, p0 = 1.0, p1_prev = 0.0, p1 = 1.0, nxt;
    int k0 = 0, k1 = 0, group = -1, t;
    for (t = 0; t < n_terms; t++) {
        int base = HEADER + 3 * t;
        int a = (int)PACKED[base];
        int b = (int)PACKED[base + 1];
        while (k0 < a) {
            nxt = ((2 * k0 + 1) * u0 * p0 - k0 * p0_prev) / (k0 + 1);
            p0_prev = p0;
            p0 = nxt;
            k0 += 1;
        }
        if (a != group) {
            group = a;
            k1 = 0;
            p1_prev = 0.0;
            p1 = 1.0;
        }
        while (k1 < b) {
            nxt = ((2 * k1 + 1) * u1 * p1 - k1 * p1_prev) / (k1 + 1);
            p1_prev = p1;
            p1 = nxt;
            k1 += 1;
        }
        acc += PACKED[base + 2] * p0 * p1;
    }
    return acc;
}
#endif

#if ROM_KIND == 2
static double ffnn_kernel(double u0, double u1) {
    int hidden = (int)PACKED[7];
    double y_lo = PACKED[HEADER], y_hi = PACKED[HEADER + 1];
    int w1 = HEADER + 2, b1 = w1 + 2 * hidden, w2 = b1 + hidden, j;
    double z = PACKED[w2 + hidden];
    for (j = 0; j < hidden; j++) {
        z += PACKED[w2 + j] * tanh(PACKED[b1 + j] + PACKED[w1 + 2 * j] * u0
                                   + PACKED[w1 + 2 * j + 1] * u1);
    }
    return y_lo + 0.5 * (z + 1.0) * (y_hi - y_lo);
}
#endif

#if ROM_KIND == 1 || ROM_KIND == 2
/* models.rom.evaluator.evaluate_packed */
static double rom_static(double force, double omega, int *clamped) {
    double f_lo = PACKED[3], f_hi = PACKED[4], w_lo = PACKED[5], w_hi = PACKED[6];
    double u0, u1, torque;
    if (!(isfinite(force) && isfinite(omega))) {
        *clamped = -1;
        return NAN;
    }
    *clamped = 0;
    if (force < f_lo) { force = f_lo; *clamped = 1; }
    else if (force > f_hi) { force = f_hi; *clamped = 1; }
    if (omega < w_lo) { omega = w_lo; *clamped = 1; }
    else if (omega > w_hi) { omega = w_hi; *clamped = 1; }
    if (PACKED[12] != 0.0 && force <= PACKED[13]) return 0.0;
    u0 = (2.0 * force - (f_lo + f_hi)) / (f_hi - f_lo);
    u1 = (2.0 * omega - (w_lo + w_hi)) / (w_hi - w_lo);
#if ROM_KIND == 1
    torque = pce_kernel(u0, u1);
#else
    torque = ffnn_kernel(u0, u1);
#endif
    if (PACKED[10] != 0.0 && torque < PACKED[11]) torque = PACKED[11];
    return torque;
}
#endif

#if ROM_KIND == 3 || ROM_KIND == 4
static double narx_friction(const double *nodes, const double *values, int k, double w) {
    double a = fabs(w), f;
    int i;
    if (a == 0.0) return 0.0;
    if (a >= nodes[k - 1]) return values[k - 1];
    i = 0; /* searchsorted(nodes, a, side="right") - 1 */
    while (i + 1 < k && nodes[i + 1] <= a) i++;
    f = (a - nodes[i]) / (nodes[i + 1] - nodes[i]);
    return values[i] * (1.0 - f) + values[i + 1] * f;
}

/* models.rom.evaluator.narx_step */
static double rom_narx(double *state, double force, double omega, int *clamped) {
    double f_lo = PACKED[3], f_hi = PACKED[4], w_hi = PACKED[6], r0, y;
    int m = (int)PACKED[7], size = (int)PACKED[8], k = (int)PACKED[11], n_reg = m + 1;
    int i, j, t, base, deg = MAX_NARX_DEGREE + 1;
    double *scratch = state + m + 1;
    if (!(isfinite(force) && isfinite(omega))) {
        *clamped = -1;
        return NAN;
    }
    *clamped = 0;
    if (force < f_lo || force > f_hi) {
        force = fmin(fmax(force, f_lo), f_hi);
        *clamped = 1;
    }
    if (fabs(omega) > w_hi) *clamped = 1;
    r0 = force / f_hi;
    for (i = 0; i < m; i++)
        state[i] = PACKED[NARX_HEADER + i] * state[i] + (1.0 - PACKED[NARX_HEADER + i]) * r0;
    base = NARX_HEADER + m + 2 * k;
    if (omega != 0.0)
        state[m] = copysign(narx_friction(PACKED + NARX_HEADER + m,
                                          PACKED + NARX_HEADER + m + k, k, omega), omega);
    if (PACKED[0] == 4.0) {
        int w1 = base, b1 = w1 + size * n_reg, w2 = b1 + size;
        scratch[0] = 2.0 * r0 - 1.0;
        for (i = 0; i < m; i++) scratch[i + 1] = 2.0 * state[i] - 1.0;
        y = PACKED[w2 + size];
        for (t = 0; t < size; t++) {
            double a = PACKED[b1 + t];
            for (j = 0; j < n_reg; j++) a += PACKED[w1 + t * n_reg + j] * scratch[j];
            y += PACKED[w2 + t] * tanh(a);
        }
    } else {
        int last = base + (size - 1) * (n_reg + 1), top = 0, n;
        for (j = 0; j < n_reg; j++) top += (int)PACKED[last + j];
        for (j = 0; j < m + 1; j++) {
            double u = 2.0 * (j == 0 ? r0 : state[j - 1]) - 1.0;
            int at = j * deg;
            scratch[at] = 1.0;
            scratch[at + 1] = u;
            for (n = 1; n < top; n++)
                scratch[at + n + 1] = ((2 * n + 1) * u * scratch[at + n]
                                       - n * scratch[at + n - 1]) / (n + 1);
        }
        y = 0.0;
        for (t = 0; t < size; t++) {
            int row = base + t * (n_reg + 1);
            double prod = PACKED[row + n_reg];
            for (j = 0; j < n_reg; j++) prod *= scratch[j * deg + (int)PACKED[row + j]];
            y += prod;
        }
    }
    if (y <= 0.0) return 0.0;
    return y * PACKED[10] * state[m];
}
#endif

#if ROM_KIND == 5 || ROM_KIND == 6
/* models.rom.blackbox_narx.blackbox_narx_step */
static double rom_bb_narx(double *state, const double *u, int *clamped) {
    int d = (int)PACKED[2], m = (int)PACKED[3], size = (int)PACKED[4];
    int n_reg = d * (m + 1), poles = BB_HEADER + 2 * d, deg = MAX_NARX_DEGREE + 1;
    int i, j, t, base = poles + m;
    double *scratch = state + d * m, f, y;
    for (i = 0; i < d; i++) {
        if (!isfinite(u[i])) {
            *clamped = -1;
            return NAN;
        }
    }
    *clamped = 0;
    for (i = 0; i < d; i++) {
        double lo = PACKED[BB_HEADER + 2 * i], hi = PACKED[BB_HEADER + 2 * i + 1];
        double r = (u[i] - lo) / (hi - lo);
        if (r < 0.0) { r = 0.0; *clamped = 1; }
        else if (r > 1.0) { r = 1.0; *clamped = 1; }
        scratch[(i * (m + 1)) * deg] = 2.0 * r - 1.0;
        for (j = 0; j < m; j++) {
            double a = PACKED[poles + j];
            state[i * m + j] = a * state[i * m + j] + (1.0 - a) * r;
            scratch[(i * (m + 1) + 1 + j) * deg] = 2.0 * state[i * m + j] - 1.0;
        }
    }
    if (PACKED[0] == 5.0) {
        int top = (int)PACKED[10], n;
        for (j = 0; j < n_reg; j++) {
            double *at = scratch + j * deg, z = at[0];
            at[0] = 1.0;
            if (top >= 1) at[1] = z;
            for (n = 1; n < top; n++)
                at[n + 1] = ((2 * n + 1) * z * at[n] - n * at[n - 1]) / (n + 1);
        }
        f = 0.0;
        for (t = 0; t < size; t++) {
            int row = base + t * (n_reg + 1);
            double prod = PACKED[row + n_reg];
            for (j = 0; j < n_reg; j++) prod *= scratch[j * deg + (int)PACKED[row + j]];
            f += prod;
        }
    } else {
        int w1 = base, b1 = w1 + size * n_reg, w2 = b1 + size;
        f = PACKED[w2 + size];
        for (t = 0; t < size; t++) {
            double a = PACKED[b1 + t];
            for (j = 0; j < n_reg; j++) a += PACKED[w1 + t * n_reg + j] * scratch[j * deg];
            f += PACKED[w2 + t] * tanh(a);
        }
    }
    y = PACKED[8] + 0.5 * (f + 1.0) * (PACKED[9] - PACKED[8]);
    if (PACKED[6] != 0.0 && y < PACKED[7]) y = PACKED[7];
    return y;
}
#endif
