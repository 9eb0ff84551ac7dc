/*
 * Compiled twin of one step of the controller's law: fuzzypd_model.Law.evaluate followed by
 * Law.commit (README Eqs. 1-7), with the fuzzy scheduler's exact fast path
 * (fuzzypd_rules.make_fast_inference, README Eqs. F1-F9), both joints.
 *
 * Written operation for operation as the Python twin (same order of evaluation, the same
 * comparisons, no fused multiply-add: build with -ffp-contract=off), so that both give the
 * same bits; tests/test_controller_core.py checks it. Every number comes from the caller
 * (gains, scalings, universes, resolution): nothing of the shipped design is in here. Plain
 * C, no Python headers: loaded with ctypes, independent of the Python version.
 *
 * buf  the parameters (enum P_*: Table 1 as term indices, then J_* per joint from
 *      P_JOINT + k * NJ; the constants derived from them, X_* from P_DERIVED, written by
 *      fuzzypd_prepare), the state
 *      (S_*), the inputs of the step (I_*) and its evaluation (O_*), offsets from buf
 *
 * Returns 0: evaluated and committed (the outputs at O_*, the state at S_* advanced); 1: the
 * step is left to the Python twin, state untouched (an input or the step size not finite,
 * or a NaN reaching the fuzzy inference: the twin raises then, each with its own message).
 */
#include <math.h>

enum { P_FUZZY, P_U_MAX, P_T_F, P_KP_RULES, P_KD_RULES = P_KP_RULES + 25,
       P_JOINT = P_KD_RULES + 25 };
enum { J_KP_STAR, J_KD_STAR, J_KP2, J_KI2, J_TE_SCALE, J_DTE_SCALE, J_DKP_SCALE,
       J_DKD_SCALE, J_E_LO, J_E_HI, J_D_LO, J_D_HI, J_KP_LO, J_KP_HI, J_KD_LO, J_KD_HI,
       J_POINTS, NJ };
#define NPAR (P_JOINT + 2 * NJ)
/* per joint, derived from its parameters by fuzzypd_prepare as the twin derives them once
 * (make_fast_inference, _make_centroid): 4 / (hi - lo) of T_e and dT_e, the segment width
 * (hi - lo) / 4 of dKp and dKd, M = (points - 1) // 4 and 1 / M */
enum { X_INV_E, X_INV_D, X_S_KP, X_S_KD, X_M, X_INV_M, NX };
#define P_DERIVED NPAR

/* the state (ControllerState), the inputs of the step, its evaluation (Evaluation) */
enum { S_STEPS = P_DERIVED + 2 * NX, S_H_PREV, S_Z, S_THM_PREV = S_Z + 2, S_D_PREV = S_THM_PREV + 2,
       S_COUNT = S_D_PREV + 2,
       I_THM = S_COUNT + 2, I_TL = I_THM + 2, I_H = I_TL + 2,
       O_OUT = I_H + 1,                 /* U0, U1, Kp1_0, Kd1_0, Kp1_1, Kd1_1: the FMU's order */
       O_D = O_OUT + 6, O_TU = O_D + 2, O_TI = O_TU + 2, O_V = O_TI + 2, O_SAT = O_V + 2,
       O_OVERFLOW = O_SAT + 2,         /* 1: U0 + U1 + D0 + D1 is not finite (the law overflowed) */
       NBUF = O_OVERFLOW + 1 };

int fuzzypd_npar(void) { return NPAR; }
int fuzzypd_nbuf(void) { return NBUF; }

/* the derived constants (X_*) of both joints from the parameters; after every change of them */
void fuzzypd_prepare(double *buf)
{
    for (int k = 0; k < 2; k++) {
        const double *g = buf + P_JOINT + k * NJ;
        double *x = buf + P_DERIVED + k * NX;
        x[X_INV_E] = 4.0 / (g[J_E_HI] - g[J_E_LO]);
        x[X_INV_D] = 4.0 / (g[J_D_HI] - g[J_D_LO]);
        x[X_S_KP] = (g[J_KP_HI] - g[J_KP_LO]) / 4.0;
        x[X_S_KD] = (g[J_KD_HI] - g[J_KD_LO]) / 4.0;
        x[X_M] = floor((g[J_POINTS] - 1.0) / 4.0);
        x[X_INV_M] = 1.0 / x[X_M];
    }
}

