/* SPDX-License-Identifier: GPL-3.0-or-later
 *
 * IPOPT's linear solver for the prediction's KKT systems: a block elimination that knows their structure.
 *
 * IPOPT's search direction solves the augmented system K d = r, K symmetric indefinite, ordered
 * [x (fixed variables removed), slacks, equality multipliers, inequality multipliers]. In the prediction's NLP
 * (ocp/nlp.py) the first `lead` unknowns, the free B-spline control points, couple to everything; every other
 * unknown belongs to a small local block (a sample's split variables with that sample's torque and power rows'
 * multipliers, a joint-limit row's slack and multiplier, ...) that couples to no other block. This library
 * eliminates the local blocks (each factorised dense with Bunch-Kaufman pivoting), forms the Schur complement on
 * the control points and the unknowns that are blocks of their own (the rest ties' multipliers), factorises that
 * within its profile (Bunch-Kaufman where a pivot is too small), and counts the inertia from both
 * (Sylvester/Haynsworth): IPOPT's inertia test gets exact counts.
 *
 * It is loaded by IPOPT through its Pardiso interface (linear_solver "pardiso", pardisolib this library): the
 * entry points pardisoinit, pardiso and pardiso_ipopt_newinterface are Pardiso's. Phases: 11 analysis, 22
 * numerical factorisation (IPARM[22] the negative eigenvalues, IPARM[21] the positive), 33 solve (the solution
 * overwrites B, as IPOPT sets IPARM[5] = 1), -1 release. The matrix is CSR, 1-based, upper triangle.
 * santos_kkt_lead(n) sets the leading count for the solves started afterwards in the calling thread (ocp/linsol.py
 * sets it before each IPOPT call; IPOPT analyses the matrix in the thread that runs the solve).
 *
 * Convexification (santos_kkt_convexify(1) before a solve): where the whole matrix's inertia is wrong because the
 * Schur complement on the control points is (the reduced Hessian is not positive definite there), the library adds
 * delta to the control points' diagonal in that small dense part alone and factorises it again, delta by IPOPT's
 * own rules for its Hessian perturbation (a third of the last one, else 1e-4; then up by 8, or 100 the first time),
 * and reports the inertia IPOPT wants. IPOPT would instead factorise the whole matrix once more with its own
 * perturbation on every unknown (and first try none, every iteration). The local blocks need none: their split
 * variables and slacks carry the barrier's positive diagonal. The solve is then that of the perturbed matrix,
 * whose residual against IPOPT's is delta times the step on the control points: IPOPT's iterative refinement
 * must accept it (ocp/linsol.py sets its residual ratios for such solves).
 *
 * Plain C11, no BLAS: compiled once per machine into the user cache (ocp/linsol.py); where no compiler exists
 * IPOPT keeps MUMPS.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#if defined(_WIN32)
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif
#if defined(_MSC_VER)
#define TLS __declspec(thread)
#else
#define TLS _Thread_local
#endif
/* The factorisation's and the solve's loops on AVX2's four lanes where the CPU has it, else on SSE2's two: GCC's
   function multiversioning, one clone per target, chosen when the library loads. Each lane performs the scalar
   code's operations in the same order (no reduction is reordered, and AVX2 has no fused multiply-add), so both
   clones give the same numbers to the bit (tests/test_linsol.py compares them; SANTOS_KKT_ONE_TARGET builds the
   default one alone). */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__) && \
    !defined(SANTOS_KKT_ONE_TARGET)
#define HOT __attribute__((target_clones("avx2", "default")))
#else
#define HOT
#endif

#define DENSE_SUPPORT 16        /* supports from this size on: members coupled to most of it in one dense product */
#define MAX_BLOCK 64            /* a local block larger than this: not the structure this solver is for */
#define ERR_STRUCTURE (-11)     /* Pardiso's error codes: -7 singular is IPOPT's "singular"; others are fatal */
#define ERR_MEMORY (-2)
#define ERR_SINGULAR (-4)
/* IPOPT's defaults for its Hessian perturbation (first_hessian_perturbation, perturb_dec_fact, perturb_inc_fact,
   perturb_inc_fact_first, min_ and max_hessian_perturbation), used for the convexification */
#define DELTA_FIRST 1e-4
#define DELTA_DEC (1.0 / 3.0)
#define DELTA_INC 8.0
#define DELTA_INC_FIRST 100.0
#define DELTA_MIN 1e-20
#define DELTA_MAX 1e20

static TLS int lead_next = 0;
static TLS int convexify_next = 0;
static TLS double delta_used = 0.0;   /* the convexification of this thread's last factorisation (0: none) */
static TLS int errors = 0;         /* calls that failed for a reason other than a singular matrix, in this thread */
static TLS int profile_used = -1;  /* the last factorisation's dense part: 1 profile, 0 Bunch-Kaufman (tests) */

/* The leading count for the solves this thread starts next; clears the error count. */
EXPORT void santos_kkt_lead(int n) { lead_next = n; errors = 0; }
/* The calls that failed since santos_kkt_lead in this thread (a structure this solver is not for, no memory):
   the caller solves again with MUMPS. */
EXPORT int santos_kkt_errors(void) { return errors; }
/* Whether the solves this thread starts next convexify on the control points (1) or not (0). */
EXPORT void santos_kkt_convexify(int on) { convexify_next = on != 0; }
/* The delta that this thread's last factorisation added to the control points' diagonal; 0 where none. */
EXPORT double santos_kkt_delta(void) { return delta_used; }
/* Whether this thread's last factorisation factorised its dense part within the profile (1) or fell back to
   Bunch-Kaufman pivoting (0); -1 before any. */
EXPORT int santos_kkt_profile_used(void) { return profile_used; }
EXPORT int santos_kkt_version(void) { return 3; }
EXPORT void pardiso_ipopt_newinterface(void) {}

/* ---- dense symmetric indefinite LDL^T with Bunch-Kaufman pivoting ---------------------------------------- */
/* A: n x n, the lower triangle used, column-major (element (i, j), i >= j, at A[j * n + i]; a symmetric A
   filled whole may be read either way), and overwritten by L (unit, below the diagonal) and D (1x1 and 2x2
   blocks on the diagonal and first subdiagonal), so that P A P^T = L D L^T with perm[i] the original index of
   position i. kind[k] = 1 (1x1 pivot), 2 (first of a 2x2), 0 (second of a 2x2). Counts D's positive and
   negative eigenvalues. Returns 0, or 1 where a pivot is exactly zero (singular). */
