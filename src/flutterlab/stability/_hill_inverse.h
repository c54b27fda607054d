/* The diagonal m x m blocks of the inverse of a small complex matrix (flutterlab.stability._hill_track.
 * diagonal_blocks_split): the Hill tracker's p'/p needs them at every evaluation (hill_tracking.HillTracker._logderiv).
 *
 * The algorithm and the arithmetic are those of the Cython kernel it replaces, operation by operation (the same bits):
 * PA = LU with |Re| + |Im| pivots, right-looking; L^-1 (unit lower) in the strict lower triangle, row by row from the
 * top; U^-1 in the upper triangle, row by row from the bottom; then (A^-1)[i, perm[r]] = sum_{q >= max(i, r)}
 * U^-1[i, q] L^-1[q, r].  About 2/3 n^3 complex multiply-adds, on the real and imaginary parts held apart so that the
 * inner loops run over contiguous doubles.  Written in C for its restrict-qualified row pointers: the compiler then
 * vectorises the row updates without testing at every row whether two rows overlap (in Cython it tested, and at the
 * rig's 17 rows, inner loops of 1 to 16, the tests cost as much as the arithmetic).
 *
 * A (n x n, row-major, complex), D (n / m blocks of m x m, row-major) out; ar, ai (n x n each), tr, ti (n each) and
 * perm (n) are work space.  Returns 0, or 1 when A is singular (a zero or NaN pivot).  A is not changed. */

#ifndef FLUTTERLAB_HILL_INVERSE_H
#define FLUTTERLAB_HILL_INVERSE_H

#include <complex.h>
#include <math.h>

/* GCC on x86-64 Linux: an AVX2 clone of the kernel beside the baseline one, chosen at load time by the CPU (ifunc).
 * AVX2 without FMA (which it does not imply): the same operations, so the same bits, on 4-double vectors; measured
 * under callgrind on the rig's p'/p, 80.3 -> 66.9 k instructions an evaluation.  Elsewhere the baseline alone. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define FL_CLONES __attribute__((target_clones("avx2", "default")))
#define FL_INLINE __attribute__((always_inline))
#else
#define FL_CLONES
#define FL_INLINE
#endif

static inline void fl_reciprocal(double xr, double xi, double *yr, double *yi)
{
    /* 1 / (xr + i xi) by Smith's algorithm (no overflow of xr^2 + xi^2) */
    double r, den;
    if (fabs(xr) >= fabs(xi)) {
        r = xi / xr;
        den = xr + xi * r;
        *yr = 1.0 / den;
        *yi = -r / den;
    } else {
        r = xr / xi;
        den = xi + xr * r;
        *yr = r / den;
        *yi = -1.0 / den;
    }
}

/* row -= l * pivot row over [lo, n): the LU's update, and the triangular inverses' */
static inline FL_INLINE void fl_row_update(double *restrict xr, double *restrict xi, const double *restrict pr,
                                 const double *restrict pi, double lr, double li, int lo, int n)
{
    for (int j = lo; j < n; j++) {
        xr[j] -= lr * pr[j] - li * pi[j];
        xi[j] -= lr * pi[j] + li * pr[j];
    }
}

FL_CLONES
static int fl_diagonal_blocks_split(const double complex *A, int n, int m, double complex *D, double *ar, double *ai,
                                    double *tr, double *ti, int *perm)
{
    int i, j, k, q, r, a, b, c0, p, lo;
    double best, v, lr, li, xr, xi, ivr, ivi, sr, si;
    for (i = 0; i < n * n; i++) {
        ar[i] = creal(A[i]);
        ai[i] = cimag(A[i]);
    }
    for (r = 0; r < n; r++)
        perm[r] = r;
    /* LU, right-looking: row i -= l_ik row k (contiguous in j) */
    for (k = 0; k < n; k++) {
        p = k;
        best = fabs(ar[k * n + k]) + fabs(ai[k * n + k]);
        for (i = k + 1; i < n; i++) {
            v = fabs(ar[i * n + k]) + fabs(ai[i * n + k]);
            if (v > best) {
                best = v;
                p = i;
            }
        }
        if (!(best > 0.0))
            return 1;
        if (p != k) {
            for (j = 0; j < n; j++) {
                v = ar[k * n + j]; ar[k * n + j] = ar[p * n + j]; ar[p * n + j] = v;
                v = ai[k * n + j]; ai[k * n + j] = ai[p * n + j]; ai[p * n + j] = v;
            }
            q = perm[k]; perm[k] = perm[p]; perm[p] = q;
        }
        fl_reciprocal(ar[k * n + k], ai[k * n + k], &ivr, &ivi);
        for (i = k + 1; i < n; i++) {
            double *rir = &ar[i * n], *rii = &ai[i * n];
            xr = rir[k];
            xi = rii[k];
            lr = xr * ivr - xi * ivi;
            li = xr * ivi + xi * ivr;
            rir[k] = lr;
            rii[k] = li;
            if (lr != 0.0 || li != 0.0)
                fl_row_update(rir, rii, &ar[k * n], &ai[k * n], lr, li, k + 1, n);
        }
    }
    /* L^-1 (unit lower) in the strict lower triangle, row by row from the top: X_i = e_i - sum_{q<i} L_iq X_q */
    for (i = 1; i < n; i++) {
        double *rir = &ar[i * n], *rii = &ai[i * n];
        for (j = 0; j < i; j++) {
            tr[j] = 0.0;
            ti[j] = 0.0;
        }
        for (q = 0; q < i; q++) {
            lr = rir[q];
            li = rii[q];
            tr[q] -= lr;
            ti[q] -= li;
            fl_row_update(tr, ti, &ar[q * n], &ai[q * n], lr, li, 0, q);
        }
        for (j = 0; j < i; j++) {
            rir[j] = tr[j];
            rii[j] = ti[j];
        }
    }
    /* U^-1 in the upper triangle, row by row from the bottom: Y_i = (e_i - sum_{q>i} U_iq Y_q) / U_ii */
    for (i = n - 1; i >= 0; i--) {
        double *rir = &ar[i * n], *rii = &ai[i * n];
        for (j = i; j < n; j++) {
            tr[j] = 0.0;
            ti[j] = 0.0;
        }
        tr[i] = 1.0;
        for (q = i + 1; q < n; q++)
            fl_row_update(tr, ti, &ar[q * n], &ai[q * n], rir[q], rii[q], q, n);
        fl_reciprocal(rir[i], rii[i], &ivr, &ivi);
        for (j = i; j < n; j++) {
            xr = tr[j];
            xi = ti[j];
            rir[j] = xr * ivr - xi * ivi;
            rii[j] = xr * ivi + xi * ivr;
        }
    }
    /* (A^-1)[i, perm[r]] = sum_{q >= max(i, r)} U^-1[i, q] L^-1[q, r]  (L^-1[r, r] = 1) */
    for (r = 0; r < n; r++) {
        c0 = perm[r];
        k = c0 / m;
        b = c0 - k * m;
        for (a = 0; a < m; a++) {
            i = k * m + a;
            if (i > r) {
                lo = i;
                sr = 0.0;
                si = 0.0;
            } else {
                lo = r + 1;
                sr = ar[i * n + r];
                si = ai[i * n + r];
            }
            for (q = lo; q < n; q++) {
                xr = ar[i * n + q];
                xi = ai[i * n + q];
                lr = ar[q * n + r];
                li = ai[q * n + r];
                sr += xr * lr - xi * li;
                si += xr * li + xi * lr;
            }
            D[(k * m + a) * m + b] = sr + I * si;
        }
    }
    return 0;
}

#endif
