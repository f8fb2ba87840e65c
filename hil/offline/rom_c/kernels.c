/* ROM evaluators: C ports, operation for operation, of the compiled evaluators on the packed
 * array PACKED (layouts documented in those modules):
 *   static PCE, FFNN      models.rom.evaluator       evaluate_packed, limit_output
 *   brake NARX            models.rom.narx_evaluator  narx_step
 *   black-box NARX        models.rom.blackbox_narx   blackbox_narx_step
 *   both NARX families    models.rom.narx_common     filter_step, legendre_tables, pce_sum,
 *                                                    ffnn_sum
 * Included by the generated FMU source. The layout constants (kind codes, layout versions,
 * header sizes, positions of the output limits, flag bits, scratch stride TABLE) are not written
 * here: the generator (hil.offline.rom_fmu.layout_defines) emits them from the Python modules
 * that pack the arrays, so that a changed header cannot leave a stale copy in C. What the port
 * does with the header fields is tied to the layout versions below: an array or a Python module
 * of another version is refused by the generator, and by the compiler. */

#define PORTED_PACKED_VERSION 4
#define PORTED_NARX_VERSION 2
#define PORTED_BB_NARX_VERSION 1

#define ROM_STATIC (ROM_KIND == KIND_PCE || ROM_KIND == KIND_FFNN)
#define ROM_NARX (ROM_KIND == KIND_NARX_PCE || ROM_KIND == KIND_NARX_FFNN)
#define ROM_BB_NARX (ROM_KIND == KIND_BB_NARX_PCE || ROM_KIND == KIND_BB_NARX_FFNN)
#define ROM_MAP_PCE (ROM_KIND == KIND_NARX_PCE || ROM_KIND == KIND_BB_NARX_PCE)

#if PORTED_PACKED_VERSION != PACKED_VERSION || PORTED_NARX_VERSION != NARX_VERSION \
    || PORTED_BB_NARX_VERSION != BB_NARX_VERSION
#error "the packed layouts of the Python evaluators are not the ones this C port implements"
#endif
#if (ROM_STATIC && ROM_LAYOUT_VERSION != PACKED_VERSION) \
    || (ROM_NARX && ROM_LAYOUT_VERSION != NARX_VERSION) \
    || (ROM_BB_NARX && ROM_LAYOUT_VERSION != BB_NARX_VERSION)
#error "PACKED has another layout version than the one this C port implements"
#endif

#if ROM_STATIC || ROM_NARX
/* models.rom.evaluator.limit_output: value clamped to the output limits at PACKED[at..at+2]
 * (when set), CLAMPED_OUTPUT added to *flags if it was beyond them */
static double limit_output(int at, double value, int *flags) {
    if (PACKED[at] != 0.0) {
        if (value < PACKED[at + 1]) {
            *flags |= CLAMPED_OUTPUT;
            return PACKED[at + 1];
        }
        if (value > PACKED[at + 2]) {
            *flags |= CLAMPED_OUTPUT;
            return PACKED[at + 2];
        }
    }
    return value;
}
#endif

#if ROM_KIND == KIND_PCE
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

#if ROM_KIND == KIND_FFNN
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

#if ROM_STATIC
/* models.rom.evaluator.evaluate_packed: *flags 0, or the bits CLAMPED_INPUT (an input clamped
 * to the box) and CLAMPED_OUTPUT (the output clamped to the limits), or -1 (non-finite input,
 * NaN returned) */
static double rom_static(double force, double omega, int *flags) {
    double f_lo = PACKED[3], f_hi = PACKED[4], w_lo = PACKED[5], w_hi = PACKED[6];
    double u0, u1, torque;
    if (!(isfinite(force) && isfinite(omega))) {
        *flags = -1;
        return NAN;
    }
    *flags = 0;
    if (force < f_lo) { force = f_lo; *flags = CLAMPED_INPUT; }
    else if (force > f_hi) { force = f_hi; *flags = CLAMPED_INPUT; }
    if (omega < w_lo) { omega = w_lo; *flags = CLAMPED_INPUT; }
    else if (omega > w_hi) { omega = w_hi; *flags = CLAMPED_INPUT; }
    if (PACKED[12] != 0.0 && force <= PACKED[13]) return 0.0;
    u0 = (2.0 * force - (f_lo + f_hi)) / (f_hi - f_lo);
    u1 = (2.0 * omega - (w_lo + w_hi)) / (w_hi - w_lo);
#if ROM_KIND == KIND_PCE
    torque = pce_kernel(u0, u1);
#else
    torque = ffnn_kernel(u0, u1);
#endif
    if (PACKED[10] != 0.0 && torque < PACKED[11]) torque = PACKED[11];
    return limit_output(LIMITS_AT, torque, flags);
}
#endif

#if ROM_NARX || ROM_BB_NARX
/* models.rom.narx_common.filter_step: the m filter states state[at..] of one scaled input r
 * advance (poles PACKED[poles..]), its m + 1 regressors go to buf[out + j * TABLE] */
static void filter_step(int poles, int m, double r, double *state, int at, double *buf,
                        int out) {
    int j;
    buf[out] = 2.0 * r - 1.0;
    for (j = 0; j < m; j++) {
        double a = PACKED[poles + j];
        state[at + j] = a * state[at + j] + (1.0 - a) * r;
        buf[out + (1 + j) * TABLE] = 2.0 * state[at + j] - 1.0;
    }
}
#endif

