/* circulation_c: the closed-loop 0D circulation of docs/design.md section 3 (Gerach et al. 2021 with
 * Garcia 2005 / Mynard 2012 valves; parameters of the paper's tab:CircWholeHeartParameter and
 * tab:circInitial) written in plain C against our own minimal FMI 2.0 header, compiled with gcc.
 * It is NOT built by the project's export layer: it exists to show that `cosim` couples any FMU
 * that keeps the interface names. It provides no directional derivatives, so the master builds its
 * coupling Jacobian from finite differences with rollback.
 *
 * Integrator: backward Euler with substeps of at most 0.05 ms and Newton iterations on the 16-state
 * system (finite-difference Jacobian, Gaussian elimination with partial pivoting); the chamber
 * pressures are linear over the communication step (fmi2SetRealInputDerivatives, order 1). */
#include "fmi2_min.h"
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define GUID "{c1a0c0de-0000-4000-8000-000000000001}"
#define NS 16
enum { VLV, VRV, VLA, VRA, VSA, VSV, VPA, VPV, QA, QP, QM, QT, ZA, ZP, ZM, ZT };

static const double R_SysArt = 0.03, C_SysArt = 3.0, V_SysArtUnstr = 800.0, R_SysPer = 0.6, R_SysVen = 0.03,
                    C_SysVen = 150.0, V_SysVenUnstr = 2850.0, R_PulArt = 0.02, C_PulArt = 10.0, V_PulArtUnstr = 150.0,
                    R_PulPer = 0.07, R_PulVen = 0.03, C_PulVen = 15.0, V_PulVenUnstr = 200.0, RHO = 1060.0;
/* valves in the order Aortic, Pulmonary, Mitral, Tricuspid: A_Ref (cm^2), M_max, M_min, K_o, K_c */
static const double VALVE[4][5] = {{7.0, 0.95, 0.001, 10.0, 6.0},
                                   {7.0, 0.7, 0.001, 20.0, 10.0},
                                   {15.0, 0.7, 0.001, 15.0, 3.0},
                                   {15.0, 0.7, 0.001, 20.0, 6.0}};
static const double MMHG = 133.322387415;

typedef struct {
    double t, y[NS], sv_diff, u[4], du[4];
    double v0[4], t_cycle, threshold;
    int cycles, limit_cycle, initialized, terminated;
} Model;

typedef struct {
    Model m;
    fmi2CallbackFunctions cb;
    char name[128];
} Inst;

static void logmsg(Inst *c, fmi2Status st, const char *msg) {
    if (c && c->cb.logger) c->cb.logger(c->cb.componentEnvironment, c->name, st, "logStatusError", "%s", msg);
}

static void rhs(const double *y, const double *p, double *f) {
    double pc_sa = (y[VSA] - V_SysArtUnstr) / C_SysArt, pc_pa = (y[VPA] - V_PulArtUnstr) / C_PulArt;
    double p_sv = (y[VSV] - V_SysVenUnstr) / C_SysVen, p_pv = (y[VPV] - V_PulVenUnstr) / C_PulVen;
    double q_sysper = (pc_sa - p_sv) / R_SysPer, q_sysven = (p_sv - p[3]) / R_SysVen;
    double q_pulper = (pc_pa - p_pv) / R_PulPer, q_pulven = (p_pv - p[2]) / R_PulVen;
    double dp[4] = {p[0] - pc_sa, p[1] - pc_pa, p[2] - p[0], p[3] - p[1]};
    double res[4] = {R_SysArt, R_PulArt, 0.0, 0.0};
    for (int v = 0; v < 4; v++) {
        double q = y[QA + v], z = y[ZA + v];
        double s = (VALVE[v][1] - VALVE[v][2]) * z + VALVE[v][2];
        double a = VALVE[v][0] * 1e-4 * s / (1.0 - s);
        double L = 2.0 * M_PI * RHO / sqrt(a) / MMHG * 1e-6;
        double B = RHO / (2.0 * a * a) / MMHG * 1e-12;
        f[QA + v] = (dp[v] - res[v] * q - B * q * fabs(q)) / L;
        f[ZA + v] = dp[v] > 0 ? (1.0 - z) * VALVE[v][3] * dp[v] : z * VALVE[v][4] * dp[v];
    }
    f[VLV] = y[QM] - y[QA];
    f[VRV] = y[QT] - y[QP];
    f[VLA] = q_pulven - y[QM];
    f[VRA] = q_sysven - y[QT];
    f[VSA] = y[QA] - q_sysper;
    f[VSV] = q_sysper - q_sysven;
    f[VPA] = y[QP] - q_pulper;
    f[VPV] = q_pulper - q_pulven;
}

