/* FMI 2.0 co-simulation wrapper of one ROM (the evaluator in the kernels above).
 * Real value references: inputs 0 .. N_INPUTS - 1, then the output (N_INPUTS).
 * Integer value reference 0: the evaluator's flags (0; the bits CLAMPED_INPUT, an input clamped
 * to the box, and CLAMPED_OUTPUT, the output clamped to its limits; -1 for a non-finite input).
 * Static ROMs (ROM_STEP == 0) are evaluated at the current inputs (direct feedthrough);
 * dynamic ROMs advance their state by round(h / ROM_STEP) steps per doStep, inputs held, and
 * report the flags of those steps or-ed together (a clamp in any of them is seen). */

typedef struct {
    double u[N_INPUTS];
    double y;
    int clamped;
    double state[N_STATE];
    double time;
    fmi2CallbackFunctions cb;
    char name[64];
} Instance;

static void rom_log(Instance *c, fmi2Status status, const char *message) {
    if (c->cb.logger) c->cb.logger(c->cb.componentEnvironment, c->name, status, "error", message);
}

static void rom_reset(Instance *c) {
    int i;
    for (i = 0; i < N_INPUTS; i++) c->u[i] = 0.0;
    for (i = 0; i < N_STATE; i++) c->state[i] = 0.0;
    c->y = 0.0;
    c->clamped = 0;
    c->time = 0.0;
}

static void rom_output(Instance *c) {
#if ROM_STATIC
    c->y = rom_static(c->u[0], c->u[1], &c->clamped);
#else
    (void)c;
#endif
}

static int rom_advance(Instance *c, double h) {
#if ROM_STATIC
    (void)h;
    rom_output(c);
    return 1;
#else
    long n = (long)floor(h / ROM_STEP + 0.5), i;
    int flags = 0, step_flags;
    if (n < 1 || fabs(h - n * ROM_STEP) > 1e-9 * h) return 0;
    for (i = 0; i < n; i++) {
#if ROM_NARX
        c->y = rom_narx(c->state, c->u[0], c->u[1], &step_flags);
#else
        c->y = rom_bb_narx(c->state, c->u, &step_flags);
#endif
        flags |= step_flags; /* -1 (a held non-finite input: every step) stays -1 */
    }
    c->clamped = flags;
    return 1;
#endif
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging) {
    Instance *c;
    (void)resources; (void)visible; (void)logging;
    if (type != fmi2CoSimulation || guid == NULL || strcmp(guid, ROM_GUID) != 0) {
        if (cb && cb->logger)
            cb->logger(cb->componentEnvironment, name, fmi2Error, "error",
                       "expected a co-simulation instance with the GUID of this FMU");
        return NULL;
    }
    c = (Instance *)calloc(1, sizeof(Instance));
    if (c == NULL) return NULL;
    if (cb) c->cb = *cb;
    strncpy(c->name, name ? name : "rom", sizeof(c->name) - 1);
    rom_reset(c);
    rom_output(c);
    return c;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_def, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stop_def, fmi2Real stop) {
    (void)tol_def; (void)tol; (void)stop_def; (void)stop;
    ((Instance *)c)->time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    rom_output((Instance *)c);
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) {
    rom_reset((Instance *)c);
    rom_output((Instance *)c);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Instance *inst = (Instance *)c;
    size_t i;
    rom_output(inst);
    for (i = 0; i < n; i++) {
        if (vr[i] < N_INPUTS) v[i] = inst->u[vr[i]];
        else if (vr[i] == N_INPUTS) v[i] = inst->y;
        else { rom_log(inst, fmi2Error, "fmi2GetReal: unknown value reference"); return fmi2Error; }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[]) {
    Instance *inst = (Instance *)c;
    size_t i;
    rom_output(inst);
    for (i = 0; i < n; i++) {
        if (vr[i] != 0) { rom_log(inst, fmi2Error, "fmi2GetInteger: unknown value reference"); return fmi2Error; }
        v[i] = inst->clamped;
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[]) {
    (void)vr; (void)v;
    return n == 0 ? fmi2OK : (rom_log((Instance *)c, fmi2Error, "no Boolean variables"), fmi2Error);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[]) {
    (void)vr; (void)v;
    return n == 0 ? fmi2OK : (rom_log((Instance *)c, fmi2Error, "no String variables"), fmi2Error);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[]) {
    Instance *inst = (Instance *)c;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] >= N_INPUTS) { rom_log(inst, fmi2Error, "fmi2SetReal: only inputs can be set"); return fmi2Error; }
        inst->u[vr[i]] = v[i];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[]) {
    (void)vr; (void)v;
    return n == 0 ? fmi2OK : (rom_log((Instance *)c, fmi2Error, "no Integer inputs"), fmi2Error);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[]) {
    (void)vr; (void)v;
    return n == 0 ? fmi2OK : (rom_log((Instance *)c, fmi2Error, "no Boolean inputs"), fmi2Error);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[]) {
    (void)vr; (void)v;
    return n == 0 ? fmi2OK : (rom_log((Instance *)c, fmi2Error, "no String inputs"), fmi2Error);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)c; (void)s; (void)n; return fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)c; (void)s; (void)b; (void)n; return fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s) {
    (void)c; (void)b; (void)n; (void)s; return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)v; return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)order; (void)v; return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    Instance *inst = (Instance *)c;
    (void)no_prior;
    if (!(h > 0.0) || !rom_advance(inst, h)) {
        rom_log(inst, fmi2Error, "fmi2DoStep: the step must be a positive multiple of the ROM step");
        return fmi2Error;
    }
    inst->time = t + h;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    if (k == fmi2LastSuccessfulTime) { *v = ((Instance *)c)->time; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
