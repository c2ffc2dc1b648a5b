/* One control period of a URDF agent's physics steps, compiled: the sign or continuous law, the
 * saturation, the disturbance, the joint friction and the articulated-body algorithm (ABA) of a
 * kinematic tree of revolute and prismatic joints, then semi-implicit Euler.
 *
 * The law, saturation, disturbance, friction and integration are the same floating-point
 * operations in the same order as el_core.follower.urdf_substeps (so built with
 * -ffp-contract=off: no fused multiply-add). ABA is Featherstone's, in spatial vectors
 * [linear; angular] as pinocchio writes them; it agrees with pinocchio's aba to rounding
 * (tests/test_native_physics.py), not bit for bit.
 *
 * Layouts (all double), n joints, joint j's parent before j:
 *   chain  = [n, gravity_x, gravity_y, gravity_z, then per joint CHAIN_STRIDE values:
 *             parent (-1: the base), kind (0 revolute, 1 prismatic), axis[3],
 *             placement rotation[9] (row-major, parent <- joint), placement translation[3],
 *             mass, centre of mass[3], rotational inertia about it[9], armature]
 *   law    = [mu, eta, beta, epsilon, signed, clipped, friction, then per joint LAW_STRIDE values:
 *             amplitude, frequency, phase, limit, viscous, coulomb]
 *   io     = [q[n], dq[n], r_hat[n], v_hat[n], target[n], applied[n], commanded[n], weight_sum]
 * q, dq are advanced in place; applied and commanded receive the sums over the steps: each
 * control period of ``hold`` steps adds hold times its torque. The law is computed at every
 * ``hold``-th step and its torque held in between (a controller's period).
 */
#include <math.h>

#define CHAIN_HEADER 4
#define CHAIN_STRIDE 31
#define LAW_HEADER 7
#define LAW_STRIDE 6
#define MAX_JOINTS 64

enum { PARENT, KIND, AXIS, ROT = AXIS + 3, POS = ROT + 9, MASS = POS + 3, COM, INERTIA = COM + 3,
       ARMATURE = INERTIA + 9 };

typedef struct {
    double R[9], p[3];      /* parent <- joint i at the current q */
    double v[6], c[6];      /* spatial velocity, velocity-product acceleration */
    double IA[36], pA[6];   /* articulated inertia and bias force */
    double U[6], D, u;      /* IA S, S^T IA S + armature, tau - S^T pA */
    double a[6];
} Body;

static void cross3(const double *a, const double *b, double *out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static void rot_t(const double *R, const double *x, double *out) { /* R^T x */
    for (int i = 0; i < 3; ++i) out[i] = R[i] * x[0] + R[3 + i] * x[1] + R[6 + i] * x[2];
}

static void rot(const double *R, const double *x, double *out) { /* R x */
    for (int i = 0; i < 3; ++i) out[i] = R[3 * i] * x[0] + R[3 * i + 1] * x[1] + R[3 * i + 2] * x[2];
}

/* The joint's placement at q: the fixed placement composed with the joint's own motion. */
static void joint_transform(const double *jm, double q, Body *b) {
    const double *a = jm + AXIS, *R0 = jm + ROT, *p0 = jm + POS;
    if (jm[KIND] == 0.0) {
        double c = cos(q), s = sin(q), k = 1.0 - c, Rj[9];
        Rj[0] = c + k * a[0] * a[0];        Rj[1] = k * a[0] * a[1] - s * a[2]; Rj[2] = k * a[0] * a[2] + s * a[1];
        Rj[3] = k * a[1] * a[0] + s * a[2]; Rj[4] = c + k * a[1] * a[1];        Rj[5] = k * a[1] * a[2] - s * a[0];
        Rj[6] = k * a[2] * a[0] - s * a[1]; Rj[7] = k * a[2] * a[1] + s * a[0]; Rj[8] = c + k * a[2] * a[2];
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j)
                b->R[3 * i + j] = R0[3 * i] * Rj[j] + R0[3 * i + 1] * Rj[3 + j] + R0[3 * i + 2] * Rj[6 + j];
        for (int i = 0; i < 3; ++i) b->p[i] = p0[i];
    } else {
        double d[3] = {a[0] * q, a[1] * q, a[2] * q}, Rd[3];
        rot(R0, d, Rd);
        for (int i = 0; i < 9; ++i) b->R[i] = R0[i];
        for (int i = 0; i < 3; ++i) b->p[i] = p0[i] + Rd[i];
    }
}

/* A motion [v; w] of the parent's frame seen in the child's: w' = R^T w, v' = R^T (v - p x w). */
static void motion_to_child(const Body *b, const double *m, double *out) {
    double pxw[3], d[3];
    cross3(b->p, m + 3, pxw);
    for (int i = 0; i < 3; ++i) d[i] = m[i] - pxw[i];
    rot_t(b->R, d, out);
    rot_t(b->R, m + 3, out + 3);
}

