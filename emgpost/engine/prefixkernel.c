/* The least-squares fits of many N from block prefix sums, compiled: emgpost.engine.prefix's fit loop.
 *
 * ``PrefixMoments.solve`` does this in numpy, a batch of N at a time. The work per N is small (a few hundred
 * pieces of 7 + 4d moments, a banded system of N - 1 rows with three off-diagonals), so numpy spends most of
 * it on temporaries and call overhead: here it is one pass per N, with the same formulas in the same order
 * where the order matters for rounding (the Pascal shift of each piece, the pieces of a span summed in turn,
 * r^p by pow). The banded Cholesky factor is the textbook one and not LAPACK's, so the fits agree with the numpy
 * path's to rounding, not bit for bit (tests/engine/test_prefix_kernel.py).
 *
 * engine/local's windows (a fit of 49 spans about one sample, with bounds on its edges) are here too, for the same
 * reason: each is a few thousand flops behind a hundred numpy calls.
 *
 * Only the Python C API and the buffer protocol are used (no numpy headers): the caller passes C-contiguous
 * float64 and int64 buffers and preallocated outputs, and checks their shapes (emgpost.engine.prefix).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define MAXD 8 /* axes at most (positions: 3; the caller falls back to numpy above this) */
/* the basis: span_polynomials(m) for m = 1..9 (45 spans), the uniform cubics, their moment-to-block map */
#define BASIS (45 * 16 + 16 + 7 * 16)
#define PREFETCH 8 /* spans ahead whose memory is asked for before it is read: the loop waits on memory, not arithmetic */

typedef struct {
    const double *pre; /* (n + k, rows): per block, a zero row and the running sums (prefix.PrefixMoments._build) */
    const int64_t *starts; /* (k + 1,) first sample of each block, then n */
    const int64_t *block;  /* (n,) each sample's block */
    const double *u;       /* (n,) sample parameters, sorted */
    const double *q0, *qn; /* (d,) the pinned end points */
    const double *tables;  /* span_polynomials(m) for m = 1..9, concatenated: (45, 4, 4) [span][a][p] */
    const double *uniform; /* (4, 4) the uniform cubic's table [a][p] */
    const double *gram;    /* (7, 16) a uniform span's block of BᵀWB from its moments */
    int64_t n, k, d, rows;
} Data;

static const double *table_of(const Data *g, int64_t m, int64_t j) {
    /* the 4x4 table [a][p] of span j of m spans, or NULL where it is the uniform one */
    if (m <= 8) return g->tables + 16 * (m * (m - 1) / 2 + j);
    const double *nine = g->tables + 16 * 36; /* span_polynomials(9) */
    if (j < 2) return nine + 16 * j;
    if (j >= m - 2) return nine + 16 * (j - (m - 2) + 7);
    return NULL;
}

static int64_t first_at_or_above(const Data *g, int64_t guess, double x) {
    /* np.searchsorted(u, x, side="left"), searched outward from ``guess`` then by bisection: the answer is usually
       a sample or two from an interpolated guess, so this touches a cache line or two of u instead of a bisection's
       dozen across the array */
    int64_t n = g->n, lo, hi, step = 1;
    guess = guess < 0 ? 0 : (guess > n ? n : guess);
    if (guess < n && g->u[guess] < x) { /* the answer is above guess: u[< lo] < x throughout */
        lo = hi = guess + 1;
        while (hi < n && g->u[hi] < x) {
            lo = hi + 1;
            hi = hi + step > n ? n : hi + step;
            step *= 2;
        }
    } else { /* the answer is at most guess: u[>= hi] >= x throughout */
        lo = hi = guess;
        while (lo > 0 && g->u[lo - 1] >= x) {
            hi = lo - 1;
            lo = lo - step < 0 ? 0 : lo - step;
            step *= 2;
        }
    }
    while (lo < hi) { /* the answer lies in [lo, hi] */
        int64_t mid = lo + (hi - lo) / 2;
        if (g->u[mid] < x) lo = mid + 1;
        else hi = mid;
    }
    return lo;
}

static int64_t guess_of(const Data *g, double x) {
    /* where u crosses x, interpolated in the block that holds x (blocks are equal widths of u) */
    double at = x * (double)g->k;
    int64_t b = (int64_t)at;
    b = b < 0 ? 0 : (b >= g->k ? g->k - 1 : b);
    return g->starts[b] + (int64_t)((at - (double)b) * (double)(g->starts[b + 1] - g->starts[b]));
}

static int64_t bound_of(const Data *g, int64_t m, int64_t j) {
    /* PrefixMoments.starts: the first sample with u*M >= j (0 <= j <= M), n for j = M */
    if (j == m) return g->n;
    double mf = (double)m, jf = (double)j;
    int64_t at = first_at_or_above(g, guess_of(g, jf / mf), jf / mf);
    for (int pass = 0; pass < 2; pass++) { /* j/M is rounded: where u*M itself crosses j, as floor(u*M) does */
        int down = at > 0 && g->u[at - 1] * mf >= jf;
        int up = at < g->n && g->u[at < g->n ? at : g->n - 1] * mf < jf;
        if (!down && !up) break;
        at = at - down + up;
    }
    return at;
}

static void span_bounds(const Data *g, int64_t m, int64_t *b) {
    for (int64_t j = 0; j <= m; j++) {
        if (j + PREFETCH <= m) __builtin_prefetch(g->u + guess_of(g, (double)(j + PREFETCH) / (double)m));
        b[j] = bound_of(g, m, j);
    }
}

static void prefetch_rows(const Data *g, int64_t a) {
    /* the prefix row a span starting at sample a reads first (its block's row at a), and the block index */
    if (a >= g->n) return;
    const double *row = g->pre + (a + g->block[a]) * g->rows;
    for (int64_t r = 0; r < g->rows; r += 8) __builtin_prefetch(row + r);
    __builtin_prefetch(row + g->rows - 1);
}