static void sym_swap(double *A, int n, int r, int s) {
    /* the symmetric interchange of indices r < s, lower storage (rows of L left of r included) */
    double t;
    for (int j = 0; j < r; ++j) { t = A[j * n + r]; A[j * n + r] = A[j * n + s]; A[j * n + s] = t; }
    for (int j = r + 1; j < s; ++j) { t = A[r * n + j]; A[r * n + j] = A[j * n + s]; A[j * n + s] = t; }
    t = A[r * n + r]; A[r * n + r] = A[s * n + s]; A[s * n + s] = t;
    for (int i = s + 1; i < n; ++i) { t = A[r * n + i]; A[r * n + i] = A[s * n + i]; A[s * n + i] = t; }
}

HOT static int ldl_bk(double *A, int n, int *perm, signed char *kind, int *pos, int *neg) {
    const double alpha = (1.0 + sqrt(17.0)) / 8.0;
    int singular = 0;
    for (int i = 0; i < n; ++i) perm[i] = i;
    int k = 0;
    while (k < n) {
        int kstep = 1, kp = k;
        double absakk = fabs(A[k * n + k]), colmax = 0.0;
        int imax = k;
        for (int i = k + 1; i < n; ++i) {
            double v = fabs(A[k * n + i]);
            if (v > colmax) { colmax = v; imax = i; }
        }
        if (absakk == 0.0 && colmax == 0.0) {
            singular = 1;
            kind[k] = 1;
            ++k;
            continue;
        }
        if (absakk < alpha * colmax) {
            double rowmax = 0.0;
            for (int j = k; j < imax; ++j) { double v = fabs(A[j * n + imax]); if (v > rowmax) rowmax = v; }
            for (int i = imax + 1; i < n; ++i) { double v = fabs(A[imax * n + i]); if (v > rowmax) rowmax = v; }
            if (absakk >= alpha * colmax * (colmax / rowmax)) kp = k;
            else if (fabs(A[imax * n + imax]) >= alpha * rowmax) kp = imax;
            else { kp = imax; kstep = 2; }
        }
        int kk = k + kstep - 1;
        if (kp != kk) {
            sym_swap(A, n, kk, kp);
            int t = perm[kk]; perm[kk] = perm[kp]; perm[kp] = t;
        }
        if (kstep == 1) {
            double d = A[k * n + k];
            kind[k] = 1;
            if (d > 0) ++*pos; else if (d < 0) ++*neg;
            if (d == 0.0) { singular = 1; ++k; continue; }
            double r = 1.0 / d;
            for (int j = k + 1; j < n; ++j) {
                double ljd = A[k * n + j];
                if (ljd == 0.0) continue;
                double lj = ljd * r;
                for (int i = j; i < n; ++i) A[j * n + i] -= A[k * n + i] * lj;
            }
            for (int i = k + 1; i < n; ++i) A[k * n + i] *= r;
        } else {
            double a = A[k * n + k], b = A[k * n + k + 1], c = A[(k + 1) * n + k + 1];
            double det = a * c - b * b;
            kind[k] = 2; kind[k + 1] = 0;
            if (det < 0) { ++*pos; ++*neg; }
            else if (det > 0) { if (a + c > 0) *pos += 2; else *neg += 2; }
            if (det == 0.0) { singular = 1; k += 2; continue; }
            double ia = c / det, ib = -b / det, ic = a / det;      /* D^-1 */
            for (int j = k + 2; j < n; ++j) {
                double w1 = A[k * n + j], w2 = A[(k + 1) * n + j];
                double l1 = w1 * ia + w2 * ib, l2 = w1 * ib + w2 * ic;
                if (l1 == 0.0 && l2 == 0.0) continue;
                for (int i = j; i < n; ++i) A[j * n + i] -= A[k * n + i] * l1 + A[(k + 1) * n + i] * l2;
            }
            for (int i = k + 2; i < n; ++i) {
                double w1 = A[k * n + i], w2 = A[(k + 1) * n + i];
                A[k * n + i] = w1 * ia + w2 * ib;
                A[(k + 1) * n + i] = w1 * ib + w2 * ic;
            }
        }
        k += kstep;
    }
    return singular;
}

/* x := A^-1 x for the factors of ldl_bk; work: n values. */
HOT static void ldl_solve(const double *F, int n, const int *perm, const signed char *kind, double *x, double *work) {
    for (int i = 0; i < n; ++i) work[i] = x[perm[i]];
    for (int j = 0; j < n; ++j) {                       /* L z = y, column by column (2x2 pivots: both columns) */
        if (kind[j] == 2) {
            double z1 = work[j], z2 = work[j + 1];
            for (int i = j + 2; i < n; ++i) work[i] -= F[j * n + i] * z1 + F[(j + 1) * n + i] * z2;
            ++j;
        } else {
            double z = work[j];
            for (int i = j + 1; i < n; ++i) work[i] -= F[j * n + i] * z;
        }
    }
    for (int k = 0; k < n; ++k) {                       /* D w = z */
        if (kind[k] == 2) {
            double a = F[k * n + k], b = F[k * n + k + 1], c = F[(k + 1) * n + k + 1], det = a * c - b * b;
            double z1 = work[k], z2 = work[k + 1];
            work[k] = (c * z1 - b * z2) / det;
            work[k + 1] = (a * z2 - b * z1) / det;
            ++k;
        } else {
            work[k] = F[k * n + k] != 0.0 ? work[k] / F[k * n + k] : 0.0;
        }
    }
    for (int j = n - 1; j >= 0; --j) {                  /* L^T v = w */
        if (kind[j] == 0) {                             /* the second of a 2x2: its pair is j - 1 */
            double s1 = work[j - 1], s2 = work[j];
            for (int i = j + 1; i < n; ++i) { s1 -= F[(j - 1) * n + i] * work[i]; s2 -= F[j * n + i] * work[i]; }
            work[j - 1] = s1; work[j] = s2;
            --j;
        } else {
            double s = work[j];
            for (int i = j + 1; i < n; ++i) s -= F[j * n + i] * work[i];
            work[j] = s;
        }
    }
    for (int i = 0; i < n; ++i) x[perm[i]] = work[i];
}