/* A force [f; n] of the child's frame seen in the parent's: f' = R f, n' = R n + p x f'. */
static void force_to_parent(const Body *b, const double *f, double *out) {
    double pxf[3];
    rot(b->R, f, out);
    rot(b->R, f + 3, out + 3);
    cross3(b->p, out, pxf);
    for (int i = 0; i < 3; ++i) out[3 + i] += pxf[i];
}

/* The body's spatial inertia about its frame's origin, [[m 1, -m [c]], [m [c], I_c - m [c][c]]]. */
static void body_inertia(const double *jm, double *I) {
    double m = jm[MASS];
    const double *c = jm + COM, *Ic = jm + INERTIA;
    double cx[9] = {0.0, -c[2], c[1], c[2], 0.0, -c[0], -c[1], c[0], 0.0};
    for (int i = 0; i < 36; ++i) I[i] = 0.0;
    for (int i = 0; i < 3; ++i) {
        I[6 * i + i] = m;
        for (int j = 0; j < 3; ++j) {
            double cc = 0.0;
            for (int k = 0; k < 3; ++k) cc += cx[3 * i + k] * cx[3 * k + j];
            I[6 * i + j + 3] = -m * cx[3 * i + j];
            I[6 * (i + 3) + j] = m * cx[3 * i + j];
            I[6 * (i + 3) + j + 3] = Ic[3 * i + j] - m * cc;
        }
    }
}

static void mat6_vec(const double *A, const double *x, double *out) {
    for (int i = 0; i < 6; ++i) {
        double s = 0.0;
        for (int j = 0; j < 6; ++j) s += A[6 * i + j] * x[j];
        out[i] = s;
    }
}

/* The motion subspace S of joint jm, [0; axis] (revolute) or [axis; 0] (prismatic). */
static void subspace(const double *jm, double *S) {
    int off = jm[KIND] == 0.0 ? 3 : 0;
    for (int i = 0; i < 6; ++i) S[i] = 0.0;
    for (int i = 0; i < 3; ++i) S[off + i] = jm[AXIS + i];
}

static double dot6(const double *a, const double *b) {
    double s = 0.0;
    for (int i = 0; i < 6; ++i) s += a[i] * b[i];
    return s;
}

/* Ia seen from the parent: X^T Ia X for X = [[R^T, -R^T [p]], [0, R^T]], by 3x3 blocks. With
 * Ia = [[A, B], [B^T, C]] turned into the parent's axes (A' = R A R^T, ...), it is
 * [[A', B' - A'[p]], [[p]A' + B'^T, C' + [p]B' - B'^T[p] - [p]A'[p]]]. */
static void inertia_to_parent(const Body *b, const double *Ia, double *out) {
    double blk[3][9], rot[3][9], tmp[9], px[9] = {0.0, -b->p[2], b->p[1], b->p[2], 0.0, -b->p[0], -b->p[1], b->p[0], 0.0};
    const double *R = b->R;
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) {
            blk[0][3 * i + j] = Ia[6 * i + j];
            blk[1][3 * i + j] = Ia[6 * i + j + 3];
            blk[2][3 * i + j] = Ia[6 * (i + 3) + j + 3];
        }
    for (int m = 0; m < 3; ++m) { /* R M R^T */
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j)
                tmp[3 * i + j] = blk[m][3 * i] * R[3 * j] + blk[m][3 * i + 1] * R[3 * j + 1] + blk[m][3 * i + 2] * R[3 * j + 2];
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j)
                rot[m][3 * i + j] = R[3 * i] * tmp[j] + R[3 * i + 1] * tmp[3 + j] + R[3 * i + 2] * tmp[6 + j];
    }
    const double *A = rot[0], *B = rot[1], *C = rot[2];
    double Ap[9], pA[9], pB[9], Btp[9], pAp[9]; /* A[p], [p]A, [p]B, B^T[p], [p]A[p] */
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) {
            double s1 = 0.0, s2 = 0.0, s3 = 0.0, s4 = 0.0;
            for (int k = 0; k < 3; ++k) {
                s1 += A[3 * i + k] * px[3 * k + j];
                s2 += px[3 * i + k] * A[3 * k + j];
                s3 += px[3 * i + k] * B[3 * k + j];
                s4 += B[3 * k + i] * px[3 * k + j];
            }
            Ap[3 * i + j] = s1; pA[3 * i + j] = s2; pB[3 * i + j] = s3; Btp[3 * i + j] = s4;
        }
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) {
            double s = 0.0;
            for (int k = 0; k < 3; ++k) s += pA[3 * i + k] * px[3 * k + j];
            pAp[3 * i + j] = s;
        }
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) {
            out[6 * i + j] = A[3 * i + j];
            out[6 * i + j + 3] = B[3 * i + j] - Ap[3 * i + j];
            out[6 * (i + 3) + j] = pA[3 * i + j] + B[3 * j + i];
            out[6 * (i + 3) + j + 3] = C[3 * i + j] + pB[3 * i + j] - Btp[3 * i + j] - pAp[3 * i + j];
        }
}

