/* Compiled inner loop of puma_force_ros.core.plant: fixed-step integration of the
 * wrist-locked PUMA 560 in contact with a plane or sine surface.
 *
 * This is a line-by-line transcription of the pure-Python path (Puma3Arm._mcg_trig,
 * Puma3Arm._solve, Puma3Arm.accel_contact_floats, Plane / SineSurface.penetration_floats and
 * the loops of Plant._integrate_python), with the same operations in the same order, so that
 * both paths give the same numbers. It is built by puma_force_ros.core.plant_kernel with
 * -ffp-contract=off and -fno-builtin (no fused multiply-add, no sin/cos fusion): do not
 * rearrange the arithmetic here without changing the Python path the same way.
 *
 * Units: q [rad], qd [rad/s], tau [N m], step h [s], stiffness ke [N/m].
 */
#include <math.h>

#define PFR_KERNEL_VERSION 1

/* math.pi, written out so that strict C99 (no M_PI) builds it. */
static const double PI = 3.141592653589793;

/* Indices of the arm constants; the order is ARM_CONSTANTS in plant_kernel.py. */
enum {
    A_A2, A_A3, A_D4, A_D23,
    A_M2, A_CX2, A_CY2, A_I2XX, A_I2YY, A_I2XY, A_I2XZ, A_I2YZ, A_M2H2,
    A_M3, A_EX, A_EY, A_I3XX, A_I3YY, A_I3XY, A_I3XZ, A_I3YZ, A_M3H3, A_M3A2,
    A_M11C, A_M22C, A_M23C, A_M33C, A_GM2, A_GM3,
    A_FV1, A_FV2, A_FV3, A_FC1, A_FC2, A_FC3,
    A_COUNT
};

enum { SURFACE_PLANE = 0, SURFACE_SINE = 1 };

typedef struct {
    const double *a;  /* arm constants */
    int kind;         /* SURFACE_* */
    const double *s;  /* plane: nx, ny, nz, px, py, pz; sine: x_es, amplitude, period, z_es */
    int unilateral;
    double ke;        /* stiffness over the piece [N/m] */
    double t1, t2, t3;
} model_t;

int pfr_kernel_version(void) { return PFR_KERNEL_VERSION; }

int pfr_arm_constant_count(void) { return A_COUNT; }

static double sign_of(double v) { return v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : 0.0); }

/* F_e on the environment at the wrist centre (x, y, z) [m] -> f[3] [N]. */
static void contact_force(const model_t *m, double x, double y, double z, double *f)
{
    const double *s = m->s;
    double depth, nx, ny, nz;
    if (m->kind == SURFACE_PLANE) {
        nx = s[0];
        ny = s[1];
        nz = s[2];
        depth = (x - s[3]) * nx + (y - s[4]) * ny + (z - s[5]) * nz;
    } else {
        double k = 2.0 * PI / s[2];
        double phase = k * (z - s[3]);
        double slope = s[1] * k * cos(phase);
        double dist = x - s[0] - s[1] * sin(phase);
        double inv = 1.0 / sqrt(1.0 + slope * slope);
        depth = dist * inv;
        nx = inv;
        ny = 0.0;
        nz = -slope * inv;
    }
    if (depth <= 0.0 && m->unilateral) {
        f[0] = 0.0;
        f[1] = 0.0;
        f[2] = 0.0;
        return;
    }
    double fm = m->ke * depth;
    f[0] = fm * nx;
    f[1] = fm * ny;
    f[2] = fm * nz;
}