/* ---- the analysed structure --------------------------------------------------------------------------------- */
typedef struct {
    int n, nnz, nG;
    int *gidx;               /* unknown -> index in the dense part, or -1 */
    int *blk, *bpos;         /* unknown -> its local block and position there, or -1 */
    int nb;
    int *bstart, *bmem;      /* block b's unknowns: bmem[bstart[b] .. bstart[b + 1]) */
    int *foff, *poff;        /* block b's factor at factors + foff[b] (s x s), perm/kind at + poff[b] */
    /* the matrix's entries by kind: G-G (into S), local-local (into a block), coupling (local unknown, G index) */
    int ngg, *gg_e, *gg_a, *gg_b;
    int nll, *ll_e, *ll_off, *ll_offT;
    int ncp, *cp_e, *cp_u, *cp_g;          /* coupling entries, sorted by unknown */
    double *cv;                             /* their values in the last factorisation, gathered in that order */
    int *ustart;                            /* unknown u's coupling entries: [ustart[u], ustart[u + 1]) */
    int ngrp, *grp_start, *grp_blocks;      /* groups of blocks sharing their support in G */
    int *rstart, *rcols;                    /* group g's support: rcols[rstart[g] .. rstart[g + 1]) */
    int *cp_r;                              /* coupling entry -> position of its G index in its group's support */
    int max_s, max_r, max_grp_rows;
    double *S, *factors, *inv;              /* S: nG x nG; the blocks' factors, and inverses by column */
    int *Sperm, *perm;
    signed char *Skind, *kind;
    double *Y, *YT, *U, *work, *xg;         /* block work: Y (s x r) and its transpose, U (r x r) */
    double *Ad, *Yd;                        /* group work: the dense members' C and Y rows (rows x r each) */
    /* the dense part's ordering (reverse Cuthill-McKee, each tie multiplier after a partner), its profile and
       pivots: low[k] the last row of column k that its factorisation touches, two[k] = 1 where k, k + 1 pivot
       as a 2x2; envelope: 1 where the profile factorisation served (no pivoting), else Bunch-Kaufman */
    int *low;
    signed char *two;
    double *Scopy;
    int envelope;
    int factored;
    int lead, *glead;        /* the leading unknowns (control points) and their indices in the dense part */
    int convexify;           /* 1: convexify on the control points where the dense part's inertia is wrong */
    double delta_last;       /* the last convexification of this solve (0: none yet) */
} Kkt;

static void kkt_free(Kkt *k) {
    if (!k) return;
    void *ptrs[] = {k->gidx, k->blk, k->bpos, k->bstart, k->bmem, k->foff, k->poff, k->gg_e, k->gg_a, k->gg_b,
                    k->ll_e, k->ll_off, k->ll_offT, k->cp_e, k->cp_u, k->cp_g, k->cv, k->ustart, k->grp_start,
                    k->grp_blocks, k->rstart, k->rcols, k->cp_r, k->S, k->factors, k->inv, k->Sperm, k->perm,
                    k->Skind, k->kind, k->Y, k->YT, k->U, k->work, k->xg, k->Ad, k->Yd, k->low, k->two, k->Scopy,
                    k->glead};
    for (size_t i = 0; i < sizeof ptrs / sizeof *ptrs; ++i) free(ptrs[i]);
    free(k);
}

static int find(int *parent, int i) {
    while (parent[i] != i) { parent[i] = parent[parent[i]]; i = parent[i]; }
    return i;
}

/* blocks ordered by their support (length, then entries), so that equal supports are neighbours */
static TLS const int *sort_rstart, *sort_rcols;
static int cmp_support(const void *pa, const void *pb) {
    int a = *(const int *)pa, b = *(const int *)pb;
    int la = sort_rstart[a + 1] - sort_rstart[a], lb = sort_rstart[b + 1] - sort_rstart[b];
    if (la != lb) return la < lb ? -1 : 1;
    const int *ra = sort_rcols + sort_rstart[a], *rb = sort_rcols + sort_rstart[b];
    for (int i = 0; i < la; ++i) if (ra[i] != rb[i]) return ra[i] < rb[i] ? -1 : 1;
    return a < b ? -1 : a > b;
}
static int cmp_int(const void *pa, const void *pb) {
    int a = *(const int *)pa, b = *(const int *)pb;
    return a < b ? -1 : a > b;
}

#define ALLOC(p, count) do { (p) = calloc((size_t)(count) > 0 ? (size_t)(count) : 1, sizeof *(p)); \
                             if (!(p)) { kkt_free(k); return ERR_MEMORY; } } while (0)

static int order_dense(Kkt *k, int lead);