/* Featherstone's ABA: ddq of M ddq = tau - C dq - g, the bodies' spatial inertias given. */
static void aba(const double *chain, const double *inertias, const double *q, const double *dq, const double *tau,
                double *ddq) {
    int n = (int)chain[0];
    Body bodies[MAX_JOINTS];
    double S[6], vJ[6], Xv[6], T[36], Ia[36], Iv[6], pa[6], t6[6];
    for (int i = 0; i < n; ++i) { /* velocities, bias terms */
        const double *jm = chain + CHAIN_HEADER + CHAIN_STRIDE * i;
        Body *b = &bodies[i];
        int parent = (int)jm[PARENT];
        joint_transform(jm, q[i], b);
        subspace(jm, S);
        for (int k = 0; k < 6; ++k) vJ[k] = S[k] * dq[i];
        if (parent >= 0) motion_to_child(b, bodies[parent].v, Xv);
        else for (int k = 0; k < 6; ++k) Xv[k] = 0.0;
        for (int k = 0; k < 6; ++k) b->v[k] = Xv[k] + vJ[k];
        cross3(b->v + 3, vJ, b->c);              /* v x vJ: [w x vJ_lin + v_lin x vJ_ang; w x vJ_ang] */
        cross3(b->v, vJ + 3, t6);
        for (int k = 0; k < 3; ++k) b->c[k] += t6[k];
        cross3(b->v + 3, vJ + 3, b->c + 3);
        for (int k = 0; k < 36; ++k) b->IA[k] = inertias[36 * i + k];
        mat6_vec(b->IA, b->v, Iv);                /* pA = v x* (I v): [w x f; w x n + v_lin x f] */
        cross3(b->v + 3, Iv, b->pA);
        cross3(b->v + 3, Iv + 3, b->pA + 3);
        cross3(b->v, Iv, t6);
        for (int k = 0; k < 3; ++k) b->pA[3 + k] += t6[k];
    }
    for (int i = n - 1; i >= 0; --i) { /* articulated inertias, tip to base */
        const double *jm = chain + CHAIN_HEADER + CHAIN_STRIDE * i;
        Body *b = &bodies[i];
        int parent = (int)jm[PARENT];
        subspace(jm, S);
        mat6_vec(b->IA, S, b->U);
        b->D = dot6(S, b->U) + jm[ARMATURE];
        b->u = tau[i] - dot6(S, b->pA);
        if (parent < 0) continue;
        Body *pb = &bodies[parent];
        double Dinv = 1.0 / b->D, UD[6];
        for (int k = 0; k < 6; ++k) UD[k] = b->U[k] * Dinv;
        for (int r = 0; r < 6; ++r)
            for (int c = 0; c < 6; ++c) Ia[6 * r + c] = b->IA[6 * r + c] - UD[r] * b->U[c];
        mat6_vec(Ia, b->c, pa);
        for (int k = 0; k < 6; ++k) pa[k] += b->pA[k] + UD[k] * b->u;
        inertia_to_parent(b, Ia, T);
        for (int k = 0; k < 36; ++k) pb->IA[k] += T[k];
        force_to_parent(b, pa, t6);
        for (int k = 0; k < 6; ++k) pb->pA[k] += t6[k];
    }
    double base[6] = {-chain[1], -chain[2], -chain[3], 0.0, 0.0, 0.0};
    for (int i = 0; i < n; ++i) { /* accelerations, base to tip */
        const double *jm = chain + CHAIN_HEADER + CHAIN_STRIDE * i;
        Body *b = &bodies[i];
        int parent = (int)jm[PARENT];
        motion_to_child(b, parent >= 0 ? bodies[parent].a : base, b->a);
        for (int k = 0; k < 6; ++k) b->a[k] += b->c[k];
        subspace(jm, S);
        ddq[i] = (b->u - dot6(b->U, b->a)) / b->D;
        for (int k = 0; k < 6; ++k) b->a[k] += S[k] * ddq[i];
    }
}

static void body_inertias(const double *chain, double *inertias) {
    for (int i = 0; i < (int)chain[0]; ++i) body_inertia(chain + CHAIN_HEADER + CHAIN_STRIDE * i, inertias + 36 * i);
}