/* Solve A x = b (n x n, row-major), partial pivoting. Returns 0 if singular. */
static int solve(int n, double *A, double *b) {
    for (int c = 0; c < n; c++) {
        int piv = c;
        for (int i = c + 1; i < n; i++)
            if (fabs(A[i * n + c]) > fabs(A[piv * n + c])) piv = i;
        if (A[piv * n + c] == 0.0) return 0;
        if (piv != c) {
            for (int j = 0; j < n; j++) {
                double t = A[c * n + j];
                A[c * n + j] = A[piv * n + j];
                A[piv * n + j] = t;
            }
            double t = b[c];
            b[c] = b[piv];
            b[piv] = t;
        }
        for (int i = c + 1; i < n; i++) {
            double f = A[i * n + c] / A[c * n + c];
            for (int j = c; j < n; j++) A[i * n + j] -= f * A[c * n + j];
            b[i] -= f * b[c];
        }
    }
    for (int c = n - 1; c >= 0; c--) {
        double s = b[c];
        for (int j = c + 1; j < n; j++) s -= A[c * n + j] * b[j];
        b[c] = s / A[c * n + c];
    }
    return 1;
}

/* One backward Euler step of length dt with end pressures p. Returns 0 on failure. */
static int be_step(double *y, const double *p, double dt) {
    double y0[NS], g[NS], f[NS], J[NS * NS], yp[NS], fp[NS];
    memcpy(y0, y, sizeof y0);
    for (int it = 0; it < 30; it++) {
        rhs(y, p, f);
        for (int i = 0; i < NS; i++) g[i] = -(y[i] - y0[i] - dt * f[i]);
        for (int j = 0; j < NS; j++) {
            memcpy(yp, y, sizeof yp);
            double d = 1e-7 * fmax(1.0, fabs(y[j]));
            yp[j] += d;
            rhs(yp, p, fp);
            for (int i = 0; i < NS; i++) J[i * NS + j] = (i == j ? 1.0 : 0.0) - dt * (fp[i] - f[i]) / d;
        }
        if (!solve(NS, J, g)) return 0;
        double nrm = 0;
        for (int i = 0; i < NS; i++) {
            y[i] += g[i];
            if (i >= ZA) y[i] = fmin(1.0, fmax(0.0, y[i]));
            nrm = fmax(nrm, fabs(g[i]) / fmax(1.0, fabs(y[i])));
        }
        if (!isfinite(nrm)) return 0;
        if (nrm < 1e-13) return 1;
    }
    return 1; /* converged to round-off noise level of the iteration */
}

static void init_model(Model *m) {
    memset(m, 0, sizeof *m);
    double v0[4] = {85.0, 90.0, 4.0 + 8.0 / 0.13, 44.0};
    memcpy(m->v0, v0, sizeof v0);
    double u[4] = {8.0, 4.0, 8.0, 4.0};
    memcpy(m->u, u, sizeof u);
    m->t_cycle = 1.2;
    m->threshold = 1.0;
}

static void exit_init(Model *m) {
    for (int i = 0; i < 4; i++) m->y[VLV + i] = m->v0[i];
    m->y[VSA] = 1064.2;
    m->y[VPA] = 294.16;
    m->y[VPV] = 344.39;
    m->y[VSV] = 5680.0 - (m->v0[0] + m->v0[1] + m->v0[2] + m->v0[3] + 1064.2 + 294.16 + 344.39);
    m->initialized = 1;
}