static int analyse(Kkt **out, int n, const int *ia, const int *ja, int lead) {
    Kkt *k = calloc(1, sizeof *k);
    if (!k) return ERR_MEMORY;
    int nnz = ia[n] - 1;
    k->n = n; k->nnz = nnz;
    if (lead < 0 || lead > n) lead = 0;
    /* local blocks: the connected components of the graph without the leading unknowns */
    int *parent;
    ALLOC(parent, n);
    for (int i = 0; i < n; ++i) parent[i] = i;
    for (int i = 0; i < n; ++i)
        for (int e = ia[i] - 1; e < ia[i + 1] - 1; ++e) {
            int j = ja[e] - 1;
            if (i < lead || j < lead || i == j) continue;
            int a = find(parent, i), b = find(parent, j);
            if (a != b) parent[a < b ? b : a] = a < b ? a : b;
        }
    int *size;
    ALLOC(size, n);
    for (int i = lead; i < n; ++i) ++size[find(parent, i)];
    ALLOC(k->gidx, n); ALLOC(k->blk, n); ALLOC(k->bpos, n);
    int nG = 0;
    for (int i = 0; i < n; ++i) k->gidx[i] = k->blk[i] = k->bpos[i] = -1;
    for (int i = 0; i < n; ++i)                 /* the dense part: the leading unknowns, then singletons */
        if (i < lead || size[find(parent, i)] == 1) k->gidx[i] = nG++;
    k->nG = nG;
    int nb = 0;
    int *root_block;
    ALLOC(root_block, n);
    for (int i = 0; i < n; ++i) root_block[i] = -1;
    for (int i = lead; i < n; ++i) {
        if (k->gidx[i] >= 0) continue;
        int r = find(parent, i);
        if (root_block[r] < 0) root_block[r] = nb++;
        k->blk[i] = root_block[r];
    }
    k->nb = nb;
    ALLOC(k->bstart, nb + 1);
    for (int i = 0; i < n; ++i) if (k->blk[i] >= 0) ++k->bstart[k->blk[i] + 1];
    int max_s = 0;
    for (int b = 0; b < nb; ++b) {
        if (k->bstart[b + 1] > max_s) max_s = k->bstart[b + 1];
        k->bstart[b + 1] += k->bstart[b];
    }
    k->max_s = max_s;
    free(parent); free(size); free(root_block);
    if (max_s > MAX_BLOCK) { kkt_free(k); return ERR_STRUCTURE; }
    ALLOC(k->bmem, k->bstart[nb] + 1);
    {
        int *fill;
        ALLOC(fill, nb + 1);
        for (int i = 0; i < n; ++i) if (k->blk[i] >= 0) {
            int b = k->blk[i];
            k->bpos[i] = fill[b];
            k->bmem[k->bstart[b] + fill[b]++] = i;
        }
        free(fill);
    }
    ALLOC(k->foff, nb + 1); ALLOC(k->poff, nb + 1);
    for (int b = 0; b < nb; ++b) {
        int s = k->bstart[b + 1] - k->bstart[b];
        k->foff[b + 1] = k->foff[b] + s * s;
        k->poff[b + 1] = k->poff[b] + s;
    }
    /* the entries by kind */
    int ngg = 0, nll = 0, ncp = 0;
    for (int i = 0; i < n; ++i)
        for (int e = ia[i] - 1; e < ia[i + 1] - 1; ++e) {
            int j = ja[e] - 1, gi = k->gidx[i] >= 0, gj = k->gidx[j] >= 0;
            if (gi && gj) ++ngg;
            else if (!gi && !gj) {
                if (k->blk[i] != k->blk[j]) { kkt_free(k); return ERR_STRUCTURE; }
                ++nll;
            } else ++ncp;
        }
    ALLOC(k->gg_e, ngg); ALLOC(k->gg_a, ngg); ALLOC(k->gg_b, ngg);
    ALLOC(k->ll_e, nll); ALLOC(k->ll_off, nll); ALLOC(k->ll_offT, nll);
    ALLOC(k->cp_e, ncp); ALLOC(k->cp_u, ncp); ALLOC(k->cp_g, ncp); ALLOC(k->cp_r, ncp); ALLOC(k->cv, ncp);
    ALLOC(k->ustart, n + 1);
    for (int i = 0; i < n; ++i)
        for (int e = ia[i] - 1; e < ia[i + 1] - 1; ++e) {
            int j = ja[e] - 1;
            if (k->gidx[i] < 0 && k->gidx[j] >= 0) ++k->ustart[i + 1];
            else if (k->gidx[i] >= 0 && k->gidx[j] < 0) ++k->ustart[j + 1];
        }
    for (int i = 0; i < n; ++i) k->ustart[i + 1] += k->ustart[i];
    {
        int *fill;
        ALLOC(fill, n);
        ngg = nll = 0;
        for (int i = 0; i < n; ++i)
            for (int e = ia[i] - 1; e < ia[i + 1] - 1; ++e) {
                int j = ja[e] - 1, gi = k->gidx[i], gj = k->gidx[j];
                if (gi >= 0 && gj >= 0) { k->gg_e[ngg] = e; k->gg_a[ngg] = gi; k->gg_b[ngg++] = gj; }
                else if (gi < 0 && gj < 0) {
                    int b = k->blk[i], s = k->bstart[b + 1] - k->bstart[b];
                    int p = k->bpos[i], q = k->bpos[j];
                    int lo = p > q ? p : q, hi = p > q ? q : p;        /* lower triangle: row lo, column hi */
                    k->ll_e[nll] = e;
                    k->ll_off[nll] = k->foff[b] + lo * s + hi;
                    k->ll_offT[nll++] = p == q ? -1 : k->foff[b] + hi * s + lo;
                } else {
                    int u = gi < 0 ? i : j, g = gi < 0 ? gj : gi;
                    int c = k->ustart[u] + fill[u]++;
                    k->cp_e[c] = e; k->cp_u[c] = u; k->cp_g[c] = g;
                }
            }
        free(fill);
    }
    k->ngg = ngg; k->nll = nll; k->ncp = k->ustart[n];
    /* each block's support in G, and the groups of equal supports */
    int *bs, *bc;
    ALLOC(bs, nb + 1);
    for (int b = 0; b < nb; ++b) {
        int cnt = 0;
        for (int m = k->bstart[b]; m < k->bstart[b + 1]; ++m) cnt += k->ustart[k->bmem[m] + 1] - k->ustart[k->bmem[m]];
        bs[b + 1] = bs[b] + cnt;
    }
    ALLOC(bc, bs[nb] + 1);
    int *rs, *rc;
    ALLOC(rs, nb + 1);
    for (int b = 0; b < nb; ++b) {                  /* sorted, unique */
        int at = bs[b];
        for (int m = k->bstart[b]; m < k->bstart[b + 1]; ++m)
            for (int c = k->ustart[k->bmem[m]]; c < k->ustart[k->bmem[m] + 1]; ++c) bc[at++] = k->cp_g[c];
        qsort(bc + bs[b], (size_t)(at - bs[b]), sizeof(int), cmp_int);
        int len = 0;
        for (int r = bs[b]; r < at; ++r) if (r == bs[b] || bc[r] != bc[r - 1]) bc[bs[b] + len++] = bc[r];
        rs[b + 1] = rs[b] + len;
    }
    ALLOC(rc, rs[nb] + 1);
    for (int b = 0; b < nb; ++b) memcpy(rc + rs[b], bc + bs[b], sizeof(int) * (size_t)(rs[b + 1] - rs[b]));
    free(bs); free(bc);
    int *order;
    ALLOC(order, nb + 1);
    for (int b = 0; b < nb; ++b) order[b] = b;
    sort_rstart = rs; sort_rcols = rc;
    qsort(order, (size_t)nb, sizeof(int), cmp_support);
    ALLOC(k->grp_start, nb + 1); ALLOC(k->grp_blocks, nb + 1); ALLOC(k->rstart, nb + 1);
    int ngrp = 0, nr = 0;
    for (int t = 0; t < nb; ++t) {
        int b = order[t];
        int len = rs[b + 1] - rs[b], prev = t ? order[t - 1] : -1;
        if (t == 0 || rs[prev + 1] - rs[prev] != len ||
            memcmp(rc + rs[prev], rc + rs[b], sizeof(int) * (size_t)len) != 0) {
            k->grp_start[ngrp] = t;
            k->rstart[ngrp] = nr;
            nr += rs[b + 1] - rs[b];
            ++ngrp;
        }
        k->grp_blocks[t] = b;
    }
    k->grp_start[ngrp] = nb;
    k->rstart[ngrp] = nr;
    k->ngrp = ngrp;
    ALLOC(k->rcols, nr + 1);
    int max_r = 0, max_rows = 0;
    for (int g = 0; g < ngrp; ++g) {
        int b = k->grp_blocks[k->grp_start[g]], len = rs[b + 1] - rs[b];
        memcpy(k->rcols + k->rstart[g], rc + rs[b], sizeof(int) * (size_t)len);
        if (len > max_r) max_r = len;
        int rows = 0;
        for (int t = k->grp_start[g]; t < k->grp_start[g + 1]; ++t) {
            int bb = k->grp_blocks[t];
            rows += k->bstart[bb + 1] - k->bstart[bb];
            /* each coupling entry's position in the group's support */
            for (int m = k->bstart[bb]; m < k->bstart[bb + 1]; ++m)
                for (int c = k->ustart[k->bmem[m]]; c < k->ustart[k->bmem[m] + 1]; ++c) {
                    const int *hit = bsearch(&k->cp_g[c], k->rcols + k->rstart[g], (size_t)len, sizeof(int), cmp_int);
                    k->cp_r[c] = (int)(hit - (k->rcols + k->rstart[g]));
                }
        }
        if (rows > max_rows) max_rows = rows;
    }
    free(order); free(rs); free(rc);
    k->max_r = max_r; k->max_grp_rows = max_rows;
    int ordered = order_dense(k, lead);
    if (ordered != 0) { kkt_free(k); return ordered; }
    ALLOC(k->S, (size_t)nG * nG); ALLOC(k->Scopy, (size_t)nG * nG);
    ALLOC(k->Sperm, nG + 1); ALLOC(k->Skind, nG + 1);
    ALLOC(k->factors, k->foff[nb] + 1); ALLOC(k->inv, k->foff[nb] + 1);
    ALLOC(k->perm, k->poff[nb] + 1); ALLOC(k->kind, k->poff[nb] + 1);
    ALLOC(k->Y, (size_t)max_rows * max_r + 1); ALLOC(k->YT, (size_t)max_rows * max_r + 1);
    ALLOC(k->Ad, (size_t)max_rows * max_r + 1); ALLOC(k->Yd, (size_t)max_rows * max_r + 1);
    ALLOC(k->U, (size_t)max_r * max_r + 1); ALLOC(k->work, (n > max_r ? n : max_r) + MAX_BLOCK + 1);
    ALLOC(k->xg, nG + 1);
    k->lead = lead;
    ALLOC(k->glead, lead + 1);
    for (int i = 0; i < lead; ++i) k->glead[i] = k->gidx[i];
    *out = k;
    return 0;
}


