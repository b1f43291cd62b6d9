/* SPDX-License-Identifier: GPL-3.0-or-later
   bench/bench_kkt.py's condensation in C, to time it compiled: per sample, the (sample, joint) 6 x 6 blocks of the
   split variables and their two rows inverted in closed form, the Schur complement onto the sample's 84 control
   points, and the samples' Hessian on them, added into K (nP x nP, row-major). Inputs as Condensed.kernels()
   holds them: Jw (N, m, nw), Hw (N, nw, nw), beta (N, 3, 4), idx (N, 4n), sig_y (N, 4, n); Ainv, E, Aden, S and
   T1 are workspace. Not part of the solver. */
#include <string.h>
void condense(int N, int n, int m, int nw, const double *Jw, const double *Hw, const double *beta, const int *idx,
              const double *sig_y, double dw, double dc, int nP, double *K, double *Ainv, double *E, double *Aden,
              double *S, double *T1) {
    const int L = 4 * n;
    for (int k = 0; k < N; ++k) {
        const double *J = Jw + (size_t)k * m * nw, *H = Hw + (size_t)k * nw * nw, *bt = beta + k * 12;
        double *Ai = Ainv + (size_t)k * n * 36, *Ek = E + (size_t)k * n * 24, *Ad = Aden + (size_t)k * n * L;
        for (int j = 0; j < n; ++j) {
            double jy[2][4], isy[4], G[2][2], Gi[2][2], SJt[4][2], Ayl[4][2];
            for (int a = 0; a < 4; ++a) {
                isy[a] = 1.0 / (sig_y[((size_t)k * 4 + a) * n + j] + dw);
                for (int r = 0; r < 2; ++r) jy[r][a] = J[(size_t)(r * n + j) * nw + 3 * n + a * n + j];
            }
            for (int r = 0; r < 2; ++r) for (int s = 0; s < 2; ++s) {
                double v = r == s ? dc : 0.0;
                for (int a = 0; a < 4; ++a) v += jy[r][a] * isy[a] * jy[s][a];
                G[r][s] = v;
            }
            double det = G[0][0] * G[1][1] - G[0][1] * G[1][0];
            Gi[0][0] = G[1][1] / det; Gi[1][1] = G[0][0] / det; Gi[0][1] = -G[0][1] / det; Gi[1][0] = -G[1][0] / det;
            for (int a = 0; a < 4; ++a) for (int r = 0; r < 2; ++r) SJt[a][r] = isy[a] * jy[r][a];
            for (int a = 0; a < 4; ++a) for (int r = 0; r < 2; ++r) Ayl[a][r] = SJt[a][0] * Gi[0][r] + SJt[a][1] * Gi[1][r];
            double *A = Ai + j * 36;
            for (int a = 0; a < 4; ++a) for (int b = 0; b < 4; ++b)
                A[a * 6 + b] = (a == b ? isy[a] : 0.0) - (Ayl[a][0] * SJt[b][0] + Ayl[a][1] * SJt[b][1]);
            for (int a = 0; a < 4; ++a) for (int r = 0; r < 2; ++r) { A[a * 6 + 4 + r] = Ayl[a][r]; A[(4 + r) * 6 + a] = Ayl[a][r]; }
            for (int r = 0; r < 2; ++r) for (int s = 0; s < 2; ++s) A[(4 + r) * 6 + 4 + s] = -Gi[r][s];
            double *Ej = Ek + j * 24;
            for (int b = 0; b < 4; ++b) {
                double h = H[(size_t)(3 * n + b * n + j) * nw + n + j];
                for (int c = 0; c < 4; ++c) Ej[b * 4 + c] = h * bt[4 + c];
            }
            for (int c = 0; c < 4; ++c) { Ej[16 + c] = 0.0; Ej[20 + c] = J[(size_t)(n + j) * nw + n + j] * bt[4 + c]; }
            double *a_ = Ad + (size_t)j * L;
            for (int i = 0; i < n; ++i) for (int c = 0; c < 4; ++c) {
                double v = 0.0;
                for (int a = 0; a < 3; ++a) v += J[(size_t)j * nw + a * n + i] * bt[a * 4 + c];
                a_[i * 4 + c] = v;
            }
        }
        /* S = sum_j M44 a a^T + (a u^T + u a^T on joint j's columns) + E^T M E on joint j's block */
        memset(S, 0, sizeof(double) * L * L);
        for (int j = 0; j < n; ++j) {
            const double *a_ = Ad + (size_t)j * L, *A = Ai + j * 36, *Ej = Ek + j * 24;
            double m44 = A[4 * 6 + 4];
            for (int p = 0; p < L; ++p) {
                double ap = m44 * a_[p];
                double *Sp = S + (size_t)p * L;
                for (int q = p; q < L; ++q) Sp[q] += ap * a_[q];
            }
            double u[4];
            for (int c = 0; c < 4; ++c) { double v = 0; for (int s = 0; s < 6; ++s) v += Ej[s * 4 + c] * A[s * 6 + 4]; u[c] = v; }
            for (int c = 0; c < 4; ++c) {
                int col = j * 4 + c;
                for (int p = 0; p < L; ++p) {
                    double v = a_[p] * u[c];
                    if (p <= col) S[(size_t)p * L + col] += v; else S[(size_t)col * L + p] += v;
                    if (p == col) S[(size_t)p * L + col] += v;
                }
            }
            for (int c = 0; c < 4; ++c) for (int d = c; d < 4; ++d) {
                double v = 0;
                for (int s = 0; s < 6; ++s) { double t = 0; for (int r = 0; r < 6; ++r) t += A[s * 6 + r] * Ej[r * 4 + d]; v += Ej[s * 4 + c] * t; }
                S[(size_t)(j * 4 + c) * L + j * 4 + d] += v;
            }
        }
        /* the samples' Hessian: T1[(a,i),(j,d)] = sum_b H[(a,i),(b,j)] beta[b,d]; W[(i,c),(j,d)] = sum_a beta[a,c] T1 */
        for (int ai = 0; ai < 3 * n; ++ai) for (int j = 0; j < n; ++j) for (int d = 0; d < 4; ++d) {
            double v = 0;
            for (int b = 0; b < 3; ++b) v += H[(size_t)ai * nw + b * n + j] * bt[b * 4 + d];
            T1[(size_t)ai * L + j * 4 + d] = v;
        }
        const int *ix = idx + (size_t)k * L;
        for (int p = 0; p < L; ++p) {
            int i = p / 4, c = p % 4;
            for (int q = p; q < L; ++q) {
                double w = 0;
                for (int a = 0; a < 3; ++a) w += bt[a * 4 + c] * T1[(size_t)(a * n + i) * L + q];
                double v = w - S[(size_t)p * L + q];
                K[(size_t)ix[p] * nP + ix[q]] += v;
                if (q != p) K[(size_t)ix[q] * nP + ix[p]] += v;
            }
        }
    }
}