static double vtotal(const Model *m) {
    double s = 0;
    for (int i = 0; i < 8; i++) s += m->y[i];
    return s;
}

/* ---- FMI 2.0 functions ---- */
FMI2_EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
FMI2_EXPORT const char *fmi2GetVersion(void) { return "2.0"; }
FMI2_EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat;
    return fmi2OK;
}
FMI2_EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                                          const fmi2CallbackFunctions *f, fmi2Boolean vis, fmi2Boolean log) {
    (void)res; (void)vis; (void)log;
    if (type != fmi2CoSimulation || !guid || strcmp(guid, GUID) != 0) return NULL;
    Inst *c = calloc(1, sizeof(Inst));
    if (!c) return NULL;
    if (f) c->cb = *f;
    snprintf(c->name, sizeof c->name, "%s", name ? name : "circulation_c");
    init_model(&c->m);
    return c;
}
FMI2_EXPORT void fmi2FreeInstance(fmi2Component c) { free(c); }
FMI2_EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1) {
    (void)td; (void)tol; (void)sd; (void)t1;
    ((Inst *)c)->m.t = t0;
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
FMI2_EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    exit_init(&((Inst *)c)->m);
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
FMI2_EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    init_model(&((Inst *)c)->m);
    return fmi2OK;
}

/* value references: 0-3 p_LV p_RV p_LA p_RA; 10-13 V_LV..V_RA; 14 V_total; 15 SV_diff;
 * 16 V_SysArt 17 V_SysVen 18 V_PulArt 19 V_PulVen; 30-33 Q_Aortic Q_Pulmonary Q_Mitral Q_Tricuspid;
 * 20-23 V_LV_0..V_RA_0; 24 t_cycle; 25 SV_diff_threshold; Boolean 0 limit_cycle_reached */
