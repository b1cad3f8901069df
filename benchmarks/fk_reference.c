/* Reference forward kinematics in C for bench_kinematics.py: the same chain as kincal
 * (paper eq. 8), T = Tb A_1(q_1) ... A_n(q_n) Tt with A_i = Rz(phi_i) Tz(dz_i) Tx(a_i) K_i,
 * K_i = Rx(alpha_i) Ry(beta_i), phi_i = theta_i (+ q_i), dz_i = d_i (+ q_i).
 *
 * Compiled at bench time: gcc -O3 -march=native -ffast-math -fopenmp-simd -shared -fPIC
 * fk_reference.c -lmvec -lm. Two variants with the same chain code:
 *   fk_scalar      libm sin/cos per pose inside the link loop;
 *   fk_vectorised  per block of poses, all sin/cos of theta + q first in an `omp simd` loop
 *                  (glibc's libmvec vector sin/cos under -ffast-math), then the chain.
 * Arrays: q (N, n), theta/d/a (n), Kr (n, 3, 3), rev (n, 0/1), Tb/Tt (4, 4), out (N, 4, 4),
 * all C-contiguous, row-major. */
#include <math.h>
#include <stddef.h>

#define BLOCK 256
#define MAXJ 16

static inline void chain(int n, const double *s, const double *c, const double *dz,
                         ptrdiff_t stride, const double *a, const double *Kr,
                         const double *Tb, const double *Tt, double *o)
{
    double r00 = Tb[0], r01 = Tb[1], r02 = Tb[2], px = Tb[3];
    double r10 = Tb[4], r11 = Tb[5], r12 = Tb[6], py = Tb[7];
    double r20 = Tb[8], r21 = Tb[9], r22 = Tb[10], pz = Tb[11];
    for (int i = 0; i < n; ++i) {
        const double si = s[i * stride], ci = c[i * stride], tz = dz[i * stride];
        const double *K = Kr + 9 * i;
        const double a00 = ci * K[0] - si * K[3], a01 = ci * K[1] - si * K[4], a02 = ci * K[2] - si * K[5];
        const double a10 = si * K[0] + ci * K[3], a11 = si * K[1] + ci * K[4], a12 = si * K[2] + ci * K[5];
        const double a20 = K[6], a21 = K[7], a22 = K[8];
        const double tx = a[i] * ci, ty = a[i] * si;
        px += r00 * tx + r01 * ty + r02 * tz;
        py += r10 * tx + r11 * ty + r12 * tz;
        pz += r20 * tx + r21 * ty + r22 * tz;
        double b0 = r00 * a00 + r01 * a10 + r02 * a20;
        double b1 = r00 * a01 + r01 * a11 + r02 * a21;
        double b2 = r00 * a02 + r01 * a12 + r02 * a22;
        r00 = b0; r01 = b1; r02 = b2;
        b0 = r10 * a00 + r11 * a10 + r12 * a20;
        b1 = r10 * a01 + r11 * a11 + r12 * a21;
        b2 = r10 * a02 + r11 * a12 + r12 * a22;
        r10 = b0; r11 = b1; r12 = b2;
        b0 = r20 * a00 + r21 * a10 + r22 * a20;
        b1 = r20 * a01 + r21 * a11 + r22 * a21;
        b2 = r20 * a02 + r21 * a12 + r22 * a22;
        r20 = b0; r21 = b1; r22 = b2;
    }
    o[3] = px + r00 * Tt[3] + r01 * Tt[7] + r02 * Tt[11];
    o[7] = py + r10 * Tt[3] + r11 * Tt[7] + r12 * Tt[11];
    o[11] = pz + r20 * Tt[3] + r21 * Tt[7] + r22 * Tt[11];
    for (int j = 0; j < 3; ++j) {
        o[j] = r00 * Tt[j] + r01 * Tt[4 + j] + r02 * Tt[8 + j];
        o[4 + j] = r10 * Tt[j] + r11 * Tt[4 + j] + r12 * Tt[8 + j];
        o[8 + j] = r20 * Tt[j] + r21 * Tt[4 + j] + r22 * Tt[8 + j];
    }
    o[12] = 0.0; o[13] = 0.0; o[14] = 0.0; o[15] = 1.0;
}

void fk_scalar(long N, int n, const double *q, const double *theta, const double *d,
               const double *a, const double *Kr, const int *rev, const double *Tb,
               const double *Tt, double *out)
{
    double s[MAXJ], c[MAXJ], dz[MAXJ];
    for (long k = 0; k < N; ++k) {
        const double *qk = q + k * n;
        for (int i = 0; i < n; ++i) {
            const double phi = rev[i] ? theta[i] + qk[i] : theta[i];
            dz[i] = rev[i] ? d[i] : d[i] + qk[i];
            s[i] = sin(phi);
            c[i] = cos(phi);
        }
        chain(n, s, c, dz, 1, a, Kr, Tb, Tt, out + 16 * k);
    }
}

void fk_vectorised(long N, int n, const double *q, const double *theta, const double *d,
                   const double *a, const double *Kr, const int *rev, const double *Tb,
                   const double *Tt, double *out)
{
    /* joint-major blocks: s[i * BLOCK + j] for joint i, pose j of the block */
    static double s[MAXJ * BLOCK], c[MAXJ * BLOCK], dz[MAXJ * BLOCK];
    double wr[MAXJ], wp[MAXJ];
    for (int i = 0; i < n; ++i) {
        wr[i] = rev[i] ? 1.0 : 0.0;
        wp[i] = 1.0 - wr[i];
    }
    for (long k0 = 0; k0 < N; k0 += BLOCK) {
        const int B = (N - k0 < BLOCK) ? (int)(N - k0) : BLOCK;
        const double *qb = q + k0 * n;
        for (int i = 0; i < n; ++i) {
            const double th = theta[i], di = d[i], r = wr[i], p = wp[i];
            double *si = s + i * BLOCK, *ci = c + i * BLOCK, *dzi = dz + i * BLOCK;
#pragma omp simd
            for (int j = 0; j < B; ++j) {
                const double x = qb[j * n + i];
                si[j] = th + r * x; /* phi, replaced by its sine below */
                dzi[j] = di + p * x;
            }
            /* sin and cos in separate loops: GCC would otherwise fuse them into scalar sincos */
#pragma omp simd
            for (int j = 0; j < B; ++j)
                ci[j] = cos(si[j]);
#pragma omp simd
            for (int j = 0; j < B; ++j)
                si[j] = sin(si[j]);
        }
        for (int j = 0; j < B; ++j)
            chain(n, s + j, c + j, dz + j, BLOCK, a, Kr, Tb, Tt, out + 16 * (k0 + j));
    }
}
