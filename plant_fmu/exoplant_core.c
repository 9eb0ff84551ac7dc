/*
 * Compiled twin of exoplant_model.python_step: one communication step of
 * the exoskeleton plant (README Eqs. P1-P11) by classic RK4 with n equal sub-steps.
 *
 * The arithmetic is written operation for operation as in exoplant_model.py (same order of
 * evaluation, no fused multiply-add: build with -ffp-contract=off), so that the two agree to
 * rounding; tests/test_plant_model.py checks it. Plain C, no Python headers: it is loaded
 * with ctypes and does not depend on the Python version.
 *
 * par  folded constants, in the order of exoplant_model.CORE_CONSTANTS (enum: each name in
 *      capitals without underscores, checked by tools/build_fmus.py: exoplant_model.core_layout)
 * x    state q1, q2, dq1, dq2, i1, i2 (in/out)
 * in   u1, u2, qh1, qh2, dqh1, dqh2, sto1, sto2 (sto >= 0.5: that joint's power stage off,
 *      Eq. P10)
 * exoplant_step returns 0, or 1 when the state is no longer finite; exoplant_advance also
 * returns 1 when |x_j| exceeds limits[j] (exoplant_model.Stepper.LIMITS). exoplant_outputs
 * is the compiled twin of exoplant_model.outputs: the plant's 13 outputs (Eqs. P3, P6, P8)
 * from the state and the wearer's pose.
 *
 * exoplant_fmu_step and exoplant_fmu_outputs are the same on one array laid out as enum F_*
 * (exoplant_model.Stepper keeps its arrays there): the FMU's front-end calls them in place of
 * ExoPlant.do_step and _update_outputs (fmu_common/fmu_fastpath.h). exoplant_fmu_step returns 1,
 * leaving the step to ExoPlant.do_step, where that does more than the core's step: an input
 * whose sum is not finite (do_step names it), a command selector set (Eq. P12), a step size
 * whose sub-step count F_N is not known yet, a diverged state.
 */
#include <math.h>

enum { L1, L2, KFX, KFY, KFZ, A11, B11, A12, B12, A22, H, GA, GC, KT, B, INVLA, RALA, KELA,
       Q1MIN, Q1MAX, Q2MIN, Q2MAX, KSTOP, DSTOP, RBLA, NPAR };

#define STO_ON 0.5

/* Python's max(0.0, v): v only when it is greater */
static double pos(double v) { return v > 0.0 ? v : 0.0; }

static void f(const double *p, const double *s, double u1, double u2, int off1, int off2,
              double qh1, double qh2, double *d)
{
    const double q1 = s[0], q2 = s[1], dq1 = s[2], dq2 = s[3], i1 = s[4], i2 = s[5];
    const double l1 = p[L1], l2 = p[L2];
    const double s1 = sin(q1), c1 = cos(q1);
    const double q12 = q1 + q2;
    const double s12 = sin(q12), c12 = cos(q12);
    const double s2 = sin(q2), c2 = cos(q2);
    const double qh12 = qh1 + qh2;
    const double Jx2 = l2 * c12, Jy2 = l2 * s12;
    const double Jx1 = l1 * c1 + Jx2, Jy1 = l1 * s1 + Jy2;
    const double Fx = p[KFX] * (l1 * sin(qh1) + l2 * sin(qh12) - l1 * s1 - l2 * s12);
    const double Fy = p[KFY] * (l1 * (c1 - cos(qh1)) + l2 * (c12 - cos(qh12)));
    const double Tz = p[KFZ] * (qh12 - q12);
    const double hs = p[H] * s2;
    const double gs = p[GC] * s12;
    double r1 = p[KT] * i1 + Jx1 * Fx + Jy1 * Fy + Tz + hs * (2.0 * dq1 + dq2) * dq2
                - p[GA] * s1 - gs - p[B] * dq1;
    double r2 = p[KT] * i2 + Jx2 * Fx + Jy2 * Fy + Tz - hs * dq1 * dq1 - gs - p[B] * dq2;
    /* Eq. P11: the stops, one-sided spring-dampers beyond the range (no term inside it) */
    if (q1 < p[Q1MIN])
        r1 = r1 + pos(p[KSTOP] * (p[Q1MIN] - q1) - p[DSTOP] * dq1);
    else if (q1 > p[Q1MAX])
        r1 = r1 - pos(p[KSTOP] * (q1 - p[Q1MAX]) + p[DSTOP] * dq1);
    if (q2 < p[Q2MIN])
        r2 = r2 + pos(p[KSTOP] * (p[Q2MIN] - q2) - p[DSTOP] * dq2);
    else if (q2 > p[Q2MAX])
        r2 = r2 - pos(p[KSTOP] * (q2 - p[Q2MAX]) + p[DSTOP] * dq2);
    const double M11 = p[A11] + p[B11] * c2;
    const double M12 = p[A12] + p[B12] * c2;
    const double inv_det = 1.0 / (M11 * p[A22] - M12 * M12);
    d[0] = dq1;
    d[1] = dq2;
    d[2] = (p[A22] * r1 - M12 * r2) * inv_det;
    d[3] = (M11 * r2 - M12 * r1) * inv_det;
    /* Eq. P8, or Eq. P10 with the power stage off */
    d[4] = off1 ? -p[RBLA] * i1 - p[KELA] * dq1 : u1 * p[INVLA] - p[RALA] * i1 - p[KELA] * dq1;
    d[5] = off2 ? -p[RBLA] * i2 - p[KELA] * dq2 : u2 * p[INVLA] - p[RALA] * i2 - p[KELA] * dq2;
}