/* qdd[3] from q, qd under the held torque and the contact force (Puma3Arm._solve). */
static void accel(const model_t *m, double q1, double q2, double q3, double qd1, double qd2,
                  double qd3, double *qdd)
{
    const double *a = m->a;
    double s2 = sin(q2), c2 = cos(q2);
    double s23 = sin(q2 + q3), c23 = cos(q2 + q3);
    double c1 = cos(q1), s1 = sin(q1);
    double u = a[A_A3] * c23 + a[A_D4] * s23;
    double w = a[A_D4] * c23 - a[A_A3] * s23;
    double rho = a[A_A2] * c2 + u;
    double zeta = w - a[A_A2] * s2;
    double f[3];
    contact_force(m, c1 * rho - s1 * a[A_D23], s1 * rho + c1 * a[A_D23], zeta, f);
    double fx = f[0], fy = f[1], fz = f[2];
    double s3 = sin(q3), c3 = cos(q3);

    /* _mcg_trig */
    double ex = a[A_EX], ey = a[A_EY], m2 = a[A_M2], m3 = a[A_M3];
    double rho2 = a[A_CX2] * c2 - a[A_CY2] * s2;
    double zeta2 = -(a[A_CX2] * s2 + a[A_CY2] * c2);
    double ixx = a[A_I2XX], iyy = a[A_I2YY], ixy = a[A_I2XY], ixz = a[A_I2XZ], iyz = a[A_I2YZ];
    double k2 = ixx * s2 * s2 + 2.0 * ixy * s2 * c2 + iyy * c2 * c2;
    double k2p = 2.0 * (ixx - iyy) * s2 * c2 + 2.0 * ixy * (c2 * c2 - s2 * s2);
    double l2 = -(ixz * s2 + iyz * c2);
    double l2p = iyz * s2 - ixz * c2;
    double u3 = ex * c23 - ey * s23;
    double w3 = -(ex * s23 + ey * c23);
    double rho3 = a[A_A2] * c2 + u3;
    double zeta3 = w3 - a[A_A2] * s2;
    ixx = a[A_I3XX];
    iyy = a[A_I3YY];
    ixy = a[A_I3XY];
    ixz = a[A_I3XZ];
    iyz = a[A_I3YZ];
    double k3 = ixx * s23 * s23 + 2.0 * ixy * s23 * c23 + iyy * c23 * c23;
    double k3p = 2.0 * (ixx - iyy) * s23 * c23 + 2.0 * ixy * (c23 * c23 - s23 * s23);
    double l3 = -(ixz * s23 + iyz * c23);
    double l3p = iyz * s23 - ixz * c23;
    double cos_e = ex * c3 - ey * s3;
    double sin_e = ex * s3 + ey * c3;
    double m3h3 = a[A_M3H3];

    double m11 = a[A_M11C] + m2 * rho2 * rho2 + k2 + m3 * rho3 * rho3 + k3;
    double m12 = -a[A_M2H2] * zeta2 + l2 - m3h3 * zeta3 + l3;
    double m13 = -m3h3 * w3 + l3;
    double m22 = a[A_M22C] + 2.0 * a[A_M3A2] * cos_e;
    double m23 = a[A_M23C] + a[A_M3A2] * cos_e;
    double m33 = a[A_M33C];

    double p = m3h3 * u3 + l3p;
    double d11 = 2.0 * (m2 * rho2 * zeta2 + m3 * rho3 * zeta3) + k2p + k3p;
    double d12 = a[A_M2H2] * rho2 + l2p + m3h3 * rho3 + l3p;
    double e11 = 2.0 * m3 * rho3 * w3 + k3p;
    double qq = -a[A_M3A2] * sin_e;

    double md11 = qd2 * d11 + qd3 * e11;
    double md12 = qd2 * d12 + qd3 * p;
    double md13 = (qd2 + qd3) * p;
    double md22 = 2.0 * qq * qd3;
    double md23 = qq * qd3;
    double q11 = qd1 * qd1;
    double quad2 = d11 * q11 + 2.0 * qd1 * (d12 * qd2 + p * qd3);
    double quad3 = e11 * q11 + 2.0 * p * qd1 * (qd2 + qd3) + 2.0 * qq * qd2 * (qd2 + qd3);
    double cq1 = md11 * qd1 + md12 * qd2 + md13 * qd3;
    double cq2 = md12 * qd1 + md22 * qd2 + md23 * qd3 - 0.5 * quad2;
    double cq3 = md13 * qd1 + md23 * qd2 - 0.5 * quad3;
    double g2 = -(a[A_GM2] * rho2 + a[A_GM3] * rho3);
    double g3 = -a[A_GM3] * u3;

    /* _solve */
    double b1 = m->t1 - cq1 - a[A_FV1] * qd1 - a[A_FC1] * sign_of(qd1);
    double b2 = m->t2 - cq2 - g2 - a[A_FV2] * qd2 - a[A_FC2] * sign_of(qd2);
    double b3 = m->t3 - cq3 - g3 - a[A_FV3] * qd3 - a[A_FC3] * sign_of(qd3);
    if (fx != 0.0 || fy != 0.0 || fz != 0.0) {
        double fl1 = c1 * fx + s1 * fy;
        double fl2 = c1 * fy - s1 * fx;
        b1 -= rho * fl2 - a[A_D23] * fl1;
        b2 -= zeta * fl1 - rho * fz;
        b3 -= w * fl1 - u * fz;
    }
    double l11 = sqrt(m11);
    double l21 = m12 / l11;
    double l31 = m13 / l11;
    double l22 = sqrt(m22 - l21 * l21);
    double l32 = (m23 - l31 * l21) / l22;
    double l33 = sqrt(m33 - l31 * l31 - l32 * l32);
    double y1 = b1 / l11;
    double y2 = (b2 - l21 * y1) / l22;
    double y3 = (b3 - l31 * y1 - l32 * y2) / l33;
    double x3 = y3 / l33;
    double x2 = (y2 - l32 * x3) / l22;
    double x1 = (y1 - l21 * x2 - l31 * x3) / l11;
    qdd[0] = x1;
    qdd[1] = x2;
    qdd[2] = x3;
}

