/* Reference identification Jacobian in C for bench_kinematics.py: per pose the (6, nc) rows
 * (dp, dphi) of the requested parameter columns, written pose-major into out (N, 6, nc), the
 * same quantity as kincal's identification_jacobian (checked against it to 1e-12).
 *
 * The chain is fk_reference.c's (paper eq. 8): frame 0 = T_base_0, frame i = frame i-1 A_i(q_i),
 * A_i = Rz(phi_i) Tz(dz_i) Tx(a_i) K_i. Every column is (v, w) with an axis u = R_f c (c: weights
 * of the three axes of frame f) and weights (wa, wb, wc): v = wa (u x (p_tool - o_fo)) + wb u,
 * w = wc u, with o_fo the origin of frame fo and p_tool = frame n's point Tt[:3, 3] (the column
 * plan: c_reference.py builds it from the robot, see jacobian_plan there).
 *
 * Layout: 8 poses at a time, one pose per lane of a vector of 8 doubles (GCC vector extensions:
 * one AVX-512 register with -march=native on an AVX-512 machine, two AVX2 halves elsewhere), so
 * the block width is a compile-time constant and every loop over poses is one vector operation:
 * the sines and cosines (kincal's branch-free Cody-Waite + Taylor sincos; lanes with |phi| >= 1e5
 * or not finite: libm), the chain (the n + 1 frames in a small stack array, in L1), the tool
 * point, the columns into the lanes G[6 nc] (9 KB for 24 columns, in L1), then 8 x 8 transposes
 * in registers into 8 neighbouring entries of one pose: one 64-byte line per store when out is
 * 64-byte aligned (the entries of a pose are 6 nc doubles, 1152 bytes = 18 lines for nc = 24).
 *
 * Entry points (same arguments; cols' plan as pf, po (frame of the axes, of the origin; int, nc)
 * and pw (c0, c1, c2, wa, wb, wc; double, 6 nc)):
 *   jac_lanes       the kernel;
 *   jac_lanes_nt    the same with non-temporal (streaming) stores (AVX-512 and a 64-byte
 *                   aligned out only; else the plain stores);
 *   jac_nostore     everything but the stores into out: the lanes are summed into one double
 *                   (written to out[0]) so that the compiler keeps the arithmetic;
 *   jac_frames      the sines, cosines, frames and tool point only (the same kind of sum);
 *   fill_lanes      the stores only: the kernel's store pattern of constant lines;
 *   fill_lanes_nt   the same with streaming stores;
 *   fk_lanes        forward kinematics (N, 4, 4) from the same frames code, for the same-run
 *                   ratio of the Jacobian to an FK written the same way. */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#define MAXJ 16
#define MAXC 64

typedef double v8d __attribute__((vector_size(64)));
typedef long long v8l __attribute__((vector_size(64)));
typedef double v8du __attribute__((vector_size(64), aligned(8))); /* for unaligned stores */

typedef struct {
    int n, nc;
    const double *theta, *d, *a, *Kr, *Tb, *Tt;
    const int *rev;
    const int *pf, *po;
    const double *pw;
} chain_t;

static inline v8d splat(double x) { return (v8d){x, x, x, x, x, x, x, x}; }

static inline v8d vselect(v8l mask, v8d a, v8d b) /* mask ? a : b, lane by lane */
{
    return (v8d)(((v8l)a & mask) | ((v8l)b & ~mask));
}