/* The dense part's profile ordering: reverse Cuthill-McKee on its graph (its own entries and each group's support,
   which the Schur complement fills), each tie multiplier (a unknown of its own, index >= the leading count) placed
   right after a control point it couples to, to pivot with it as a 2x2. The B-splines' local support keeps the
   profile narrow: a factorisation costs n bw^2 instead of n^3 / 3. Renumbers the dense part in that order. */
static int order_dense(Kkt *k, int lead) {
    int nG = k->nG, rc = 0;
    char *adj = calloc((size_t)nG * nG + 1, 1);
    int *deg = calloc((size_t)nG + 1, sizeof(int)), *rcm = calloc((size_t)nG + 1, sizeof(int));
    int *seen = calloc((size_t)nG + 1, sizeof(int)), *partner = calloc((size_t)nG + 1, sizeof(int));
    int *final = calloc((size_t)nG + 1, sizeof(int)), *where = calloc((size_t)nG + 1, sizeof(int));
    int *nbr = calloc((size_t)nG + 1, sizeof(int));
    k->low = calloc((size_t)nG + 1, sizeof(int));
    k->two = calloc((size_t)nG + 1, 1);
    if (!adj || !deg || !rcm || !seen || !partner || !final || !where || !nbr || !k->low || !k->two) {
        rc = ERR_MEMORY;
        goto done;
    }
    for (int t = 0; t < k->ngg; ++t) {
        int i = k->gg_a[t], j = k->gg_b[t];
        adj[(size_t)i * nG + j] = adj[(size_t)j * nG + i] = 1;
    }
    for (int g = 0; g < k->ngrp; ++g) {
        const int *R = k->rcols + k->rstart[g];
        int r = k->rstart[g + 1] - k->rstart[g];
        for (int p = 0; p < r; ++p) for (int q = 0; q < r; ++q) adj[(size_t)R[p] * nG + R[q]] = 1;
    }
    for (int i = 0; i < nG; ++i) {
        adj[(size_t)i * nG + i] = 0;
        for (int j = 0; j < nG; ++j) deg[i] += adj[(size_t)i * nG + j];
    }
    /* Cuthill-McKee: breadth first from a node of least degree, neighbours by increasing degree */
    int head = 0, tail = 0;
    for (int done_n = 0; done_n < nG;) {
        int start = -1;
        for (int i = 0; i < nG; ++i) if (!seen[i] && (start < 0 || deg[i] < deg[start])) start = i;
        seen[start] = 1; rcm[tail++] = start; ++done_n;
        while (head < tail) {
            int v = rcm[head++], m = 0;
            for (int j = 0; j < nG; ++j) if (adj[(size_t)v * nG + j] && !seen[j]) { nbr[m++] = j; seen[j] = 1; }
            for (int a = 1; a < m; ++a) {                    /* insertion sort by degree */
                int x = nbr[a], b = a - 1;
                while (b >= 0 && deg[nbr[b]] > deg[x]) { nbr[b + 1] = nbr[b]; --b; }
                nbr[b + 1] = x;
            }
            for (int a = 0; a < m; ++a) rcm[tail++] = nbr[a];
            done_n += m;
        }
    }
    for (int i = 0; i < nG / 2; ++i) { int t = rcm[i]; rcm[i] = rcm[nG - 1 - i]; rcm[nG - 1 - i] = t; }
    /* tie multipliers after a partner control point */
    for (int i = 0; i < nG; ++i) partner[i] = -1;
    int *taken = seen;                                       /* reused: 1 where a control point has a tie */
    memset(taken, 0, sizeof(int) * (size_t)nG);
    for (int t = lead; t < nG; ++t)
        for (int j = 0; j < lead; ++j)
            if (adj[(size_t)t * nG + j] && !taken[j]) { partner[t] = j; taken[j] = t + 1; break; }
    int at = 0;
    for (int i = 0; i < nG; ++i) {
        int v = rcm[i];
        if (v >= lead && partner[v] >= 0) continue;          /* placed with its partner */
        final[at++] = v;
        if (v < lead && taken[v]) { k->two[at - 1] = 1; final[at++] = taken[v] - 1; }
    }
    /* renumber the dense part in that order */
    for (int i = 0; i < nG; ++i) where[final[i]] = i;
    for (int i = 0; i < k->n; ++i) if (k->gidx[i] >= 0) k->gidx[i] = where[k->gidx[i]];
    for (int t = 0; t < k->ngg; ++t) { k->gg_a[t] = where[k->gg_a[t]]; k->gg_b[t] = where[k->gg_b[t]]; }
    for (int c = 0; c < k->ncp; ++c) k->cp_g[c] = where[k->cp_g[c]];
    for (int t = 0; t < k->rstart[k->ngrp]; ++t) k->rcols[t] = where[k->rcols[t]];
    /* the profile: the last row of each column, closed under the factorisation's fill */
    int reach = -1;
    for (int c = 0; c < nG; ++c) {
        int last = c, v = final[c];
        for (int j = 0; j < nG; ++j) if (adj[(size_t)v * nG + j] && where[j] > last) last = where[j];
        if (reach > last) last = reach;
        k->low[c] = last;
        if (last > reach) reach = last;
        if (reach == c) reach = -1;
    }
    for (int c = 0; c < nG; ++c) if (k->two[c]) {           /* a 2x2 pivot: both columns to the larger */
        int m = k->low[c] > k->low[c + 1] ? k->low[c] : k->low[c + 1];
        k->low[c] = k->low[c + 1] = m;
    }
done:
    free(adj); free(deg); free(rcm); free(seen); free(partner); free(final); free(where); free(nbr);
    return rc;
}