/* Advance state = (q1, q2, q3, qd1, qd2, qd3) by n steps of h with the torque (t1, t2, t3)
 * held and the stiffness ke; rk4 != 0 for RK4, else semi-implicit Euler.
 * Returns 0 when the new state is finite, 1 otherwise (the state is written either way). */
int pfr_advance(const double *arm, int surface_kind, const double *surface, int unilateral,
                int rk4, double h, long n, double ke, double *state, double t1, double t2,
                double t3)
{
    model_t m = {arm, surface_kind, surface, unilateral, ke, t1, t2, t3};
    double q1 = state[0], q2 = state[1], q3 = state[2];
    double v1 = state[3], v2 = state[4], v3 = state[5];
    double k1[3], k2[3], k3[3], k4[3];
    if (rk4) {
        double h2 = 0.5 * h, h6 = h / 6.0;
        for (long i = 0; i < n; ++i) {
            accel(&m, q1, q2, q3, v1, v2, v3, k1);
            double p1 = q1 + h2 * v1, p2 = q2 + h2 * v2, p3 = q3 + h2 * v3;
            double u1 = v1 + h2 * k1[0], u2 = v2 + h2 * k1[1], u3 = v3 + h2 * k1[2];
            accel(&m, p1, p2, p3, u1, u2, u3, k2);
            double r1 = q1 + h2 * u1, r2 = q2 + h2 * u2, r3 = q3 + h2 * u3;
            double w1 = v1 + h2 * k2[0], w2 = v2 + h2 * k2[1], w3 = v3 + h2 * k2[2];
            accel(&m, r1, r2, r3, w1, w2, w3, k3);
            double s1 = q1 + h * w1, s2 = q2 + h * w2, s3 = q3 + h * w3;
            double z1 = v1 + h * k3[0], z2 = v2 + h * k3[1], z3 = v3 + h * k3[2];
            accel(&m, s1, s2, s3, z1, z2, z3, k4);
            q1 += h6 * (v1 + 2.0 * u1 + 2.0 * w1 + z1);
            q2 += h6 * (v2 + 2.0 * u2 + 2.0 * w2 + z2);
            q3 += h6 * (v3 + 2.0 * u3 + 2.0 * w3 + z3);
            v1 += h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]);
            v2 += h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]);
            v3 += h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]);
        }
    } else {
        for (long i = 0; i < n; ++i) {
            accel(&m, q1, q2, q3, v1, v2, v3, k1);
            v1 = v1 + h * k1[0];
            v2 = v2 + h * k1[1];
            v3 = v3 + h * k1[2];
            q1 = q1 + h * v1;
            q2 = q2 + h * v2;
            q3 = q3 + h * v3;
        }
    }
    state[0] = q1;
    state[1] = q2;
    state[2] = q3;
    state[3] = v1;
    state[4] = v2;
    state[5] = v3;
    return (isfinite(q1) && isfinite(q2) && isfinite(q3) && isfinite(v1) && isfinite(v2)
            && isfinite(v3)) ? 0 : 1;
}