static inline v8d vfloor(v8d x)
{
#if defined(__AVX512F__)
    return (v8d)_mm512_roundscale_pd((__m512d)x, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
#else
    v8d r;
    for (int j = 0; j < 8; ++j)
        r[j] = floor(x[j]);
    return r;
#endif
}

/* kincal's _sincos_lanes: valid for |x| < 1e5 */
static inline void sincos8(v8d x, v8d *sn, v8d *cs)
{
    const double S1 = -1.0 / 6, S2 = 1.0 / 120, S3 = -1.0 / 5040, S4 = 1.0 / 362880,
                 S5 = -1.0 / 39916800, S6 = 1.0 / 6227020800, S7 = -1.0 / 1307674368000;
    const double C1 = -1.0 / 2, C2 = 1.0 / 24, C3 = -1.0 / 720, C4 = 1.0 / 40320,
                 C5 = -1.0 / 3628800, C6 = 1.0 / 479001600, C7 = -1.0 / 87178291200,
                 C8 = 1.0 / 20922789888000;
    const v8d fn = vfloor(x * 0.6366197723675814 + 0.5);
    const v8d r = (x - fn * 1.5707963267341256) - fn * 6.077100506506192e-11;
    const v8d z = r * r;
    const v8d s = r + r * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * (S6 + z * S7))))));
    const v8d c = 1.0 + z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * (C6 + z * (C7 + z * C8)))))));
    const v8d fq = fn - 4.0 * vfloor(fn * 0.25);
    const v8l odd = (fq == 1.0) | (fq == 3.0);
    const v8d ss = vselect(odd, c, s), cc = vselect(odd, s, c);
    *sn = vselect(fq >= 2.0, -ss, ss);
    *cs = vselect((fq == 1.0) | (fq == 2.0), -cc, cc);
}

/* The n + 1 frames (rows 0-2 of each, F[i][r]) and the tool point PE of 8 poses whose joint
 * values are q8[j * n + i] (pose j, joint i). */
static inline void frames8(const chain_t *k, const double *q8, v8d F[][12], v8d PE[3])
{
    const int n = k->n;
    for (int r = 0; r < 12; ++r)
        F[0][r] = splat(k->Tb[r]);
    for (int i = 0; i < n; ++i) {
        v8d x;
        for (int j = 0; j < 8; ++j)
            x[j] = q8[j * n + i];
        const double w = k->rev[i] ? 1.0 : 0.0;
        const v8d phi = k->theta[i] + w * x, tz = k->d[i] + (1.0 - w) * x;
        v8d si, ci;
        sincos8(phi, &si, &ci);
        const v8l ok = ((v8d)((v8l)phi & 0x7fffffffffffffffLL) < 1e5);
        if (!__builtin_expect(ok[0] & ok[1] & ok[2] & ok[3] & ok[4] & ok[5] & ok[6] & ok[7], 1))
            for (int j = 0; j < 8; ++j)
                if (!ok[j]) {
                    si[j] = sin(phi[j]);
                    ci[j] = cos(phi[j]);
                }
        const double *K = k->Kr + 9 * i;
        const v8d a00 = ci * K[0] - si * K[3], a01 = ci * K[1] - si * K[4], a02 = ci * K[2] - si * K[5];
        const v8d a10 = si * K[0] + ci * K[3], a11 = si * K[1] + ci * K[4], a12 = si * K[2] + ci * K[5];
        const double a20 = K[6], a21 = K[7], a22 = K[8];
        const v8d tx = k->a[i] * ci, ty = k->a[i] * si;
        const v8d *X = F[i];
        v8d *Y = F[i + 1];
        for (int row = 0; row < 3; ++row) {
            const v8d r0 = X[4 * row], r1 = X[4 * row + 1], r2 = X[4 * row + 2];
            Y[4 * row + 3] = X[4 * row + 3] + r0 * tx + r1 * ty + r2 * tz;
            Y[4 * row] = r0 * a00 + r1 * a10 + r2 * a20;
            Y[4 * row + 1] = r0 * a01 + r1 * a11 + r2 * a21;
            Y[4 * row + 2] = r0 * a02 + r1 * a12 + r2 * a22;
        }
    }
    const v8d *R = F[n];
    const double *Tt = k->Tt;
    for (int row = 0; row < 3; ++row)
        PE[row] = R[4 * row + 3] + R[4 * row] * Tt[3] + R[4 * row + 1] * Tt[7] + R[4 * row + 2] * Tt[11];
}