#define INLINE static inline __attribute__((always_inline))

INLINE void span_moments(const Data *g, const int64_t d, int64_t m, int64_t j, int64_t a, int64_t z, const double *rp,
                         double *mom, double *qmom) {
    /* Σ w τ^p (p <= 6) into mom[7], Σ w τ^p q_i (p <= 3) into qmom[4 * d] ([p][i]), over the samples [a, z) */
    const int64_t rows = 7 + 4 * d, k = g->k;
    double sums[7 + 4 * MAXD], v[7], qv[4 * MAXD];
    memset(sums, 0, sizeof(double) * (size_t)rows);
    if (z > a) {
        double step = (double)k / (double)m;
        for (int64_t blk = g->block[a]; blk <= g->block[z - 1]; blk++) {
            int64_t lo = g->starts[blk] > a ? g->starts[blk] : a;
            int64_t hi = g->starts[blk + 1] < z ? g->starts[blk + 1] : z;
            const double *top = g->pre + (hi + blk) * rows, *bot = g->pre + (lo + blk) * rows;
            double s = ((double)blk + 0.5) - (double)j * step;
            for (int r = 0; r < 7; r++) v[r] = top[r] - bot[r];
            for (int64_t r = 0; r < 4 * d; r++) qv[r] = top[7 + r] - bot[7 + r];
            sums[0] += v[0];
            for (int64_t i = 0; i < d; i++) sums[7 + i] += qv[i];
            /* the Pascal recurrence v_i <- s v_i + v_(i+1): after p steps v_0 = Σ w (y + s)^p */
            for (int p = 1; p < 7; p++) {
                for (int i = 0; i < 7 - p; i++) v[i] = v[i] * s + v[i + 1];
                sums[p] += v[0];
                if (p < 4) {
                    for (int i = 0; i < 4 - p; i++)
                        for (int64_t x = 0; x < d; x++) qv[i * d + x] = qv[i * d + x] * s + qv[(i + 1) * d + x];
                    for (int64_t x = 0; x < d; x++) sums[7 + d * p + x] += qv[x];
                }
            }
        }
    }
    for (int p = 0; p < 7; p++) mom[p] = sums[p] * rp[p];
    for (int p = 0; p < 4; p++)
        for (int64_t x = 0; x < d; x++) qmom[p * d + x] = sums[7 + d * p + x] * rp[p];
}

INLINE void span_block(const Data *g, const int64_t d, const double *tab, const double *mom, const double *qmom,
                       double *blk, double *rhs) {
    /* a span's block of BᵀWB (its upper triangle, blk[a * 4 + b] for b >= a) and its part of BᵀWq (rhs[a * d + x]) */
    const double *c = tab ? tab : g->uniform;
    for (int a = 0; a < 4; a++)
        for (int b = a; b < 4; b++) {
            double acc = 0.0;
            if (tab) {
                for (int p = 0; p < 4; p++) {
                    double row = 0.0;
                    for (int q = 0; q < 4; q++) row += mom[p + q] * c[b * 4 + q];
                    acc += c[a * 4 + p] * row;
                }
            } else {
                for (int p = 0; p < 7; p++) acc += mom[p] * g->gram[p * 16 + a * 4 + b];
            }
            blk[a * 4 + b] = acc;
        }
    for (int a = 0; a < 4; a++)
        for (int64_t x = 0; x < d; x++) {
            double acc = 0.0;
            for (int p = 0; p < 4; p++) acc += c[a * 4 + p] * qmom[p * d + x];
            rhs[a * d + x] = acc;
        }
}

INLINE void add_span(const Data *g, const int64_t d, const double *tab, const double *mom, const double *qmom,
                     double *h[4], double *rhs, int64_t col) {
    /* span's block of BᵀWB into the band h[o][i] = H(i, i + o) and its part of BᵀWq into rhs, at control point col */
    double blk[16], part[4 * MAXD];
    span_block(g, d, tab, mom, qmom, blk, part);
    for (int a = 0; a < 4; a++) {
        for (int b = a; b < 4; b++) h[b - a][col + a] += blk[a * 4 + b];
        for (int64_t x = 0; x < d; x++) rhs[(col + a) * d + x] += part[a * d + x];
    }
}

INLINE double band_solve(int64_t size, double *u[4], const double *rhs, const int64_t cols, const int *known,
                         double *inv, double *out) {
    /* Cholesky H = UᵀU of a symmetric band of width 3 (H(r, r + o) in u[o][r], overwritten by U(r, r + o)), then
       UᵀU x = rhs for ``cols`` right-hand sides side by side (rows of ``cols``), into out; 1 / U(i, i) into inv[i].
       Returns the condition bound from the pivots of the rows not ``known`` (every row where known is NULL), inf if
       H is not positive definite. */
    double pmax = 0.0, pmin = INFINITY;
    for (int64_t j = 0; j < size; j++) {
        int64_t first = j >= 3 ? j - 3 : 0;
        for (int64_t i = first; i < j; i++) {
            double s = u[j - i][i];
            for (int64_t l = first; l < i; l++) s -= u[i - l][l] * u[j - l][l];
            u[j - i][i] = s * inv[i];
        }
        double s = u[0][j];
        for (int64_t l = first; l < j; l++) s -= u[j - l][l] * u[j - l][l];
        if (!(s > 0.0)) return INFINITY;
        double piv = sqrt(s);
        inv[j] = 1.0 / piv;
        u[0][j] = piv;
        if (!known || !known[j]) {
            if (piv > pmax) pmax = piv;
            if (piv < pmin) pmin = piv;
        }
    }
    /* the right-hand sides side by side, so that their substitutions overlap */
    for (int64_t j = 0; j < size; j++) { /* Uᵀ y = b */
        int64_t first = j >= 3 ? j - 3 : 0;
        for (int64_t c = 0; c < cols; c++) {
            double s = rhs[j * cols + c];
            for (int64_t l = first; l < j; l++) s -= u[j - l][l] * out[l * cols + c];
            out[j * cols + c] = s * inv[j];
        }
    }
    for (int64_t j = size - 1; j >= 0; j--) { /* U x = y */
        int64_t last = j + 3 < size ? j + 3 : size - 1;
        for (int64_t c = 0; c < cols; c++) {
            double s = out[j * cols + c];
            for (int64_t l = j + 1; l <= last; l++) s -= u[l - j][j] * out[l * cols + c];
            out[j * cols + c] = s * inv[j];
        }
    }
    double ratio = pmax / pmin;
    return ratio * ratio;
}

