/*
 * Compiled twin of safetysupervisor_model.PythonSupervisor.sample: one sample of the safety
 * supervisor, the checks S1-S11 and the latch (README sections 2, 3, 7).
 *
 * Written check for check and operation for operation as the Python twin (same order of
 * evaluation, no fused multiply-add: build with -ffp-contract=off), so that both take the
 * same decisions on the same bits and keep the same state; tests/test_supervisor_core.py
 * checks it. Plain C, no Python headers: loaded with ctypes, independent of the Python
 * version.
 *
 * buf  the parameters, in the order of the fields of SupervisorParameters (enum P_*),
 *      then the state and the sample (enum S_*, from buf + NPAR): the sample x at S_X, its
 *      time at S_T; the previous sample, counters and timers, the latched outputs
 *
 * Returns 0: outputs unchanged; 1: the outputs changed (a trip latched or a reset); and,
 * leaving the state untouched, -1: every input finite but their sum is not (the Python twin
 * decides that case itself), -2: |F_HM| too close to F_max (or out of the range where the
 * squares are exact enough) to decide it as Python's math.hypot does: the caller sets
 * s[S_FORCE] to 0 or 1 from math.hypot and calls again.
 */
#include <math.h>

enum { P_F_MAX, P_THM_MAX1, P_THM_MAX2, P_Q_MIN1, P_Q_MAX1, P_Q_MIN2, P_Q_MAX2, P_DQ_MAX1,
       P_DQ_MAX2, P_FROZEN_SAMPLES, P_AGE_MAX, P_U_MAX, P_SAT_TIME_MAX, P_THM_TOL,
       P_THM_TOL_REL, P_IA_TOL, P_IA_TOL_REL, P_PLAUSIBILITY_SAMPLES, P_L1, P_L2, P_RA, P_LA,
       P_KE, P_ENFORCE, P_RESET, P_THM_OPP, P_OPP_SAMPLES, P_SAFE_STATE, P_KT, P_KP_FB1,
       P_KD_FB1, P_KP_FB2, P_KD_FB2, P_KP2_FB, P_KI2_FB, P_STOP_TIME_MAX,
       /* Eq. S13, the one-drive law (run in Python, not read here) */
       P_KP_ONE1, P_KD_ONE1, P_KI_ONE1, P_KAPPA_ONE1, P_KAPPA_D_ONE1,
       P_KP_ONE2, P_KD_ONE2, P_KI_ONE2, P_KAPPA_ONE2, P_KAPPA_D_ONE2, NPAR };

enum { FX, FY, TZ, THM1, THM2, Q1, Q2, DQ1, DQ2, I1, I2, U1, U2, NIN };
#define NSENSORS U1

enum { S_K = 0, S_T_PREV = 1, S_HAS_PREV = 2, S_PREV = 3, S_FROZEN = S_PREV + NIN,
       S_PLAUS = S_FROZEN + NSENSORS, S_MOTOR = S_PLAUS + 2, S_CHANGED_AT = S_MOTOR + 2,
       S_SAT_SINCE = S_CHANGED_AT + 2, S_SAT_SIGN = S_SAT_SINCE + 2,
       S_STO_VISIBLE_PREV = S_SAT_SIGN + 2, S_OUT = S_STO_VISIBLE_PREV + 1,   /* 5 values */
       S_RESET_SEEN = S_OUT + 5, S_A_CACHE = S_RESET_SEEN + 1,                  /* dt, a, beta */
       S_OPP = S_A_CACHE + 3, S_X = S_OPP + 2, S_T = S_X + NIN, S_FORCE = S_T + 1, NSTATE };

enum { NON_FINITE = 1, FORCE, TORQUE, RANGE, SPEED, FROZEN, AGE, SATURATED, THM_IMPLAUSIBLE,
       MOTOR_IMPLAUSIBLE, OPPOSES };

#define TIME_EPS 1e-9
#define SAT_REL 1e-9
/* |F_HM| from the squares is decided here only this far (relative) from F_max */
#define FORCE_BAND 1e-12

/* joint of each input: 0 none, 1 shoulder, 2 elbow (INPUTS' fourth column) */
static const int JOINT[NIN] = {0, 0, 0, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2};

int safetysupervisor_nstate(void) { return NSTATE; }
int safetysupervisor_npar(void) { return NPAR; }

/* Python's sum() of floats: left to right from the first */
static double sum13(const double *v)
{
    double s = v[0];
    for (int i = 1; i < NIN; i++)
        s += v[i];
    return s;
}