int el_urdf_aba(const double *chain, const double *q, const double *dq, const double *tau, double *ddq) {
    int n = (int)chain[0];
    if (n < 1 || n > MAX_JOINTS) return -1;
    double inertias[36 * MAX_JOINTS];
    body_inertias(chain, inertias);
    aba(chain, inertias, q, dq, tau, ddq);
    return 0;
}

static double sgn(double x) { return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : 0.0); }

/* ``steps`` physics steps from step ``s0`` of the period starting at t_k under the torque ``tau``,
 * held: saturated (u), less the disturbance and the friction, then ABA and semi-implicit Euler. */
static void held_steps(const double *chain, const double *inertias, const double *law, double *q, double *dq,
                       const double *tau, double *u, double t_k, double dt, int s0, int steps) {
    int n = (int)chain[0], clipped = law[5] != 0.0, friction = law[6] != 0.0;
    const double *per = law + LAW_HEADER;
    double net[MAX_JOINTS], ddq[MAX_JOINTS];
    for (int k = 0; k < n; ++k) {
        double c = tau[k], lim = per[LAW_STRIDE * k + 3];
        u[k] = clipped ? ((-lim <= c && c <= lim) ? c : (c > lim ? lim : -lim)) : c;
    }
    for (int s = s0; s < s0 + steps; ++s) {
        double t = t_k + (double)s * dt;
        for (int k = 0; k < n; ++k) {
            const double *pk = per + LAW_STRIDE * k;
            double f = u[k] - pk[0] * sin(pk[1] * t + pk[2]);
            if (friction) f = f - (pk[4] * dq[k] + pk[5] * sgn(dq[k]));
            net[k] = f;
        }
        aba(chain, inertias, q, dq, net, ddq);
        for (int k = 0; k < n; ++k) {
            double vk = dq[k] + dt * ddq[k];
            dq[k] = vk;
            q[k] = q[k] + dt * vk;
        }
    }
}

/* The law of the paper (sign or continuous) at the current q, dq. */
static void law_torque(int n, const double *law, const double *q, const double *dq, const double *r,
                       const double *v, const double *target, double w, double *tau) {
    double mu = law[0], eta = law[1], beta = law[2], epsilon = law[3], sliding[MAX_JOINTS], scale = 0.0;
    int signed_law = law[4] != 0.0;
    if (!signed_law) {
        double sum = 0.0;
        for (int k = 0; k < n; ++k) {
            sliding[k] = (q[k] - r[k]) + mu * (dq[k] - v[k]);
            sum = sum + sliding[k] * sliding[k];
        }
        scale = 1.0 / (sqrt(sum) + epsilon);
    }
    for (int k = 0; k < n; ++k) {
        if (signed_law) {
            double x = (q[k] - r[k]) + mu * (dq[k] - v[k]);
            tau[k] = (-eta) * (w * (q[k] + mu * dq[k]) - target[k]) - beta * sgn(x);
        } else {
            tau[k] = (-eta) * (w * (q[k] + mu * dq[k]) - target[k]) - beta * (sliding[k] * scale);
        }
    }
}

int el_urdf_period(const double *chain, const double *law, double *io, double t_k, double dt, int substeps,
                   int hold) {
    int n = (int)chain[0];
    if (n < 1 || n > MAX_JOINTS || hold < 1 || substeps % hold) return -1;
    double *q = io, *dq = io + n, *applied = io + 5 * n, *commanded = io + 6 * n;
    const double *r = io + 2 * n, *v = io + 3 * n, *target = io + 4 * n;
    double w = io[7 * n], held = (double)hold;
    double tau[MAX_JOINTS], u[MAX_JOINTS], inertias[36 * MAX_JOINTS];
    body_inertias(chain, inertias);
    for (int k = 0; k < n; ++k) applied[k] = commanded[k] = 0.0;
    for (int s = 0; s < substeps; s += hold) {
        law_torque(n, law, q, dq, r, v, target, w, tau);
        held_steps(chain, inertias, law, q, dq, tau, u, t_k, dt, s, hold);
        for (int k = 0; k < n; ++k) {
            applied[k] = applied[k] + held * u[k];
            commanded[k] = commanded[k] + held * tau[k];
        }
    }
    return 0;
}

/* A plant outside the controller: io = [q[n], dq[n], tau[n], applied[n]]; ``steps`` physics steps
 * from step s0 of the period at t_k under tau held; applied receives the saturated torque. */
int el_urdf_held(const double *chain, const double *law, double *io, double t_k, double dt, int s0, int steps) {
    int n = (int)chain[0];
    if (n < 1 || n > MAX_JOINTS || steps < 1 || s0 < 0) return -1;
    double inertias[36 * MAX_JOINTS];
    body_inertias(chain, inertias);
    held_steps(chain, inertias, law, io, io + n, io + 2 * n, io + 3 * n, t_k, dt, s0, steps);
    return 0;
}