INLINE double fit_one_d(const Data *g, const int64_t d, int64_t big_n, double *work, double *p) {
    /* the fit with N + 1 control points into p ((N + 1) x d); its condition bound */
    int64_t m = big_n - 2, width = big_n + 1;
    int64_t *bounds = (int64_t *)work;
    double *h[4];
    double *base = work + (m + 1);
    for (int o = 0; o < 4; o++) h[o] = base + o * width;
    double *rhs = base + 4 * width, *mom = rhs + width * d, *qmom = mom + 7, *inv = qmom + 4 * d;
    memset(base, 0, sizeof(double) * (size_t)(width * (4 + d)));
    span_bounds(g, m, bounds);
    double rp[7]; /* r^p, r = M/K: the span moments' scale, by pow as numpy's power takes it */
    for (int p = 0; p < 7; p++) rp[p] = pow((double)m / (double)g->k, (double)p);
    for (int64_t j = 0; j < PREFETCH && j < m; j++) __builtin_prefetch(g->block + bounds[j]);
    for (int64_t j = 0; j < m; j++) {
        if (j + PREFETCH < m) prefetch_rows(g, bounds[j + PREFETCH]);
        if (j + 2 * PREFETCH < m) __builtin_prefetch(g->block + bounds[j + 2 * PREFETCH]);
        span_moments(g, d, m, j, bounds[j], bounds[j + 1], rp, mom, qmom);
        add_span(g, d, table_of(g, m, j), mom, qmom, h, rhs, j);
    }
    for (int64_t o = 1; o < 4; o++)
        for (int64_t x = 0; x < d; x++) {
            rhs[o * d + x] -= h[o][0] * g->q0[x];
            rhs[(big_n - o) * d + x] -= h[o][big_n - o] * g->qn[x];
        }
    for (int64_t x = 0; x < d; x++) {
        p[x] = g->q0[x];
        p[big_n * d + x] = g->qn[x];
    }
    double *interior[4] = {h[0] + 1, h[1] + 1, h[2] + 1, h[3] + 1}; /* rows 1..N-1: the end points are pinned */
    double cond = band_solve(big_n - 1, interior, rhs + d, d, NULL, inv, p + d);
    if (isinf(cond))
        for (int64_t i = d; i < big_n * d; i++) p[i] = NAN;
    return cond;
}

static double fit_one(const Data *g, int64_t big_n, double *work, double *p) {
    /* positions (three axes) get a copy of the loop with d fixed, which the compiler unrolls */
    return g->d == 3 ? fit_one_d(g, 3, big_n, work, p) : fit_one_d(g, g->d, big_n, work, p);
}

typedef struct {
    Py_buffer view;
    int held;
} Buf;

static int take(PyObject *obj, Buf *b, const char *format, Py_ssize_t count, int writable, const char *name) {
    /* a C-contiguous buffer of ``count`` items of ``format`` ("d" or "q") */
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0) return -1;
    b->held = 1;
    const char *f = b->view.format ? b->view.format : "B";
    if (f[0] == '<' || f[0] == '=' || f[0] == '@') f++;
    int ok = b->view.itemsize == 8 && (f[0] == format[0] || (format[0] == 'q' && f[0] == 'l')) && f[1] == 0;
    if (!ok || (count >= 0 && b->view.len != count * 8)) {
        PyErr_Format(PyExc_ValueError, "prefixkernel: %s must be %zd C-contiguous %s", name, count,
                     format[0] == 'd' ? "float64" : "int64");
        return -1;
    }
    return 0;
}

static int take_prefix(PyObject *const *o, Buf *b, long long k, int64_t min_n, Data *g) {
    /* what every fit reads, o[0..4] = pre, starts, block, u, q0, into b[0..4] and g (the sizes and those pointers) */
    if (take(o[3], &b[3], "d", -1, 0, "u") < 0 || take(o[4], &b[4], "d", -1, 0, "q0") < 0) return -1;
    g->n = b[3].view.len / 8;
    g->d = b[4].view.len / 8;
    g->k = k;
    g->rows = 7 + 4 * g->d;
    if (g->d < 1 || g->d > MAXD || g->k < 1 || g->n < min_n) {
        PyErr_SetString(PyExc_ValueError, min_n < 2 ? "prefixkernel: 1 to 8 axes, at least one block and one sample"
                                                    : "prefixkernel: 1 to 8 axes, at least one block and two samples");
        return -1;
    }
    if (take(o[0], &b[0], "d", (g->n + g->k) * g->rows, 0, "pre") < 0 ||
        take(o[1], &b[1], "q", g->k + 1, 0, "starts") < 0 || take(o[2], &b[2], "q", g->n, 0, "block") < 0)
        return -1;
    g->pre = b[0].view.buf;
    g->starts = b[1].view.buf;
    g->block = b[2].view.buf;
    g->u = b[3].view.buf;
    g->q0 = b[4].view.buf;
    return 0;
}