/* LDL^T of the dense part within its profile, without pivoting: 1x1 pivots, and the 2x2 ones that order_dense
   paired. Counts the inertia (Sylvester). Returns 0, or 1 where a pivot is too small to divide by (then
   Bunch-Kaufman decides). Column-major lower storage as ldl_bk. */
HOT static int ldl_profile(double *A, int n, const int *low, const signed char *two, int *pos, int *neg) {
    int p = 0, q = 0;
    for (int k = 0; k < n;) {
        int L = low[k];
        if (two[k]) {
            double a = A[k * n + k], b = A[k * n + k + 1], c = A[(k + 1) * n + k + 1];
            double det = a * c - b * b;
            if (!(fabs(det) > 1e-14 * (a * a + b * b + c * c))) return 1;
            if (det < 0) { ++p; ++q; } else if (a + c > 0) p += 2; else q += 2;
            double ia = c / det, ib = -b / det, ic = a / det;
            for (int j = k + 2; j <= L; ++j) {
                double w1 = A[k * n + j], w2 = A[(k + 1) * n + j];
                double l1 = w1 * ia + w2 * ib, l2 = w1 * ib + w2 * ic;
                if (l1 == 0.0 && l2 == 0.0) continue;
                double *Aj = A + (size_t)j * n;
                const double *Ak = A + (size_t)k * n, *Ak1 = A + (size_t)(k + 1) * n;
                for (int i = j; i <= L; ++i) Aj[i] -= Ak[i] * l1 + Ak1[i] * l2;
            }
            for (int i = k + 2; i <= L; ++i) {
                double w1 = A[k * n + i], w2 = A[(k + 1) * n + i];
                A[k * n + i] = w1 * ia + w2 * ib;
                A[(k + 1) * n + i] = w1 * ib + w2 * ic;
            }
            k += 2;
        } else {
            double d = A[k * n + k];
            double scale = 0.0;
            for (int i = k + 1; i <= L; ++i) { double v = fabs(A[k * n + i]); if (v > scale) scale = v; }
            if (!(fabs(d) > 1e-12 * scale) || d == 0.0) return 1;
            if (d > 0) ++p; else ++q;
            double r = 1.0 / d;
            const double *Ak = A + (size_t)k * n;
            for (int j = k + 1; j <= L; ++j) {
                double lj = Ak[j] * r;
                if (lj == 0.0) continue;
                double *Aj = A + (size_t)j * n;
                for (int i = j; i <= L; ++i) Aj[i] -= Ak[i] * lj;
            }
            for (int i = k + 1; i <= L; ++i) A[k * n + i] *= r;
            k += 1;
        }
    }
    *pos += p; *neg += q;
    return 0;
}

/* x := A^-1 x for the factors of ldl_profile */
HOT static void profile_solve(const double *F, int n, const int *low, const signed char *two, double *x) {
    for (int k = 0; k < n;) {
        int L = low[k];
        if (two[k]) {
            for (int i = k + 2; i <= L; ++i) x[i] -= F[k * n + i] * x[k] + F[(k + 1) * n + i] * x[k + 1];
            k += 2;
        } else {
            for (int i = k + 1; i <= L; ++i) x[i] -= F[k * n + i] * x[k];
            k += 1;
        }
    }
    for (int k = 0; k < n;) {
        if (two[k]) {
            double a = F[k * n + k], b = F[k * n + k + 1], c = F[(k + 1) * n + k + 1], det = a * c - b * b;
            double z1 = x[k], z2 = x[k + 1];
            x[k] = (c * z1 - b * z2) / det;
            x[k + 1] = (a * z2 - b * z1) / det;
            k += 2;
        } else {
            x[k] /= F[k * n + k];
            k += 1;
        }
    }
    for (int k = n - 1; k >= 0; --k) {
        if (k > 0 && two[k - 1]) {                           /* the second column of a 2x2 pivot */
            int L = low[k];
            double s1 = x[k - 1], s2 = x[k];
            for (int i = k + 1; i <= L; ++i) { s1 -= F[(k - 1) * n + i] * x[i]; s2 -= F[k * n + i] * x[i]; }
            x[k - 1] = s1; x[k] = s2;
            --k;
        } else {
            int L = low[k];
            double s = x[k];
            for (int i = k + 1; i <= L; ++i) s -= F[k * n + i] * x[i];
            x[k] = s;
        }
    }
}

/* The dense part's matrix into S: its Schur complement (Scopy), delta added to the control points' diagonal. */
HOT static void dense_load(Kkt *k, double delta) {
    int nG = k->nG;
    memcpy(k->S, k->Scopy, sizeof(double) * (size_t)nG * nG);
    if (delta != 0.0)
        for (int i = 0; i < k->lead; ++i) k->S[(size_t)k->glead[i] * nG + k->glead[i]] += delta;
}

/* The dense part factorised in S (loaded: S holds it already, else dense_load with delta): within its profile, or
   with Bunch-Kaufman pivoting where a pivot is too small. Adds its inertia to pos/neg; returns 1 where singular. */