/* _make_centroid's centroid: Eqs. F6-F9 on the output universe from lo, segments of s */
static double centroid(const double *c, double lo, double s, double M, double inv_M)
{
    double area = 0.0, moment = 0.0;
    for (int k = 0; k < 4; k++) {
        const double a = c[k], b = c[k + 1];
        if (a == 0.0 && b == 0.0)
            continue;
        double h = a < b ? a : b;
        if (h > 0.5)
            h = 0.5;
        const double tent = h - h * h;
        const double ra = 1.0 - a;
        double A = a - 0.5 * a * a + b - 0.5 * b * b - tent;                         /* F7 */
        double T = (1.0 - ra * ra * ra) / 6.0 + 0.5 * b - b * b * b / 6.0 - 0.5 * tent;
        if (a <= b) {                                                                /* F8 */
            if (0.0 < a && a < 0.5) {
                const double ts = a;
                const double j = floor(ts * M);
                const double tL = j * inv_M;
                double tR = (j + 1.0) * inv_M;
                if (tR > b)
                    tR = b;
                const double dA = 0.5 * (ts - tL) * (tR - ts);                       /* F9 */
                A += dA;
                T += dA * (tL + ts + tR) / 3.0;
            }
        } else if (0.0 < b && b < 0.5) {
            const double ts = 1.0 - b;
            const double j = floor(ts * M);
            double tL = j * inv_M;
            const double tR = (j + 1.0) * inv_M;
            if (tL < ra)
                tL = ra;
            const double dA = 0.5 * (ts - tL) * (tR - ts);                           /* F9 */
            A += dA;
            T += dA * (tL + ts + tR) / 3.0;
        }
        area += A;
        moment += (lo + (double)k * s) * A + s * T;
    }
    return moment / area;
}

/* make_fast_inference's infer (Eqs. F1-F5); 0, or 1 when an input is NaN (the twin raises) */
static int infer(const double *buf, int joint, double T_e, double dT_e, double *dKp,
                 double *dKd, int *saturated)
{
    const double *g = buf + P_JOINT + joint * NJ, *x = buf + P_DERIVED + joint * NX;
    const double e_lo = g[J_E_LO], e_hi = g[J_E_HI], d_lo = g[J_D_LO], d_hi = g[J_D_HI];
    const double inv_e = x[X_INV_E], inv_d = x[X_INV_D];
    int sat = 0;
    if (T_e < e_lo) {                                                                /* F1 */
        T_e = e_lo;
        sat = 1;
    } else if (T_e > e_hi) {
        T_e = e_hi;
        sat = 1;
    }
    if (dT_e < d_lo) {
        dT_e = d_lo;
        sat = 1;
    } else if (dT_e > d_hi) {
        dT_e = d_hi;
        sat = 1;
    }
    const double p = (T_e - e_lo) * inv_e;                                           /* F2 */
    const double q = (dT_e - d_lo) * inv_d;
    if (isnan(p) || isnan(q))            /* int(nan) raises ValueError in the twin */
        return 1;
    int i = (int)p;
    if (i > 3)
        i = 3;
    const double u = p - i;
    int j = (int)q;
    if (j > 3)
        j = 3;
    const double v = q - j;
    const double nu = 1.0 - u, nv = 1.0 - v;
    /* F3: the four rules that can fire: (i, j), (i+1, j), (i, j+1), (i+1, j+1) */
    const double w[4] = {nu < nv ? nu : nv, u < nv ? u : nv, nu < v ? nu : v, u < v ? u : v};
    /* F4: Table 1 (DELTA_KP_RULES, DELTA_KD_RULES [row dT_e][column T_e]) from the caller */
    const double *rkp = buf + P_KP_RULES + 5 * j, *rkd = buf + P_KD_RULES + 5 * j;
    const int kp[4] = {(int)rkp[i], (int)rkp[i + 1], (int)rkp[5 + i], (int)rkp[6 + i]};
    const int kd[4] = {(int)rkd[i], (int)rkd[i + 1], (int)rkd[5 + i], (int)rkd[6 + i]};
    double ckp[5] = {0.0, 0.0, 0.0, 0.0, 0.0}, ckd[5] = {0.0, 0.0, 0.0, 0.0, 0.0};
    for (int r = 0; r < 4; r++)
        if (w[r] > ckp[kp[r]])
            ckp[kp[r]] = w[r];
    for (int r = 0; r < 4; r++)
        if (w[r] > ckd[kd[r]])
            ckd[kd[r]] = w[r];
    *dKp = centroid(ckp, g[J_KP_LO], x[X_S_KP], x[X_M], x[X_INV_M]);
    *dKd = centroid(ckd, g[J_KD_LO], x[X_S_KD], x[X_M], x[X_INV_M]);
    *saturated = sat;
    return 0;
}