static void use_basis(Data *g, const Buf *basis) {
    /* the tables, the uniform cubic and its Gram map, as one buffer (BASIS doubles) */
    g->tables = basis->view.buf;
    g->uniform = g->tables + 45 * 16;
    g->gram = g->uniform + 16;
}

static PyObject *fit_batch(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *o[11];
    long long k;
    if (!PyArg_ParseTuple(args, "OOOOOOOOLOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6], &o[7], &k, &o[9],
                          &o[10]))
        return NULL;
    Buf b[11] = {0};
    PyObject *result = NULL;
    double *work = NULL;
    Data g;
    if (take_prefix(o, b, k, 2, &g) < 0 || take(o[5], &b[5], "d", g.d, 0, "qn") < 0 ||
        take(o[6], &b[6], "q", -1, 0, "ns") < 0 || take(o[7], &b[7], "d", BASIS, 0, "basis") < 0)
        goto done;
    Py_ssize_t count = b[6].view.len / 8;
    const int64_t *ns = (const int64_t *)b[6].view.buf;
    int64_t total = 0, top = 0;
    for (Py_ssize_t i = 0; i < count; i++) {
        if (ns[i] < 3 || ns[i] - 2 > g.n) {
            PyErr_SetString(PyExc_ValueError, "prefixkernel: every N must be at least 3 and at most n + 1");
            goto done;
        }
        total += ns[i] + 1;
        if (ns[i] > top) top = ns[i];
    }
    if (take(o[9], &b[9], "d", total * g.d, 1, "p") < 0 || take(o[10], &b[10], "d", count, 1, "cond") < 0) goto done;
    g.qn = b[5].view.buf;
    use_basis(&g, &b[7]);
    work = malloc(sizeof(double) * (size_t)((top + 1) * (6 + g.d) + 7 + 4 * g.d + 8));
    if (!work) {
        PyErr_NoMemory();
        goto done;
    }
    double *p = b[9].view.buf, *cond = b[10].view.buf;
    Py_BEGIN_ALLOW_THREADS;
    int64_t off = 0;
    for (Py_ssize_t i = 0; i < count; i++) {
        cond[i] = fit_one(&g, ns[i], work, p + off * g.d);
        off += ns[i] + 1;
    }
    Py_END_ALLOW_THREADS;
    result = Py_None;
    Py_INCREF(result);
done:
    free(work);
    for (int i = 0; i < 11; i++)
        if (b[i].held) PyBuffer_Release(&b[i].view);
    return result;
}

static PyObject *moments(PyObject *self, PyObject *args) {
    /* PrefixMoments.moments: Σ w τ^p (p <= 6) and Σ w τ^p q (p <= 3) of the spans j_of of M m_of holding the
       samples [a, z), into mom (S, 7) and qmom (S, 4, d) */
    (void)self;
    PyObject *o[12];
    long long k;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOLOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6], &o[7], &o[8], &k,
                          &o[10], &o[11]))
        return NULL;
    Buf b[12] = {0};
    PyObject *result = NULL;
    Data g;
    if (take_prefix(o, b, k, 1, &g) < 0 || take(o[5], &b[5], "q", -1, 0, "a") < 0) goto done;
    Py_ssize_t count = b[5].view.len / 8;
    if (take(o[6], &b[6], "q", count, 0, "z") < 0 || take(o[7], &b[7], "q", count, 0, "m_of") < 0 ||
        take(o[8], &b[8], "q", count, 0, "j_of") < 0 || take(o[10], &b[10], "d", count * 7, 1, "mom") < 0 ||
        take(o[11], &b[11], "d", count * 4 * g.d, 1, "qmom") < 0)
        goto done;
    const int64_t *a = b[5].view.buf, *z = b[6].view.buf, *m_of = b[7].view.buf, *j_of = b[8].view.buf;
    for (Py_ssize_t i = 0; i < count; i++)
        if (a[i] < 0 || z[i] > g.n || m_of[i] < 1 || (z[i] > a[i] && (a[i] >= g.n || z[i] < 1))) {
            PyErr_SetString(PyExc_ValueError, "prefixkernel: a span's samples lie outside the demonstration");
            goto done;
        }
    double *mom = b[10].view.buf, *qmom = b[11].view.buf;
    Py_BEGIN_ALLOW_THREADS;
    int64_t last = -1;
    double rp[7];
    for (Py_ssize_t i = 0; i < count; i++) {
        if (m_of[i] != last) { /* r^p of the span's M (pairs of one M come together) */
            last = m_of[i];
            for (int p = 0; p < 7; p++) rp[p] = pow((double)last / (double)g.k, (double)p);
        }
        if (g.d == 3)
            span_moments(&g, 3, m_of[i], j_of[i], a[i], z[i], rp, mom + 7 * i, qmom + 12 * i);
        else
            span_moments(&g, g.d, m_of[i], j_of[i], a[i], z[i], rp, mom + 7 * i, qmom + 4 * g.d * i);
    }
    Py_END_ALLOW_THREADS;
    result = Py_None;
    Py_INCREF(result);
done:
    for (int i = 0; i < 12; i++)
        if (b[i].held) PyBuffer_Release(&b[i].view);
    return result;
}

/* engine/local's windows: HALF spans either side of the sample's, EDGE spans beyond each edge */
#define HALF 24
#define EDGE 3
#define COUNT (2 * HALF + 1)
#define NE (COUNT + 2 * EDGE)
#define YW (COUNT + 3)
#define GN (3 + 2 * EDGE)