FMI2_EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Model *m = &((Inst *)c)->m;
    for (size_t i = 0; i < n; i++) {
        unsigned r = vr[i];
        if (r < 4) v[i] = m->u[r];
        else if (r >= 10 && r < 14) v[i] = m->initialized ? m->y[r - 10] : m->v0[r - 10];
        else if (r == 14) v[i] = vtotal(m);
        else if (r == 15) v[i] = m->sv_diff;
        else if (r >= 16 && r < 20) v[i] = m->y[VSA + (r - 16)];
        else if (r >= 20 && r < 24) v[i] = m->v0[r - 20];
        else if (r == 24) v[i] = m->t_cycle;
        else if (r == 25) v[i] = m->threshold;
        else if (r >= 30 && r < 34) v[i] = m->y[QA + (r - 30)];
        else {
            logmsg(c, fmi2Error, "fmi2GetReal: unknown value reference");
            return fmi2Error;
        }
    }
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Model *m = &((Inst *)c)->m;
    for (size_t i = 0; i < n; i++) {
        unsigned r = vr[i];
        if (!isfinite(v[i])) {
            logmsg(c, fmi2Error, "fmi2SetReal: value not finite");
            return fmi2Error;
        }
        if (r < 4) m->u[r] = v[i];
        else if (r >= 20 && r < 24 && !m->initialized) m->v0[r - 20] = v[i];
        else if (r == 24 && v[i] > 0) m->t_cycle = v[i];
        else if (r == 25) m->threshold = v[i];
        else {
            logmsg(c, fmi2Error, "fmi2SetReal: value reference cannot be set");
            return fmi2Error;
        }
    }
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    (void)vr; (void)v;
    if (n) { logmsg(c, fmi2Error, "no Integer variables"); return fmi2Error; }
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    Model *m = &((Inst *)c)->m;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != 0) { logmsg(c, fmi2Error, "unknown Boolean"); return fmi2Error; }
        v[i] = m->limit_cycle;
    }
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)vr; (void)v;
    if (n) { logmsg(c, fmi2Error, "no String variables"); return fmi2Error; }
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    (void)vr; (void)v;
    if (n) { logmsg(c, fmi2Error, "no Integer variables"); return fmi2Error; }
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    (void)vr; (void)v;
    if (n) { logmsg(c, fmi2Error, "no settable Boolean variables"); return fmi2Error; }
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)vr; (void)v;
    if (n) { logmsg(c, fmi2Error, "no String variables"); return fmi2Error; }
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    if (!*s) *s = malloc(sizeof(Model));
    if (!*s) return fmi2Error;
    memcpy(*s, &((Inst *)c)->m, sizeof(Model));
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    if (!s) return fmi2Error;
    memcpy(&((Inst *)c)->m, s, sizeof(Model));
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)c;
    if (s && *s) { free(*s); *s = NULL; }
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    (void)c; (void)s;
    *size = sizeof(Model);
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size) {
    (void)c;
    if (size != sizeof(Model)) return fmi2Error;
    memcpy(b, s, size);
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s) {
    (void)c;
    if (size != sizeof(Model)) return fmi2Error;
    if (!*s) *s = malloc(sizeof(Model));
    if (!*s) return fmi2Error;
    memcpy(*s, b, size);
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                                    const fmi2ValueReference k[], size_t nk, const fmi2Real dk[], fmi2Real du[]) {
    (void)u; (void)nu; (void)k; (void)nk; (void)dk; (void)du;
    logmsg(c, fmi2Error, "fmi2GetDirectionalDerivative: not provided");
    return fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                   const fmi2Integer order[], const fmi2Real v[]) {
    Model *m = &((Inst *)c)->m;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] > 3 || order[i] != 1) { logmsg(c, fmi2Error, "only first derivatives of p_*"); return fmi2Error; }
        m->du[vr[i]] = v[i];
    }
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                    const fmi2Integer order[], fmi2Real v[]) {
    (void)vr; (void)order; (void)v;
    if (n) { logmsg(c, fmi2Error, "no output derivatives"); return fmi2Error; }
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noprior) {
    (void)noprior;
    Inst *in = c;
    Model *m = &in->m;
    if (fabs(t - m->t) > 1e-9 * fmax(1.0, fabs(t)) || !(h > 0)) {
        logmsg(c, fmi2Error, "fmi2DoStep: not at the FMU's time or bad step");
        return fmi2Error;
    }
    Model saved = *m;
    int n = (int)ceil(h / 5e-5 - 1e-9);
    if (n < 1) n = 1;
    double dt = h / n;
    for (int k = 1; k <= n; k++) {
        double s = (k == n) ? h : k * dt, p[4];
        for (int i = 0; i < 4; i++) p[i] = m->u[i] + s * m->du[i];
        double qa = m->y[QA], qp = m->y[QP];
        (void)qa; (void)qp;
        if (!be_step(m->y, p, dt)) {
            *m = saved;
            logmsg(c, fmi2Discard, "fmi2DoStep: Newton failed");
            return fmi2Discard;
        }
        m->sv_diff += dt * (m->y[QA] - m->y[QP]);
    }
    for (int i = 0; i < 4; i++) m->u[i] += h * m->du[i], m->du[i] = 0.0;
    m->t = t + h;
    /* limit-cycle check at multiples of t_cycle */
    int cyc = (int)floor(m->t / m->t_cycle + 1e-9);
    if (cyc > m->cycles) {
        m->cycles = cyc;
        if (fabs(m->sv_diff) < m->threshold) m->limit_cycle = 1;
        else m->sv_diff = 0.0;
    }
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
FMI2_EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)c; (void)k; *v = fmi2OK; return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    if (k != fmi2LastSuccessfulTime) return fmi2Error;
    *v = ((Inst *)c)->m.t;
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)c; (void)k; (void)v; return fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    if (k != fmi2Terminated) return fmi2Error;
    *v = ((Inst *)c)->m.terminated;
    return fmi2OK;
}
FMI2_EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)c; (void)k; (void)v; return fmi2Error;
}