#if ROM_MAP_PCE
/* models.rom.narx_common.legendre_tables: each regressor z at buf[at + j * TABLE] becomes its
 * table P_0(z) .. P_top(z) */
static void legendre_tables(double *buf, int at, int n_reg, int top) {
    int j, n;
    for (j = 0; j < n_reg; j++) {
        int k = at + j * TABLE;
        double z = buf[k];
        buf[k] = 1.0;
        if (top >= 1) buf[k + 1] = z;
        for (n = 1; n < top; n++)
            buf[k + n + 1] = ((2 * n + 1) * z * buf[k + n] - n * buf[k + n - 1]) / (n + 1);
    }
}

/* models.rom.narx_common.pce_sum */
static double pce_sum(int base, int size, int n_reg, const double *buf, int at) {
    double total = 0.0;
    int t, j;
    for (t = 0; t < size; t++) {
        int row = base + t * (n_reg + 1);
        double prod = PACKED[row + n_reg];
        for (j = 0; j < n_reg; j++) prod *= buf[at + j * TABLE + (int)PACKED[row + j]];
        total += prod;
    }
    return total;
}
#endif

#if ROM_KIND == KIND_NARX_FFNN || ROM_KIND == KIND_BB_NARX_FFNN
/* models.rom.narx_common.ffnn_sum */
static double ffnn_sum(int base, int size, int n_reg, const double *buf, int at) {
    int w1 = base, b1 = w1 + size * n_reg, w2 = b1 + size, h, j;
    double out = PACKED[w2 + size];
    for (h = 0; h < size; h++) {
        double a = PACKED[b1 + h];
        for (j = 0; j < n_reg; j++) a += PACKED[w1 + h * n_reg + j] * buf[at + j * TABLE];
        out += PACKED[w2 + h] * tanh(a);
    }
    return out;
}
#endif

#if ROM_NARX
/* models.rom.narx_evaluator._friction: M(|w|), linear between the k nodes, held beyond */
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

/* models.rom.narx_evaluator.narx_step: *flags as rom_static's; state untouched on -1 */
static double rom_narx(double *state, double force, double omega, int *flags) {
    double f_lo = PACKED[3], f_hi = PACKED[4], w_hi = PACKED[6], y;
    int m = (int)PACKED[7], size = (int)PACKED[8], k = (int)PACKED[11];
    int n_reg = m + 1, scratch = m + 1, base = NARX_HEADER + m + 2 * k;
    if (!(isfinite(force) && isfinite(omega))) {
        *flags = -1;
        return NAN;
    }
    *flags = 0;
    if (force < f_lo || force > f_hi) {
        force = fmin(fmax(force, f_lo), f_hi);
        *flags = CLAMPED_INPUT;
    }
    if (fabs(omega) > w_hi) *flags = CLAMPED_INPUT;
    filter_step(NARX_HEADER, m, force / f_hi, state, 0, state, scratch);
    if (omega != 0.0)
        state[m] = copysign(narx_friction(PACKED + NARX_HEADER + m,
                                          PACKED + NARX_HEADER + m + k, k, omega), omega);
#if ROM_KIND == KIND_NARX_FFNN
    y = ffnn_sum(base, size, n_reg, state, scratch);
#else
    {
        int last = base + (size - 1) * (n_reg + 1), top = 0, j;
        for (j = 0; j < n_reg; j++) top += (int)PACKED[last + j];
        legendre_tables(state, scratch, n_reg, top);
        y = pce_sum(base, size, n_reg, state, scratch);
    }
#endif
    if (y <= 0.0) return 0.0;
    return limit_output(NARX_LIMITS_AT, y * PACKED[10] * state[m], flags);
}
#endif

#if ROM_BB_NARX
/* models.rom.blackbox_narx.blackbox_narx_step: *flags 1 when an input left the box (its own
 * flag, no output limits in this layout), -1 for a non-finite input (state untouched), else 0 */
static double rom_bb_narx(double *state, const double *u, int *flags) {
    int d = (int)PACKED[2], m = (int)PACKED[3], size = (int)PACKED[4];
    int n_reg = d * (m + 1), poles = BB_HEADER + 2 * d, scratch = d * m, base = poles + m, i;
    double f, y;
    for (i = 0; i < d; i++) {
        if (!isfinite(u[i])) {
            *flags = -1;
            return NAN;
        }
    }
    *flags = 0;
    for (i = 0; i < d; i++) {
        double lo = PACKED[BB_HEADER + 2 * i], hi = PACKED[BB_HEADER + 2 * i + 1];
        double r = (u[i] - lo) / (hi - lo);
        if (r < 0.0) { r = 0.0; *flags = 1; }
        else if (r > 1.0) { r = 1.0; *flags = 1; }
        filter_step(poles, m, r, state, i * m, state, scratch + i * (m + 1) * TABLE);
    }
#if ROM_KIND == KIND_BB_NARX_PCE
    legendre_tables(state, scratch, n_reg, (int)PACKED[10]);
    f = pce_sum(base, size, n_reg, state, scratch);
#else
    f = ffnn_sum(base, size, n_reg, state, scratch);
#endif
    y = PACKED[8] + 0.5 * (f + 1.0) * (PACKED[9] - PACKED[8]);
    if (PACKED[6] != 0.0 && y < PACKED[7]) y = PACKED[7];
    return y;
}
#endif