static double inverse_diagonal(double gram[GN][GN], double *diag) {
    /* diag(G⁻¹) of the symmetric G (local._inverse_diagonal's rule): nan where G is not positive definite or its
       1-norm condition number is above 1e9. Returns that condition number (inf where not positive definite). */
    double l[GN][GN] = {{0}}, inv[GN][GN];
    for (int j = 0; j < GN; j++) {
        double s = gram[j][j];
        for (int k = 0; k < j; k++) s -= l[j][k] * l[j][k];
        if (!(s > 0.0)) {
            for (int i = 0; i < GN; i++) diag[i] = NAN;
            return INFINITY;
        }
        l[j][j] = sqrt(s);
        for (int i = j + 1; i < GN; i++) {
            double t = gram[i][j];
            for (int k = 0; k < j; k++) t -= l[i][k] * l[j][k];
            l[i][j] = t / l[j][j];
        }
    }
    for (int c = 0; c < GN; c++) { /* column c of G⁻¹: L Lᵀ x = e_c */
        double y[GN];
        for (int i = 0; i < GN; i++) {
            double t = i == c ? 1.0 : 0.0;
            for (int k = 0; k < i; k++) t -= l[i][k] * y[k];
            y[i] = t / l[i][i];
        }
        for (int i = GN - 1; i >= 0; i--) {
            double t = y[i];
            for (int k = i + 1; k < GN; k++) t -= l[k][i] * inv[k][c];
            inv[i][c] = t / l[i][i];
        }
    }
    double ng = 0.0, ni = 0.0;
    for (int i = 0; i < GN; i++) {
        double rg = 0.0, ri = 0.0;
        for (int c = 0; c < GN; c++) {
            rg += fabs(gram[i][c]);
            ri += fabs(inv[i][c]);
        }
        ng = rg > ng ? rg : ng;
        ni = ri > ni ? ri : ni;
    }
    double cond = ng * ni;
    for (int i = 0; i < GN; i++) diag[i] = cond <= 1e9 ? inv[i][i] : NAN;
    return cond;
}

typedef struct {
    const double *qt, *c0, *c1, *c2, *centre; /* q (d, n); running sums of w, w (q - centre), w |q - centre|² */
    double root_e;                             /* √J1 of the straight line between the pinned ends */
} Edges;

INLINE void band_times(double band[4][YW], const double *x, int64_t cols, double *out) {
    /* out = H x for the symmetric H of the upper band band[o][r] = H(r, r + o), x and out (YW, cols) */
    for (int r = 0; r < YW; r++)
        for (int64_t c = 0; c < cols; c++) out[r * cols + c] = band[0][r] * x[r * cols + c];
    for (int o = 1; o < 4; o++)
        for (int r = 0; r + o < YW; r++)
            for (int64_t c = 0; c < cols; c++) {
                out[r * cols + c] += band[o][r] * x[(r + o) * cols + c];
                out[(r + o) * cols + c] += band[o][r] * x[r * cols + c];
            }
}

INLINE void window_spans(const Data *g, const int64_t d, int64_t m, int64_t j0, double blk[NE][16],
                         double part[NE][4 * MAXD], int64_t *first, int64_t *end) {
    /* each span of the window and of its edges (j0 - EDGE ..): its normal-equation block and right-hand side, and
       its samples [first, end) (none for a span beyond the demonstration's) */
    double mom[7], qmom[4 * MAXD], rp[7];
    for (int p = 0; p < 7; p++) rp[p] = pow((double)m / (double)g->k, (double)p);
    /* The window's memory (its spans' bounds in u, their blocks, their prefix rows) lies far apart in arrays of
       the demonstration's size: each level is asked for at once before it is read, so the misses overlap. */
    int64_t at[NE + 1];
    for (int t = 0; t <= NE; t++) {
        int64_t sp = j0 - EDGE + t;
        sp = sp < 0 ? 0 : (sp > m ? m : sp);
        at[t] = sp; /* the span index for now */
        if (sp < m) __builtin_prefetch(g->u + guess_of(g, (double)sp / (double)m));
    }
    for (int t = 0; t <= NE; t++) at[t] = bound_of(g, m, at[t]);
    for (int t = 0; t <= NE; t++)
        if (at[t] < g->n) __builtin_prefetch(g->block + at[t]);
    for (int t = 0; t <= NE; t++) prefetch_rows(g, at[t]);
    for (int t = 0; t < NE; t++) {
        int64_t sp = j0 - EDGE + t, lo = at[t], hi = at[t + 1];
        int valid = sp >= 0 && sp < m;
        first[t] = valid ? lo : 0;
        end[t] = valid ? hi : 0;
        span_moments(g, d, m, valid ? sp : 0, first[t], end[t], rp, mom, qmom);
        span_block(g, d, valid ? table_of(g, m, sp) : NULL, mom, qmom, blk[t], part[t]);
    }
}