HOT static int dense_factorise(Kkt *k, double delta, int loaded, int *pos, int *neg) {
    int p0 = *pos, q0 = *neg;
    if (!loaded) dense_load(k, delta);
    k->envelope = ldl_profile(k->S, k->nG, k->low, k->two, pos, neg) == 0;
    profile_used = k->envelope;
    if (k->envelope) return 0;
    *pos = p0; *neg = q0;
    dense_load(k, delta);
    return ldl_bk(k->S, k->nG, k->Sperm, k->Skind, pos, neg);
}

/* the numerical factorisation: returns 0 or ERR_SINGULAR; pos/neg: the inertia of the whole matrix */
HOT static int factorise(Kkt *k, const double *a, int *pos, int *neg) {
    int nG = k->nG, singular = 0;
    *pos = *neg = 0;
    memset(k->factors, 0, sizeof(double) * (size_t)k->foff[k->nb]);
    /* the coupling values gathered once, in one loop of independent loads: read where they lie (scattered over
       the matrix), inside the products below, each cost a cache miss the products waited for */
    for (int c = 0; c < k->ncp; ++c) k->cv[c] = a[k->cp_e[c]];
    for (int t = 0; t < k->nll; ++t) {
        double v = a[k->ll_e[t]];
        k->factors[k->ll_off[t]] += v;
        if (k->ll_offT[t] >= 0) k->factors[k->ll_offT[t]] += v;
    }
    for (int b = 0; b < k->nb; ++b) {                        /* each block factorised, then inverted (s <= 64) */
        int s = k->bstart[b + 1] - k->bstart[b];
        double *F = k->factors + k->foff[b], *M = k->inv + k->foff[b];     /* M: K_b^-1, column l at l * s */
        if (ldl_bk(F, s, k->perm + k->poff[b], k->kind + k->poff[b], pos, neg)) { singular = 1; continue; }
        for (int l = 0; l < s; ++l) {
            double col[MAX_BLOCK];
            for (int m = 0; m < s; ++m) col[m] = m == l;
            ldl_solve(F, s, k->perm + k->poff[b], k->kind + k->poff[b], col, k->work);
            memcpy(M + (size_t)l * s, col, sizeof(double) * (size_t)s);
        }
    }
    if (singular) return ERR_SINGULAR;
    double *S = k->S;
    memset(S, 0, sizeof(double) * (size_t)nG * nG);
    for (int t = 0; t < k->ngg; ++t) {
        double v = a[k->gg_e[t]];
        int i = k->gg_a[t], j = k->gg_b[t];
        S[i * nG + j] += v;
        if (i != j) S[j * nG + i] += v;
    }
    /* per group: U = sum over its blocks of C_b^T K_b^-1 C_b on the group's support; S -= U */
    for (int g = 0; g < k->ngrp; ++g) {
        int r = k->rstart[g + 1] - k->rstart[g];
        if (r == 0) continue;
        const int *R = k->rcols + k->rstart[g];
        double *U = k->U;
        int nd = 0;                                          /* dense members kept in Ad, Yd */
        memset(U, 0, sizeof(double) * (size_t)r * r);
        for (int t = k->grp_start[g]; t < k->grp_start[g + 1]; ++t) {
            int b = k->grp_blocks[t], s = k->bstart[b + 1] - k->bstart[b];
            double *Y = k->Y, *YT = k->YT;
            /* Y = K_b^-1 C = M C over C's nonzeros, built by columns (YT, contiguous in both YT and M's column),
               then transposed */
            const double *MT = k->inv + k->foff[b];
            memset(YT, 0, sizeof(double) * (size_t)s * r);
            for (int l = 0; l < s; ++l) {
                int u = k->bmem[k->bstart[b] + l];
                const double *Ml = MT + (size_t)l * s;
                for (int c = k->ustart[u]; c < k->ustart[u + 1]; ++c) {
                    double v = k->cv[c];
                    double *yq = YT + (size_t)k->cp_r[c] * s;
                    for (int m = 0; m < s; ++m) yq[m] += Ml[m] * v;
                }
            }
            for (int q = 0; q < r; ++q)
                for (int m = 0; m < s; ++m) Y[(size_t)m * r + q] = YT[(size_t)q * s + m];
            /* U += C^T Y over C's nonzeros, the upper triangle (U's rows p, columns q >= p). A member coupled to
               most of the support (a torque row's multiplier: every joint's control points) is kept for the dense
               product below; the others update U row by row here */
            for (int m = 0; m < s; ++m) {
                int u = k->bmem[k->bstart[b] + m];
                const double *y = Y + (size_t)m * r;
                if (2 * (k->ustart[u + 1] - k->ustart[u]) >= r && r >= DENSE_SUPPORT) {
                    double *ad = k->Ad + (size_t)nd * r;
                    memset(ad, 0, sizeof(double) * (size_t)r);
                    for (int c = k->ustart[u]; c < k->ustart[u + 1]; ++c) ad[k->cp_r[c]] += k->cv[c];
                    memcpy(k->Yd + (size_t)nd * r, y, sizeof(double) * (size_t)r);
                    ++nd;
                    continue;
                }
                for (int c = k->ustart[u]; c < k->ustart[u + 1]; ++c) {
                    double v = k->cv[c];
                    int p0 = k->cp_r[c];
                    double *Ur = U + (size_t)p0 * r;
                    for (int q = p0; q < r; ++q) Ur[q] += v * y[q];
                }
            }
        }
        /* the dense members: U += Ad^T Yd, row by row of U, four members at a time (Yd stays in cache) */
        for (int p = 0; p < r && nd; ++p) {
            double *Ur = U + (size_t)p * r;
            int m = 0;
            for (; m + 4 <= nd; m += 4) {
                const double *y0 = k->Yd + (size_t)m * r, *y1 = y0 + r, *y2 = y1 + r, *y3 = y2 + r;
                double v0 = k->Ad[(size_t)m * r + p], v1 = k->Ad[(size_t)(m + 1) * r + p];
                double v2 = k->Ad[(size_t)(m + 2) * r + p], v3 = k->Ad[(size_t)(m + 3) * r + p];
                for (int q = p; q < r; ++q) Ur[q] += v0 * y0[q] + v1 * y1[q] + v2 * y2[q] + v3 * y3[q];
            }
            for (; m < nd; ++m) {
                const double *y0 = k->Yd + (size_t)m * r;
                double v0 = k->Ad[(size_t)m * r + p];
                for (int q = p; q < r; ++q) Ur[q] += v0 * y0[q];
            }
        }
        /* S -= U into S's lower triangle only, the one its factorisations read (element (i, j), i >= j, at
           S[j * nG + i]); the support's order is not the dense part's, so each pair goes where its larger
           index is the row */
        for (int p = 0; p < r; ++p) {
            const double *Ur = U + (size_t)p * r;
            int i = R[p];
            for (int q = p; q < r; ++q) {
                int j = R[q];
                S[j > i ? (size_t)i * nG + j : (size_t)j * nG + i] -= Ur[q];
            }
        }
    }
    /* the profile factorisation; Bunch-Kaufman from a copy where a pivot is too small */
    memcpy(k->Scopy, S, sizeof(double) * (size_t)nG * nG);
    int p0 = *pos, q0 = *neg;
    int dense_singular = dense_factorise(k, 0.0, 1, pos, neg);
    delta_used = 0.0;
    /* the dense part's right inertia: the control points positive, the unknowns of their own (the rest ties'
       multipliers) negative */
    if (k->convexify && !dense_singular && *neg - q0 != nG - k->lead) {
        double delta = k->delta_last > 0 ? fmax(DELTA_MIN, k->delta_last * DELTA_DEC) : DELTA_FIRST;
        for (;;) {
            *pos = p0; *neg = q0;
            dense_singular = dense_factorise(k, delta, 0, pos, neg);
            if (!dense_singular && *neg - q0 == nG - k->lead) {
                k->delta_last = delta_used = delta;
                break;
            }
            delta *= k->delta_last > 0 ? DELTA_INC : DELTA_INC_FIRST;
            if (delta > DELTA_MAX) {                         /* IPOPT's own perturbation decides */
                *pos = p0; *neg = q0;
                dense_singular = dense_factorise(k, 0.0, 0, pos, neg);
                break;
            }
        }
    }
    return dense_singular ? ERR_SINGULAR : 0;
}