/* the timed violations (S6-S11), as _advance_counters; code and joint */
static int advance(const double *p, double *s, const double *x, double t, int finite,
                   int *joint)
{
    double *prev = s + S_PREV, *frozen = s + S_FROZEN, *plaus = s + S_PLAUS;
    double *motor = s + S_MOTOR, *changed_at = s + S_CHANGED_AT;
    double *sat_since = s + S_SAT_SINCE, *sat_sign = s + S_SAT_SIGN, *opp = s + S_OPP;
    const int first = s[S_HAS_PREV] == 0.0;
    int saturated[2] = {0, 0};
    /* (S6) frozen sensors: unchanged to the bit */
    for (int i = 0; i < NSENSORS; i++)
        frozen[i] = (!first && x[i] == prev[i]) ? frozen[i] + 1.0 : 0.0;
    /* (S7), (S8): the commands' last change and their saturation */
    const double limit = p[P_U_MAX] * (1.0 - SAT_REL);
    for (int j = 0; j < 2; j++) {
        const double u = x[U1 + j];
        if (first || u != prev[U1 + j])
            changed_at[j] = t;
        if (fabs(u) >= limit) {
            saturated[j] = 1;
            const double sign = copysign(1.0, u);
            if (sat_sign[j] != sign) {
                sat_since[j] = t;
                sat_sign[j] = sign;
            }
            /* (S11) the saturated command against the wearer's torque, which grows */
            opp[j] = (!first && sign * x[THM1 + j] < -p[P_THM_OPP]
                      && sign * (x[THM1 + j] - prev[THM1 + j]) < 0.0) ? opp[j] + 1.0 : 0.0;
        } else {
            sat_sign[j] = 0.0;
            sat_since[j] = NAN;
            opp[j] = 0.0;
        }
    }
    if (finite) {
        /* (S9) T_HM against J^T(q_M) F_HM (torque_residuals) */
        const double q1 = x[Q1], q12 = x[Q1] + x[Q2];
        const double c12 = cos(q12), s12 = sin(q12);
        const double jx2 = p[P_L2] * c12, jy2 = p[P_L2] * s12;
        const double jx1 = p[P_L1] * cos(q1) + jx2, jy1 = p[P_L1] * sin(q1) + jy2;
        const double fx = x[FX], fy = x[FY], tz = x[TZ];
        const double e1 = jx1 * fx + jy1 * fy + tz;
        const double e2 = jx2 * fx + jy2 * fy + tz;
        const double r1 = x[THM1] - e1, b1 = p[P_THM_TOL] + p[P_THM_TOL_REL] * fabs(e1);
        const double r2 = x[THM2] - e2, b2 = p[P_THM_TOL] + p[P_THM_TOL_REL] * fabs(e2);
        plaus[0] = fabs(r1) > b1 ? plaus[0] + 1.0 : 0.0;
        plaus[1] = fabs(r2) > b2 ? plaus[1] + 1.0 : 0.0;
        /* (S10) the armature model (_motor, current_residuals) */
        if (!first && isfinite(sum13(prev)) && s[S_STO_VISIBLE_PREV] < 0.5) {
            const double dt = t - s[S_T_PREV];
            if (dt > 0.0) {
                double a, beta;
                if (dt != s[S_A_CACHE]) {
                    const double tau = p[P_LA] / p[P_RA];
                    a = exp(-dt / tau);
                    beta = 1.0 - tau * (1.0 - a) / dt;
                    s[S_A_CACHE] = dt;
                    s[S_A_CACHE + 1] = a;
                    s[S_A_CACHE + 2] = beta;
                } else {
                    a = s[S_A_CACHE + 1];
                    beta = s[S_A_CACHE + 2];
                }
                const double g = 1.0 - a;
                for (int j = 0; j < 2; j++) {
                    const double w0 = prev[DQ1 + j], w1 = x[DQ1 + j];
                    const double predicted = (a * prev[I1 + j]
                        + (g * prev[U1 + j] - p[P_KE] * (g * w0 + beta * (w1 - w0))) / p[P_RA]);
                    const double bound = p[P_IA_TOL] + p[P_IA_TOL_REL] * fabs(x[I1 + j])
                        + g * p[P_KE] / p[P_RA] * fabs(w1 - w0);
                    const double residual = x[I1 + j] - predicted;
                    motor[j] = fabs(residual) > bound ? motor[j] + 1.0 : 0.0;
                }
            }
        } else {
            motor[0] = motor[1] = 0.0;
        }
    } else {
        plaus[0] = plaus[1] = 0.0;
        motor[0] = motor[1] = 0.0;
    }
    /* the timed violations, in the order of their codes */
    const double n = p[P_FROZEN_SAMPLES];
    if (n > 0.0)
        for (int i = 0; i < NSENSORS; i++)
            if (frozen[i] >= n) {
                *joint = JOINT[i];
                return FROZEN;
            }
    for (int j = 0; j < 2; j++)
        if (!saturated[j] && t - changed_at[j] > p[P_AGE_MAX] + TIME_EPS) {
            *joint = j + 1;
            return AGE;
        }
    for (int j = 0; j < 2; j++)
        if (saturated[j] && t - sat_since[j] > p[P_SAT_TIME_MAX] + TIME_EPS) {
            *joint = j + 1;
            return SATURATED;
        }
    for (int j = 0; j < 2; j++)
        if (plaus[j] >= p[P_PLAUSIBILITY_SAMPLES]) {
            *joint = j + 1;
            return THM_IMPLAUSIBLE;
        }
    for (int j = 0; j < 2; j++)
        if (motor[j] >= p[P_PLAUSIBILITY_SAMPLES]) {
            *joint = j + 1;
            return MOTOR_IMPLAUSIBLE;
        }
    for (int j = 0; j < 2; j++)
        if (p[P_OPP_SAMPLES] > 0.0 && opp[j] >= p[P_OPP_SAMPLES]) {
            *joint = j + 1;
            return OPPOSES;
        }
    *joint = 0;
    return 0;
}