/* The lanes G[r nc + jj] (row r of column jj, the output order) of 8 poses. */
static inline void columns8(const chain_t *k, v8d F[][12], const v8d PE[3], v8d *G)
{
    const int nc = k->nc;
    for (int jj = 0; jj < nc; ++jj) {
        const v8d *U = F[k->pf[jj]], *O = F[k->po[jj]];
        const double *w = k->pw + 6 * jj;
        const v8d u0 = w[0] * U[0] + w[1] * U[1] + w[2] * U[2];
        const v8d u1 = w[0] * U[4] + w[1] * U[5] + w[2] * U[6];
        const v8d u2 = w[0] * U[8] + w[1] * U[9] + w[2] * U[10];
        const v8d r0 = PE[0] - O[3], r1 = PE[1] - O[7], r2 = PE[2] - O[11];
        G[jj] = w[3] * (u1 * r2 - u2 * r1) + w[4] * u0;
        G[nc + jj] = w[3] * (u2 * r0 - u0 * r2) + w[4] * u1;
        G[2 * nc + jj] = w[3] * (u0 * r1 - u1 * r0) + w[4] * u2;
        G[3 * nc + jj] = w[5] * u0;
        G[4 * nc + jj] = w[5] * u1;
        G[5 * nc + jj] = w[5] * u2;
    }
}

/* t[j] = lane j of the 8 rows g[0..7] (an 8 x 8 transpose in 24 shuffles) */
static inline void transpose8(const v8d *g, v8d t[8])
{
    const v8l lo1 = {0, 8, 2, 10, 4, 12, 6, 14}, hi1 = {1, 9, 3, 11, 5, 13, 7, 15};
    const v8l lo2 = {0, 1, 8, 9, 4, 5, 12, 13}, hi2 = {2, 3, 10, 11, 6, 7, 14, 15};
    const v8l lo4 = {0, 1, 2, 3, 8, 9, 10, 11}, hi4 = {4, 5, 6, 7, 12, 13, 14, 15};
    v8d p[8], h[8];
    for (int i = 0; i < 8; i += 2) {
        p[i] = __builtin_shuffle(g[i], g[i + 1], lo1);     /* lanes 0 2 4 6 of rows i, i+1 */
        p[i + 1] = __builtin_shuffle(g[i], g[i + 1], hi1); /* lanes 1 3 5 7 */
    }
    for (int b = 0; b < 8; b += 4)
        for (int o = 0; o < 2; ++o) {
            h[b + o] = __builtin_shuffle(p[b + o], p[b + o + 2], lo2);
            h[b + o + 2] = __builtin_shuffle(p[b + o], p[b + o + 2], hi2);
        }
    /* h[b + s] holds lanes s, s + 4 of rows b .. b + 3 (s = 0..3: lane order 0, 1, 2, 3) */
    for (int s = 0; s < 4; ++s) {
        t[s] = __builtin_shuffle(h[s], h[s + 4], lo4);
        t[s + 4] = __builtin_shuffle(h[s], h[s + 4], hi4);
    }
}

enum { ST_PLAIN, ST_NT };

/* pose j's entries e0 .. e0 + 7 = t[j], at out + j E (8 poses) */
static inline void store8(double *o, ptrdiff_t E, const v8d t[8], int mode)
{
#if defined(__AVX512F__)
    if (mode == ST_NT) {
        for (int j = 0; j < 8; ++j)
            _mm512_stream_pd(o + j * E, (__m512d)t[j]);
        return;
    }
#endif
    (void)mode;
    for (int j = 0; j < 8; ++j)
        *(v8du *)(o + j * E) = t[j];
}