INLINE void edge_points(const Data *g, const Edges *ed, const int64_t d, double blk[NE][16], const int64_t *first,
                        const int64_t *end, int side, int *known, double *value, double *bound) {
    /* one edge's three control points (side 0: the window's first, 1: its last), known: the mean of the samples
       of the edge's 2 EDGE spans, within radius √|(Gram⁻¹)ii| of it */
    const int64_t cols = d + 1;
    int t0 = side ? COUNT : 0, c0 = side ? COUNT : 0; /* the edge's spans and its three control points */
    double gram[GN][GN] = {{0}}, diag[GN];
    for (int t = 0; t < 2 * EDGE; t++)
        for (int a = 0; a < 4; a++)
            for (int b = a; b < 4; b++) {
                gram[t + a][t + b] += blk[t0 + t][a * 4 + b];
                if (b > a) gram[t + b][t + a] += blk[t0 + t][a * 4 + b];
            }
    inverse_diagonal(gram, diag);
    int64_t lo = first[t0], hi = end[t0 + 2 * EDGE - 1];
    double s0 = ed->c0[hi] - ed->c0[lo], s2 = ed->c2[hi] - ed->c2[lo], dot = 0.0, mean[MAXD];
    for (int64_t xx = 0; xx < d; xx++) {
        double s1 = ed->c1[xx * (g->n + 1) + hi] - ed->c1[xx * (g->n + 1) + lo];
        mean[xx] = s1 / s0;
        dot += s1 * mean[xx];
    }
    double spread = (s2 - dot > 0.0 ? s2 - dot : 0.0) + 1e-12 * (1.0 + fabs(s2));
    if (isnan(s2 - dot)) spread = NAN;
    double radius = ed->root_e + sqrt(spread);
    for (int i = 0; i < 3; i++) {
        known[c0 + i] = 1;
        for (int64_t xx = 0; xx < d; xx++) value[(c0 + i) * cols + xx] = ed->centre[xx] + mean[xx];
        bound[c0 + i] = radius * sqrt(fabs(diag[3 + i]));
    }
}

INLINE double window_one(const Data *g, const Edges *ed, const int64_t d, int64_t big_n, int64_t j, double *e) {
    /* local.LocalCheck._margins for one (N, sample j), up to the margin itself: the window fit's error at j into
       e[0..d-1], the bound of the edge control points' pull on it (before SAFETY L) into e[d]; returns the window
       system's condition bound (inf, and nan errors, where it is not positive definite) */
    int64_t m = big_n - 2;
    double x = g->u[j] * (double)m;
    int64_t sigma = (int64_t)floor(x);
    sigma = sigma < m - 1 ? sigma : m - 1;
    double tau = x - (double)sigma;
    int64_t j0 = sigma - HALF;
    j0 = j0 < 0 ? 0 : (j0 > m - COUNT ? m - COUNT : j0);
    if (j0 < EDGE) j0 = 0; /* an edge needs EDGE spans beyond it, else the window starts at the pinned end */
    if (j0 + COUNT > m - EDGE) j0 = m - COUNT;
    double blk[NE][16], part[NE][4 * MAXD];
    int64_t first[NE], end[NE];
    window_spans(g, d, m, j0, blk, part, first, end);
    double band[4][YW] = {{0}}, rhs[YW * (MAXD + 1)] = {0};
    const int64_t cols = d + 1;
    for (int t = EDGE; t < EDGE + COUNT; t++) { /* the window's normal equations over its YW control points */
        int s0 = t - EDGE;
        for (int a = 0; a < 4; a++) {
            for (int b = a; b < 4; b++) band[b - a][s0 + a] += blk[t][a * 4 + b];
            for (int64_t xx = 0; xx < d; xx++) rhs[(s0 + a) * cols + xx] += part[t][a * d + xx];
        }
    }
    int known[YW] = {0};
    double value[YW * (MAXD + 1)] = {0}, bound[YW] = {0};
    int left = j0 > 0, right = j0 + COUNT < m;
    for (int side = 0; side < 2; side++)
        if (side ? right : left) edge_points(g, ed, d, blk, first, end, side, known, value, bound);
    if (!left) {
        known[0] = 1;
        for (int64_t xx = 0; xx < d; xx++) value[xx] = g->q0[xx];
    }
    if (!right) {
        known[YW - 1] = 1;
        for (int64_t xx = 0; xx < d; xx++) value[(YW - 1) * cols + xx] = g->qn[xx];
    }
    double pull[YW * (MAXD + 1)];
    band_times(band, value, cols, pull); /* the known control points' part, to the right-hand side */
    for (int r = 0; r < YW; r++)
        for (int64_t xx = 0; xx < d; xx++) rhs[r * cols + xx] -= pull[r * cols + xx];
    const double *tab = table_of(g, m, sigma);
    tab = tab ? tab : g->uniform;
    int at0 = (int)(sigma - j0);
    double beta[YW] = {0};
    for (int a = 0; a < 4; a++) beta[at0 + a] = ((tab[a * 4 + 3] * tau + tab[a * 4 + 2]) * tau + tab[a * 4 + 1]) * tau +
                                                 tab[a * 4 + 0];
    /* the masked system: the known control points' rows and columns as identity, then solved for the free ones
       (d columns) and for the sample's basis row (one more column) */
    double h0[4][YW], mk[4][YW], inv[YW], sol[YW * (MAXD + 1)];
    for (int o = 0; o < 4; o++)
        for (int r = 0; r < YW; r++) h0[o][r] = band[o][r];
    for (int r = 0; r < YW; r++) {
        mk[0][r] = known[r] ? 1.0 : band[0][r];
        for (int o = 1; o < 4; o++) mk[o][r] = r + o < YW && !known[r] && !known[r + o] ? band[o][r] : 0.0;
        for (int64_t xx = 0; xx < d; xx++)
            if (known[r]) rhs[r * cols + xx] = value[r * cols + xx];
        rhs[r * cols + d] = known[r] ? 0.0 : beta[r];
    }
    double *band_of[4] = {mk[0], mk[1], mk[2], mk[3]};
    double cond = band_solve(YW, band_of, rhs, cols, known, inv, sol);
    if (isinf(cond)) {
        for (int64_t xx = 0; xx <= d; xx++) e[xx] = NAN;
        return INFINITY;
    }
    double yy[YW], gp[YW], err = 0.0;
    for (int r = 0; r < YW; r++) yy[r] = known[r] ? 0.0 : sol[r * cols + d];
    band_times(h0, yy, 1, gp); /* each edge control point's pull on the sample */
    for (int r = 0; r < YW; r++)
        if (known[r]) err += fabs(gp[r]) * bound[r];
    for (int64_t xx = 0; xx < d; xx++) {
        double acc = 0.0;
        for (int r = 0; r < YW; r++) acc += beta[r] * sol[r * cols + xx];
        e[xx] = acc - ed->qt[xx * g->n + j];
    }
    e[d] = err;
    return cond;
}