/* Law.joint: Eqs. 1-6 of joint k into e (O_* order less O_OUT, per joint: U, Kp1, Kd1,
 * D, T_u, T_i, v, saturated); 0, or 1 (left to the twin) */
static int joint(const double *buf, int k, double *e)
{
    const double *g = buf + P_JOINT + k * NJ;
    const double THM = buf[I_THM + k], TL = buf[I_TL + k], h_prev = buf[S_H_PREV];
    double D, dKp, dKd;
    int sat;
    if (h_prev > 0.0) {                                                              /* Eq. 2 */
        const double T_f = buf[P_T_F];
        D = (T_f * buf[S_D_PREV + k] + (THM - buf[S_THM_PREV + k])) / (T_f + h_prev);
    } else {
        D = 0.0;
    }
    if (buf[P_FUZZY] != 0.0) {                                                /* Eqs. 1, 3 */
        if (infer(buf, k, -g[J_TE_SCALE] * THM, -g[J_DTE_SCALE] * D, &dKp, &dKd, &sat))
            return 1;
    } else {
        dKp = dKd = 0.0;
        sat = 0;
    }
    const double Kp1 = g[J_KP_STAR] + g[J_DKP_SCALE] * dKp;
    const double Kd1 = g[J_KD_STAR] + g[J_DKD_SCALE] * dKd;
    const double T_u = Kp1 * THM + Kd1 * D;                                          /* Eq. 4 */
    const double T_i = T_u - TL;                                                     /* Eq. 5 */
    const double v = g[J_KP2] * T_i + buf[S_Z + k];                                  /* Eq. 6 */
    const double U_max = buf[P_U_MAX];
    e[0] = v > U_max ? U_max : (v < -U_max ? -U_max : v);
    e[1] = Kp1;
    e[2] = Kd1;
    e[3] = D;
    e[4] = T_u;
    e[5] = T_i;
    e[6] = v;
    e[7] = sat;
    return 0;
}

int fuzzypd_step(double *buf)
{
    const double h = buf[I_H];
    for (int k = 0; k < 2; k++)          /* Law.evaluate's check; its message is the twin's */
        if (!isfinite(buf[I_THM + k]) || !isfinite(buf[I_TL + k]))
            return 1;
    double e[2][8];                      /* written into buf once the step cannot fail */
    if (joint(buf, 0, e[0]) || joint(buf, 1, e[1]))
        return 1;
    if (!(h > 0.0 && isfinite(h)))       /* Law.commit's check */
        return 1;
    for (int k = 0; k < 2; k++) {
        buf[O_OUT + k] = e[k][0];
        buf[O_OUT + 2 + 2 * k] = e[k][1];
        buf[O_OUT + 3 + 2 * k] = e[k][2];
        buf[O_D + k] = e[k][3];
        buf[O_TU + k] = e[k][4];
        buf[O_TI + k] = e[k][5];
        buf[O_V + k] = e[k][6];
        buf[O_SAT + k] = e[k][7];
    }
    buf[O_OVERFLOW] = !isfinite(e[0][0] + e[1][0] + e[0][3] + e[1][3]);
    const double U_max = buf[P_U_MAX];
    for (int k = 0; k < 2; k++) {                                                    /* Eq. 7 */
        double inc = h * buf[P_JOINT + k * NJ + J_KI2] * buf[O_TI + k];
        const double v = buf[O_V + k];
        if ((v >= U_max && inc > 0.0) || (v <= -U_max && inc < 0.0))
            inc = 0.0;
        const double z = buf[S_Z + k] + inc;
        buf[S_Z + k] = z > U_max ? U_max : (z < -U_max ? -U_max : z);
        buf[S_THM_PREV + k] = buf[I_THM + k];
        buf[S_D_PREV + k] = buf[O_D + k];
        buf[S_COUNT + k] += buf[O_SAT + k];
    }
    buf[S_STEPS] += 1.0;
    buf[S_H_PREV] = h;
    return 0;
}