/* the lanes G (E rows) of poses k0 .. k0 + m (m <= 8) into out */
static inline void store_lanes(double *out, long k0, int m, int E, const v8d *G, int mode)
{
    double *o = out + k0 * E;
    const int E8 = E - E % 8;
    if (m == 8) {
        for (int e0 = 0; e0 < E8; e0 += 8) {
            v8d t[8];
            transpose8(G + e0, t);
            store8(o + e0, E, t, mode);
        }
        for (int e = E8; e < E; ++e)
            for (int j = 0; j < 8; ++j)
                o[(ptrdiff_t)j * E + e] = G[e][j];
    } else {
        for (int j = 0; j < m; ++j)
            for (int e = 0; e < E; ++e)
                o[(ptrdiff_t)j * E + e] = G[e][j];
    }
}

/* The lanes G of the 8 poses k0 .. k0 + 7 into out by streaming stores of whole aligned lines,
 * for any out that is 8-byte aligned: with E % 8 == 0 every pose's entries start at the same
 * offset a (in doubles) past a 64-byte line, so the lines of pose j start at its entries
 * 8 L - a. The line at -a holds the last a entries of pose j - 1 and the first 8 - a of pose j:
 * its window is those rows of G shifted one lane up (lane j takes pose j - 1's; lane 0 the
 * previous block's pose 7, kept in carry) followed by G's first rows. The very first line of
 * the output (before the first pose) is written by a masked plain store, the last a entries
 * of the last full block by the caller (flush_carry). */
#if defined(__AVX512F__)
static inline void store_lanes_nt(double *out, long k0, int E, const v8d *G, int a, v8d *carry,
                                  int first)
{
    double *o = out + k0 * E;
    if (a == 0) {
        for (int e0 = 0; e0 < E; e0 += 8) {
            v8d t[8];
            transpose8(G + e0, t);
            store8(o + e0, E, t, ST_NT);
        }
        return;
    }
    const v8l up = {7, 8, 9, 10, 11, 12, 13, 14};
    v8d w[8], t[8];
    for (int r = 0; r < a; ++r)
        w[r] = __builtin_shuffle(carry[r], G[E - a + r], up);
    for (int r = a; r < 8; ++r)
        w[r] = G[r - a];
    transpose8(w, t);
    if (first)
        _mm512_mask_storeu_pd(o - a, (__mmask8)(0xff << a), (__m512d)t[0]);
    else
        _mm512_stream_pd(o - a, (__m512d)t[0]);
    for (int j = 1; j < 8; ++j)
        _mm512_stream_pd(o + j * E - a, (__m512d)t[j]);
    for (int e0 = 8 - a; e0 + 8 <= E; e0 += 8) {
        transpose8(G + e0, t);
        store8(o + e0, E, t, ST_NT);
    }
    for (int r = 0; r < a; ++r)
        carry[r] = G[E - a + r];
}
#endif

/* the last a entries of pose k - 1 (lane 7 of carry) into out */
static inline void flush_carry(double *out, long k, int E, const v8d *carry, int a)
{
    for (int r = 0; r < a; ++r)
        out[k * E - a + r] = carry[r][7];
}

enum { DO_STORE, DO_STORE_NT, DO_SUM_COLUMNS, DO_SUM_FRAMES, DO_FILL, DO_FILL_NT, DO_FK };

/* the block's stores: streaming for the full blocks in ST_NT mode (*carried: the poses they
 * have written, whose last line is pending in carry), else plain */
static inline void store_block(double *out, long k0, int m, int E, const v8d *G, int mode, int a,
                               v8d *carry, long *carried)
{
#if defined(__AVX512F__)
    if (mode == ST_NT && m == 8) {
        store_lanes_nt(out, k0, E, G, a, carry, *carried == 0);
        *carried = k0 + 8;
        return;
    }
#endif
    if (*carried) {
        flush_carry(out, *carried, E, carry, a);
        *carried = 0;
    }
    store_lanes(out, k0, m, E, G, ST_PLAIN);
}