static int sample(const double *p, double *s)
{
    const double *x = s + S_X;
    const double t = s[S_T];
    const int finite = isfinite(sum13(x));
    int reason = 0, joint = 0;
    if (!finite) {                                         /* (S1) immediate, first of all */
        int n = -1;
        for (int i = 0; i < NIN; i++)
            if (!isfinite(x[i])) {
                n = i;
                break;
            }
        if (n < 0)
            return -1;
        reason = NON_FINITE;
        joint = JOINT[n];
        advance(p, s, x, t, 0, &(int){0});
    } else {
        int force;
        if (s[S_FORCE] >= 0.0) {
            force = s[S_FORCE] > 0.5;
        } else {                                           /* (S2) the wearer's force */
            const double ss = x[FX] * x[FX] + x[FY] * x[FY];
            const double f = sqrt(ss), fmax = p[P_F_MAX];
            if (!(ss <= 1e290))                            /* the squares may overflow */
                return -2;
            if (ss < 1e-290) {             /* |F_HM| < 1.5e-145: below any F_max > 1e-140 */
                if (!(fmax > 1e-140))
                    return -2;
                force = 0;
            } else if (f > fmax * (1.0 + FORCE_BAND))
                force = 1;
            else if (f < fmax * (1.0 - FORCE_BAND))
                force = 0;
            else
                return -2;
        }
        const double q1 = x[Q1], q2 = x[Q2];
        if (force) {
            reason = FORCE;
        } else if (fabs(x[THM1]) > p[P_THM_MAX1]) {        /* (S3) joint torques */
            reason = TORQUE; joint = 1;
        } else if (fabs(x[THM2]) > p[P_THM_MAX2]) {
            reason = TORQUE; joint = 2;
        } else if (!(p[P_Q_MIN1] <= q1 && q1 <= p[P_Q_MAX1])) {   /* (S4) soft range */
            reason = RANGE; joint = 1;
        } else if (!(p[P_Q_MIN2] <= q2 && q2 <= p[P_Q_MAX2])) {
            reason = RANGE; joint = 2;
        } else if (fabs(x[DQ1]) > p[P_DQ_MAX1]) {          /* (S5) joint speed */
            reason = SPEED; joint = 1;
        } else if (fabs(x[DQ2]) > p[P_DQ_MAX2]) {
            reason = SPEED; joint = 2;
        }
        int tjoint;
        const int timed = advance(p, s, x, t, 1, &tjoint);
        if (!reason) {
            reason = timed;
            joint = tjoint;
        }
    }
    /* the latch (sample) */
    double *out = s + S_OUT;
    const int reset = p[P_RESET] != s[S_RESET_SEEN];
    s[S_RESET_SEEN] = p[P_RESET];
    const double sto_before = out[0];
    int changed = 0;
    if (out[3] == 0.0) {
        if (reason) {
            out[0] = p[P_ENFORCE] != 0.0 ? 1.0 : 0.0;
            out[1] = 1.0;
            out[2] = t;
            out[3] = reason;
            out[4] = joint;
            changed = 1;
        }
    } else if (reset && !reason) {
        out[0] = 0.0;
        out[1] = 0.0;
        out[2] = -1.0;
        out[3] = 0.0;
        out[4] = 0.0;
        changed = 1;
    }
    s[S_STO_VISIBLE_PREV] = sto_before;
    for (int i = 0; i < NIN; i++)
        s[S_PREV + i] = x[i];
    s[S_HAS_PREV] = 1.0;
    s[S_T_PREV] = t;
    s[S_K] += 1.0;
    return changed;
}

/* One sample: buf holds the parameters (NPAR values) followed by the state (NSTATE), one
 * array so that a ctypes call passes one argument. */
int safetysupervisor_sample(double *buf)
{
    return sample(buf, buf + NPAR);
}