static PyObject *windows(PyObject *self, PyObject *args) {
    /* windows(pre, starts, block, u, q0, qn, basis, k, qt, c0, c1, c2, centre, root_e, ns, js, e, err, cond) */
    (void)self;
    PyObject *o[19];
    long long k;
    double root_e;
    if (!PyArg_ParseTuple(args, "OOOOOOOLOOOOOdOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6], &k, &o[8],
                          &o[9], &o[10], &o[11], &o[12], &root_e, &o[14], &o[15], &o[16], &o[17], &o[18]))
        return NULL;
    Buf b[19] = {0};
    PyObject *result = NULL;
    Data g;
    if (take_prefix(o, b, k, 2, &g) < 0 || take(o[5], &b[5], "d", g.d, 0, "qn") < 0 ||
        take(o[6], &b[6], "d", BASIS, 0, "basis") < 0 || take(o[8], &b[8], "d", g.d * g.n, 0, "qt") < 0 ||
        take(o[9], &b[9], "d", g.n + 1, 0, "c0") < 0 || take(o[10], &b[10], "d", g.d * (g.n + 1), 0, "c1") < 0 ||
        take(o[11], &b[11], "d", g.n + 1, 0, "c2") < 0 || take(o[12], &b[12], "d", g.d, 0, "centre") < 0 ||
        take(o[14], &b[14], "q", -1, 0, "ns") < 0)
        goto done;
    Py_ssize_t count = b[14].view.len / 8;
    if (take(o[15], &b[15], "q", count, 0, "js") < 0 || take(o[16], &b[16], "d", g.d * count, 1, "e") < 0 ||
        take(o[17], &b[17], "d", count, 1, "err") < 0 || take(o[18], &b[18], "d", count, 1, "cond") < 0)
        goto done;
    const int64_t *ns = b[14].view.buf, *js = b[15].view.buf;
    for (Py_ssize_t i = 0; i < count; i++)
        if (ns[i] - 2 < COUNT + 2 * EDGE || ns[i] - 2 > g.n || js[i] < 0 || js[i] >= g.n) {
            PyErr_SetString(PyExc_ValueError, "prefixkernel: a window needs N - 2 >= 55 spans and a sample index");
            goto done;
        }
    g.qn = b[5].view.buf;
    use_basis(&g, &b[6]);
    Edges ed = {.qt = b[8].view.buf, .c0 = b[9].view.buf, .c1 = b[10].view.buf, .c2 = b[11].view.buf,
                .centre = b[12].view.buf, .root_e = root_e};
    double *e = b[16].view.buf, *err = b[17].view.buf, *cond = b[18].view.buf;
    Py_BEGIN_ALLOW_THREADS;
    for (Py_ssize_t i = 0; i < count; i++) {
        double one[MAXD + 1];
        cond[i] = g.d == 3 ? window_one(&g, &ed, 3, ns[i], js[i], one) : window_one(&g, &ed, g.d, ns[i], js[i], one);
        for (int64_t xx = 0; xx < g.d; xx++) e[xx * count + i] = one[xx];
        err[i] = one[g.d];
    }
    Py_END_ALLOW_THREADS;
    result = Py_None;
    Py_INCREF(result);
done:
    for (int i = 0; i < 19; i++)
        if (b[i].held) PyBuffer_Release(&b[i].view);
    return result;
}

INLINE void build_blocks(const double *u, const double *w, const double *qt, const int64_t *starts, int64_t k,
                         int64_t n, const int64_t d, double *pre) {
    const int64_t rows = 7 + 4 * d;
    for (int64_t blk = 0; blk < k; blk++) {
        double *row = pre + (starts[blk] + blk) * rows;
        double acc[7 + 4 * MAXD];
        for (int64_t r = 0; r < rows; r++) acc[r] = row[r] = 0.0;
        for (int64_t i = starts[blk]; i < starts[blk + 1]; i++) {
            double y = u[i] * (double)k - ((double)blk + 0.5), val[7];
            val[0] = w[i];
            for (int p = 1; p < 7; p++) val[p] = val[p - 1] * y;
            row += rows;
            for (int p = 0; p < 7; p++) row[p] = acc[p] += val[p];
            for (int p = 0; p < 4; p++)
                for (int64_t x = 0; x < d; x++) row[7 + d * p + x] = acc[7 + d * p + x] += val[p] * qt[x * n + i];
        }
    }
}