static inline __attribute__((always_inline)) void run(long N, const chain_t *k, const double *q, double *out, int what)
{
    const int n = k->n, E = what == DO_FK ? 16 : 6 * k->nc;
    v8d F[MAXJ + 1][12], PE[3], G[6 * MAXC];
    v8d acc = splat(0.0);
    double qpad[8 * MAXJ];
    v8d carry[8];
    long carried = 0; /* poses written so far by streaming stores (0: none yet) */
    int mode = ST_PLAIN, a = 0;
#if defined(__AVX512F__)
    if ((what == DO_STORE_NT || what == DO_FILL_NT) && (uintptr_t)out % 8 == 0 && E % 8 == 0) {
        mode = ST_NT;
        a = (int)((uintptr_t)out / 8 % 8);
    }
#endif
    if (what == DO_FILL || what == DO_FILL_NT)
        for (int e = 0; e < E; ++e)
            G[e] = splat((double)e);
    for (long k0 = 0; k0 < N; k0 += 8) {
        const int m = N - k0 < 8 ? (int)(N - k0) : 8;
        const double *q8 = q + k0 * n;
        if (m < 8) { /* the last poses, padded with copies of the last one */
            for (int j = 0; j < 8; ++j)
                memcpy(qpad + j * n, q + (k0 + (j < m ? j : m - 1)) * n, n * sizeof(double));
            q8 = qpad;
        }
        if (what == DO_FILL || what == DO_FILL_NT) {
            store_block(out, k0, m, E, G, mode, a, carry, &carried);
            continue;
        }
        frames8(k, q8, F, PE);
        if (what == DO_SUM_FRAMES) {
            acc += PE[0] + PE[1] + PE[2];
            continue;
        }
        if (what == DO_FK) {
            const v8d *R = F[n];
            const double *Tt = k->Tt;
            for (int row = 0; row < 3; ++row) {
                for (int col = 0; col < 3; ++col)
                    G[4 * row + col] = R[4 * row] * Tt[col] + R[4 * row + 1] * Tt[4 + col] + R[4 * row + 2] * Tt[8 + col];
                G[4 * row + 3] = PE[row];
            }
            G[12] = G[13] = G[14] = splat(0.0);
            G[15] = splat(1.0);
            store_lanes(out, k0, m, 16, G, ST_PLAIN);
            continue;
        }
        columns8(k, F, PE, G);
        if (what == DO_SUM_COLUMNS) {
            for (int e = 0; e < E; ++e)
                acc += G[e];
            continue;
        }
        store_block(out, k0, m, E, G, mode, a, carry, &carried);
    }
    if (carried)
        flush_carry(out, carried, E, carry, a);
#if defined(__AVX512F__)
    if (mode == ST_NT)
        _mm_sfence();
#endif
    if (what == DO_SUM_COLUMNS || what == DO_SUM_FRAMES)
        out[0] = acc[0] + acc[1] + acc[2] + acc[3] + acc[4] + acc[5] + acc[6] + acc[7];
}

#define ENTRY(name, what)                                                                     \
    void name(long N, int n, const double *q, const double *theta, const double *d,          \
              const double *a, const double *Kr, const int *rev, const double *Tb,           \
              const double *Tt, int nc, const int *pf, const int *po, const double *pw,      \
              double *out)                                                                    \
    {                                                                                         \
        const chain_t k = {n, nc, theta, d, a, Kr, Tb, Tt, rev, pf, po, pw};                 \
        run(N, &k, q, out, what);                                                             \
    }

ENTRY(jac_lanes, DO_STORE)
ENTRY(jac_lanes_nt, DO_STORE_NT)
ENTRY(jac_nostore, DO_SUM_COLUMNS)
ENTRY(jac_frames, DO_SUM_FRAMES)
ENTRY(fill_lanes, DO_FILL)
ENTRY(fill_lanes_nt, DO_FILL_NT)
ENTRY(fk_lanes, DO_FK)