/* x := K^-1 x */
HOT static void apply(const double *M, int s, const double *in, double *out) {    /* M by column, as factorise keeps it */
    for (int m = 0; m < s; ++m) {
        double v = 0.0;
        for (int l = 0; l < s; ++l) v += M[l * s + m] * in[l];
        out[m] = v;
    }
}

HOT static void solve(Kkt *k, double *x) {  /* the coupling values: k->cv, of the factorisation */
    double *xg = k->xg, col[MAX_BLOCK], z[MAX_BLOCK];
    for (int i = 0; i < k->n; ++i) if (k->gidx[i] >= 0) xg[k->gidx[i]] = x[i];
    for (int b = 0; b < k->nb; ++b) {                        /* local solves, and their share of the dense rhs */
        int s = k->bstart[b + 1] - k->bstart[b];
        const int *mem = k->bmem + k->bstart[b];
        for (int m = 0; m < s; ++m) z[m] = x[mem[m]];
        apply(k->inv + k->foff[b], s, z, col);
        for (int m = 0; m < s; ++m)
            for (int c = k->ustart[mem[m]]; c < k->ustart[mem[m] + 1]; ++c) xg[k->cp_g[c]] -= k->cv[c] * col[m];
    }
    if (k->envelope) profile_solve(k->S, k->nG, k->low, k->two, xg);
    else ldl_solve(k->S, k->nG, k->Sperm, k->Skind, xg, k->work);
    for (int b = 0; b < k->nb; ++b) {                        /* back to the local unknowns */
        int s = k->bstart[b + 1] - k->bstart[b];
        const int *mem = k->bmem + k->bstart[b];
        for (int m = 0; m < s; ++m) {
            double v = x[mem[m]];
            for (int c = k->ustart[mem[m]]; c < k->ustart[mem[m] + 1]; ++c) v -= k->cv[c] * xg[k->cp_g[c]];
            z[m] = v;
        }
        apply(k->inv + k->foff[b], s, z, col);
        for (int m = 0; m < s; ++m) x[mem[m]] = col[m];
    }
    for (int i = 0; i < k->n; ++i) if (k->gidx[i] >= 0) x[i] = xg[k->gidx[i]];
}

/* ---- Pardiso's entry points, as IPOPT calls them ------------------------------------------------------------- */
typedef struct { Kkt *kkt; int lead; } Handle;

EXPORT void pardisoinit(void *pt, const int *mtype, const int *solver, int *iparm, double *dparm, int *error) {
    (void)mtype; (void)solver; (void)dparm;
    void **p = (void **)pt;
    p[0] = NULL;
    for (int i = 0; i < 64; ++i) iparm[i] = 0;
    *error = 0;
}

EXPORT void pardiso(void **pt, const int *maxfct, const int *mnum, const int *mtype, const int *phase, const int *n,
                    const double *a, const int *ia, const int *ja, const int *perm, const int *nrhs, int *iparm,
                    const int *msglvl, double *b, double *x, int *error, double *dparm) {
    (void)maxfct; (void)mnum; (void)mtype; (void)perm; (void)msglvl; (void)x; (void)dparm;
    Handle *h = (Handle *)pt[0];
    *error = 0;
    if (*phase < 0) {                                        /* release */
        if (h) { kkt_free(h->kkt); free(h); pt[0] = NULL; }
        return;
    }
    if (!h) {
        h = calloc(1, sizeof *h);
        if (!h) { *error = ERR_MEMORY; ++errors; return; }
        pt[0] = h;
    }
    if (*phase == 11 || *phase == 12 || *phase == 13) {
        kkt_free(h->kkt);
        h->kkt = NULL;
        h->lead = lead_next;
        int rc = analyse(&h->kkt, *n, ia, ja, h->lead);
        if (rc) { *error = rc; h->kkt = NULL; ++errors; return; }
        h->kkt->convexify = convexify_next;
    }
    Kkt *k = h->kkt;
    if (!k) { *error = ERR_STRUCTURE; ++errors; return; }
    if (*phase == 12 || *phase == 13 || *phase == 22 || *phase == 23) {
        int pos = 0, neg = 0;
        int rc = factorise(k, a, &pos, &neg);
        k->factored = rc == 0;
        iparm[13] = 0;                                       /* no perturbed pivots */
        iparm[21] = pos;
        iparm[22] = neg;
        if (rc) { *error = rc; return; }
    }
    if (*phase == 13 || *phase == 23 || *phase == 33) {
        if (!k->factored) { *error = ERR_SINGULAR; return; }
        for (int r = 0; r < *nrhs; ++r) solve(k, b + (size_t)r * k->n);
        iparm[6] = 0;                                        /* no iterative refinement steps */
    }
}