static PyObject *build(PyObject *self, PyObject *args) {
    /* PrefixMoments._build's prefix sums: per block b, a zero row at starts[b] + b, then the running sums of
       [w y^p (p <= 6), w y^p q_i (p <= 3, then axis i)] up to each sample, y = u K - b - 1/2 */
    (void)self;
    PyObject *o[5];
    long long k;
    if (!PyArg_ParseTuple(args, "OOOOLO", &o[0], &o[1], &o[2], &o[3], &k, &o[4])) return NULL;
    Buf b[5] = {0};
    PyObject *result = NULL;
    if (take(o[0], &b[0], "d", -1, 0, "u") < 0) goto done;
    int64_t n = b[0].view.len / 8;
    if (take(o[1], &b[1], "d", n, 0, "w") < 0 || take(o[2], &b[2], "d", -1, 0, "qt") < 0) goto done;
    int64_t d = n ? b[2].view.len / 8 / n : 0, rows = 7 + 4 * d;
    if (k < 1 || n < 1 || d < 1 || d > MAXD || d * n * 8 != b[2].view.len) {
        PyErr_SetString(PyExc_ValueError, "prefixkernel: qt must be (d, n) with 1 <= d <= 8, and at least one block");
        goto done;
    }
    if (take(o[3], &b[3], "q", k + 1, 0, "starts") < 0 || take(o[4], &b[4], "d", (n + k) * rows, 1, "pre") < 0)
        goto done;
    const double *u = b[0].view.buf, *w = b[1].view.buf, *qt = b[2].view.buf;
    const int64_t *starts = b[3].view.buf;
    double *pre = b[4].view.buf;
    Py_BEGIN_ALLOW_THREADS;
    if (d == 3)
        build_blocks(u, w, qt, starts, k, n, 3, pre);
    else
        build_blocks(u, w, qt, starts, k, n, d, pre);
    Py_END_ALLOW_THREADS;
    result = Py_None;
    Py_INCREF(result);
done:
    for (int i = 0; i < 5; i++)
        if (b[i].held) PyBuffer_Release(&b[i].view);
    return result;
}

static PyObject *errors(PyObject *self, PyObject *args) {
    /* PrefixMoments.errors: e = s(u_i) - q_i of each fit at the samples idx, into out (d, B, len(idx)) */
    (void)self;
    PyObject *o[8];
    if (!PyArg_ParseTuple(args, "OOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6], &o[7])) return NULL;
    Buf b[8] = {0};
    PyObject *result = NULL;
    if (take(o[0], &b[0], "d", -1, 0, "u") < 0 || take(o[1], &b[1], "d", -1, 0, "qt") < 0 ||
        take(o[2], &b[2], "d", -1, 0, "p") < 0 || take(o[3], &b[3], "q", -1, 0, "off") < 0)
        goto done;
    int64_t n = b[0].view.len / 8, d = n ? b[1].view.len / 8 / n : 0, count = b[3].view.len / 8;
    if (d < 1 || d * n * 8 != b[1].view.len) {
        PyErr_SetString(PyExc_ValueError, "prefixkernel: qt must be (d, n)");
        goto done;
    }
    if (take(o[4], &b[4], "q", count, 0, "ns") < 0 || take(o[5], &b[5], "d", BASIS, 0, "basis") < 0 ||
        take(o[6], &b[6], "q", -1, 0, "idx") < 0)
        goto done;
    int64_t many = b[6].view.len / 8, rowsp = b[2].view.len / 8 / d;
    if (take(o[7], &b[7], "d", d * count * many, 1, "out") < 0) goto done;
    const double *u = b[0].view.buf, *qt = b[1].view.buf, *pts = b[2].view.buf, *tables = b[5].view.buf;
    const int64_t *off = b[3].view.buf, *ns = b[4].view.buf, *idx = b[6].view.buf;
    double *out = b[7].view.buf;
    for (int64_t f = 0; f < count; f++)
        if (ns[f] < 3 || off[f] < 0 || off[f] + ns[f] + 1 > rowsp) {
            PyErr_SetString(PyExc_ValueError, "prefixkernel: a fit's control points lie outside p");
            goto done;
        }
    for (int64_t i = 0; i < many; i++)
        if (idx[i] < 0 || idx[i] >= n) {
            PyErr_SetString(PyExc_IndexError, "prefixkernel: a sample index is out of range");
            goto done;
        }
    Data g = {.tables = tables, .uniform = tables + 45 * 16};
    Py_BEGIN_ALLOW_THREADS;
    for (int64_t f = 0; f < count; f++) {
        int64_t m = ns[f] - 2;
        const double *pf = pts + off[f] * d;
        for (int64_t i = 0; i < many; i++) {
            double x = u[idx[i]] * (double)m;
            int64_t span = (int64_t)floor(x);
            span = span < m - 1 ? span : m - 1;
            double tau = x - (double)span;
            const double *c = table_of(&g, m, span);
            c = c ? c : g.uniform;
            for (int64_t ax = 0; ax < d; ax++) {
                double coef[4];
                for (int pw = 0; pw < 4; pw++) {
                    double acc = 0.0;
                    for (int a = 0; a < 4; a++) acc += c[a * 4 + pw] * pf[(span + a) * d + ax];
                    coef[pw] = acc;
                }
                double v = ((coef[3] * tau + coef[2]) * tau + coef[1]) * tau + coef[0];
                out[(ax * count + f) * many + i] = v - qt[ax * n + idx[i]];
            }
        }
    }
    Py_END_ALLOW_THREADS;
    result = Py_None;
    Py_INCREF(result);
done:
    for (int i = 0; i < 8; i++)
        if (b[i].held) PyBuffer_Release(&b[i].view);
    return result;
}

static PyMethodDef methods[] = {
    {"fit_batch", fit_batch, METH_VARARGS,
     "fit_batch(pre, starts, block, u, q0, qn, ns, basis, k, p, cond): every N's fit into p and cond."},
    {"moments", moments, METH_VARARGS,
     "moments(pre, starts, block, u, q0, a, z, m_of, j_of, k, mom, qmom): span moments into mom and qmom."},
    {"windows", windows, METH_VARARGS,
     "windows(pre, starts, block, u, q0, qn, basis, k, qt, c0, c1, c2, centre, root_e, ns, js, e, err, cond): "
     "engine/local's window fits."},
    {"build", build, METH_VARARGS, "build(u, w, qt, starts, k, pre): the blocks' prefix sums into pre."},
    {"errors", errors, METH_VARARGS, "errors(u, qt, p, off, ns, basis, idx, out): each fit's errors at idx into out."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "prefixkernel", NULL, -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit_prefixkernel(void) { return PyModule_Create(&module); }