int exoplant_step(const double *p, double *x, const double *in, double h, int n)
{
    const double u1 = in[0], u2 = in[1], qh1 = in[2], qh2 = in[3], dqh1 = in[4], dqh2 = in[5];
    const int off1 = in[6] >= STO_ON, off2 = in[7] >= STO_ON;
    const double dt = h / n, half = 0.5 * dt, sixth = dt / 6.0;
    double k1[6], k2[6], k3[6], k4[6], y[6];
    int k, j;
    for (k = 0; k < n; ++k) {
        const double t0 = k * dt;
        const double a1 = qh1 + dqh1 * t0, a2 = qh2 + dqh2 * t0;
        const double m1 = a1 + dqh1 * half, m2 = a2 + dqh2 * half;
        const double e1 = a1 + dqh1 * dt, e2 = a2 + dqh2 * dt;
        f(p, x, u1, u2, off1, off2, a1, a2, k1);
        for (j = 0; j < 6; ++j) y[j] = x[j] + half * k1[j];
        f(p, y, u1, u2, off1, off2, m1, m2, k2);
        for (j = 0; j < 6; ++j) y[j] = x[j] + half * k2[j];
        f(p, y, u1, u2, off1, off2, m1, m2, k3);
        for (j = 0; j < 6; ++j) y[j] = x[j] + dt * k3[j];
        f(p, y, u1, u2, off1, off2, e1, e2, k4);
        for (j = 0; j < 6; ++j) x[j] += sixth * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]);
    }
    for (j = 0; j < 6; ++j)
        if (!isfinite(x[j])) return 1;
    return 0;
}

int exoplant_advance(const double *p, double *x, const double *in, double h, int n,
                     const double *limits)
{
    if (exoplant_step(p, x, in, h, n)) return 1;
    for (int j = 0; j < 6; ++j)
        if (fabs(x[j]) > limits[j]) return 1;
    return 0;
}

/* exoplant_model.outputs operation for operation: end_pose (Eqs. P4/P5) of the arm and of the
 * wearer, F_HM (Eq. P3), T_HM = J^T F_HM (Eq. P6: Python's sum, 0 + a + b + c), T_L = Kt i
 * (Eq. P8); the forces NaN where the poses are not finite. */
void exoplant_outputs(const double *p, const double *x, const double *qh, double *out)
{
    const double q1 = x[0], q2 = x[1], i1 = x[4], i2 = x[5];
    const double qh1 = qh[0], qh2 = qh[1];
    const double l1 = p[L1], l2 = p[L2];
    double Fx = NAN, Fy = NAN, Tz = NAN, T1 = NAN, T2 = NAN;
    if (isfinite(qh1 + qh2) && isfinite(q1 + q2)) {
        const double xM = l1 * sin(q1) + l2 * sin(q1 + q2);
        const double yM = -l1 * cos(q1) - l2 * cos(q1 + q2);
        const double phiM = q1 + q2;
        const double xH = l1 * sin(qh1) + l2 * sin(qh1 + qh2);
        const double yH = -l1 * cos(qh1) - l2 * cos(qh1 + qh2);
        const double phiH = qh1 + qh2;
        Fx = p[KFX] * (xH - xM);
        Fy = p[KFY] * (yH - yM);
        Tz = p[KFZ] * (phiH - phiM);
        const double c1 = cos(q1), s1 = sin(q1);
        const double c12 = cos(q1 + q2), s12 = sin(q1 + q2);
        T1 = 0.0 + (l1 * c1 + l2 * c12) * Fx + (l1 * s1 + l2 * s12) * Fy + 1.0 * Tz;
        T2 = 0.0 + (l2 * c12) * Fx + (l2 * s12) * Fy + 1.0 * Tz;
    }
    out[0] = q1; out[1] = q2; out[2] = x[2]; out[3] = x[3]; out[4] = i1; out[5] = i2;
    out[6] = p[KT] * i1; out[7] = p[KT] * i2;
    out[8] = T1; out[9] = T2; out[10] = Fx; out[11] = Fy; out[12] = Tz;
}

/* One array: the constants, the state, the inputs held over the step (u1, u2, qh1, qh2,
 * dqh1, dqh2, sto1, sto2), the selectors and fallback voltages (fb1, fb2, U_fb1, U_fb2), the
 * step size, the step size F_HC whose sub-step count is F_N, the limits, the wearer's pose for
 * the outputs and the 13 outputs. */
enum { F_X = NPAR, F_IN = F_X + 6, F_FB = F_IN + 8, F_H = F_FB + 4, F_HC, F_N, F_LIMITS,
       F_QH = F_LIMITS + 6, F_OUT = F_QH + 2, F_LEN = F_OUT + 13 };

int exoplant_fmu_len(void) { return F_LEN; }

int exoplant_fmu_step(double *b)
{
    const double *in = b + F_IN;
    double sum = 0.0;               /* Python's sum(inputs): one test in the common case */
    for (int j = 0; j < 8; ++j) sum += in[j];
    if (!isfinite(sum) || b[F_FB] != 0.0 || b[F_FB + 1] != 0.0 || b[F_H] != b[F_HC])
        return 1;
    return exoplant_advance(b, b + F_X, in, b[F_H], (int)b[F_N], b + F_LIMITS);
}

int exoplant_fmu_outputs(double *b)
{
    exoplant_outputs(b, b + F_X, b + F_QH, b + F_OUT);
    return 0;
}
