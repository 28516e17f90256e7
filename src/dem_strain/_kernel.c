/* Compiled kernels of dem_strain's hot loops, optional: dem_strain.kernel falls back to
 * numpy when this extension is missing, and the tests compare both paths.
 *
 *  parse_rows      the numeric body of a LAMMPS dump in the layout LAMMPS writes (values
 *                  separated by one space); decimal -> double correctly rounded (Clinger's
 *                  fast path, the Eisel-Lemire algorithm, strtod for the rare rest).
 *  next_half_edges the rotation system: half-edges sorted by tail vertex (counting sort)
 *                  and by angle at the vertex, then next(u -> v) = the half-edge before
 *                  v -> u counter-clockwise at v.
 *  rotation_holds  whether a rotation system (the frame before's) is still the one
 *                  next_half_edges computes: one pass instead of the sort.
 *  walk_faces      the cycles of that permutation (the faces), numbered in order of their
 *                  smallest half-edge, each walked from it: root, size, area, moments,
 *                  centroid, and the polygon vectors (20).
 *  has_duplicate_contacts  whether two contacts may join the same pair with the same
 *                  shift (the caller's exact check decides a yes).
 *  same_bytes      whether two buffers hold the same bytes (integer arrays compared).
 *  find            the first occurrence of a marker (the next frame's 'ITEM:').
 *  prune_contacts  graph.prune in one call: rattlers, dangling chains (a queue of
 *                  leaves) and floating clusters (union-find, in the same pass).
 *  network_edges   the contacts between kept particles as the network's edges, one pass.
 *  id_table, rows_of_ids, contact_geometry  Snapshot.validated's id lookups and contact
 *                  image shifts in one pass each.
 *  contact_sums, edge_sums  the sums of the stress (8), (4), the orientation statistics,
 *                  the identity (25) and the increment (19) in one pass each.
 *  periodic_displacements, edge_differences  the increment's displacements (nearest image)
 *                  and relative displacements in one pass each.
 *
 * Arrays come in through the buffer protocol (no numpy headers at build time); the Python
 * side allocates the outputs and checks dtypes and sizes.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "_pow5.h"

#ifdef __linux__
#include <pthread.h>
#include <sys/mman.h>
#endif
#ifdef __GLIBC__
#include <malloc.h>
#include <unistd.h> /* sbrk */
#endif

/* Scratch buffers of the kernels. Large ones are 2 MB aligned and advised as transparent
 * huge pages (as numpy does for its arrays): a fresh 10^6-disk buffer then costs a few
 * hundred page faults, not tens of thousands (first-touch faults were a large part of the
 * run time, and of its variation on a busy machine). */
#define HUGE_BYTES ((size_t)4 << 20)
#define HUGE_ALIGN ((size_t)2 << 20)

static void *scratch(size_t n, int zero)
{
    void *p = NULL;
    if (n >= HUGE_BYTES) {
        size_t rounded = (n + HUGE_ALIGN - 1) & ~(HUGE_ALIGN - 1);
        if (posix_memalign(&p, HUGE_ALIGN, rounded) != 0)
            return NULL;
#if defined(__linux__) && defined(MADV_HUGEPAGE)
        madvise(p, rounded, MADV_HUGEPAGE);
#endif
        if (zero)
            memset(p, 0, n);
        return p;
    }
    p = zero ? calloc(n ? n : 1, 1) : malloc(n ? n : 1);
    return p;
}

/* ------------------------------------------------------------------------------------ */
/* decimal -> double                                                                      */
/* ------------------------------------------------------------------------------------ */

static const double EXACT_POW10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                       1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                       1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

/* w * 10^q, w != 0, correctly rounded, or -1 when the result may be inexact (the caller
 * then asks strtod). Lemire (2021), Software: Practice and Experience 51, 1700-1727,
 * algorithm 1, with its conservative fallbacks (ambiguous products, halfway cases). */
static inline __attribute__((always_inline)) int eisel_lemire(uint64_t w, int64_t q, uint64_t *bits)
{
    if (q < POW5_MIN_Q || q > POW5_MAX_Q)
        return -1;
    int lz = __builtin_clzll(w);
    w <<= lz;
    const uint64_t *t = POW5[q - POW5_MIN_Q];
    unsigned __int128 p1 = (unsigned __int128)w * t[0];
    uint64_t hi = (uint64_t)(p1 >> 64), lo = (uint64_t)p1;
    if ((hi & 0x1FF) == 0x1FF) {
        unsigned __int128 p2 = (unsigned __int128)w * t[1];
        uint64_t p2hi = (uint64_t)(p2 >> 64);
        lo += p2hi;
        if (p2hi > lo)
            hi++;
        if (lo == UINT64_MAX && (q < -27 || q > 55))
            return -1;
    }
    int upper = (int)(hi >> 63);
    uint64_t mantissa = hi >> (upper + 9);
    int64_t power2 = (((152170 + 65536) * q) >> 16) + 63 + upper - lz + 1023;
    if (lo == 0 && (hi & 0x1FF) == 0 && (mantissa & 3) == 1)
        return -1; /* maybe exactly halfway */
    mantissa += mantissa & 1;
    mantissa >>= 1;
    if (mantissa >= (UINT64_C(2) << 52)) {
        mantissa = UINT64_C(1) << 52;
        power2++;
    }
    mantissa &= ~(UINT64_C(1) << 52);
    if (power2 <= 0 || power2 >= 0x7FF)
        return -1; /* subnormal or overflow: strtod */
    *bits = mantissa | ((uint64_t)power2 << 52);
    return 0;
}

/* Eight ASCII digits at once (little-endian load), as in fast_float (Lemire 2021). */
static inline int is_8digits(uint64_t v)
{
    return ((v & 0xF0F0F0F0F0F0F0F0ULL) |
            (((v + 0x0606060606060606ULL) & 0xF0F0F0F0F0F0F0F0ULL) >> 4)) ==
           0x3333333333333333ULL;
}

static inline uint64_t value_8digits(uint64_t v)
{
    const uint64_t mask = 0x000000FF000000FFULL;
    const uint64_t mul1 = 0x000F424000000064ULL; /* 100 + (1000000 << 32) */
    const uint64_t mul2 = 0x0000271000000001ULL; /* 1 + (10000 << 32) */
    v -= 0x3030303030303030ULL;
    v = (v * 10) + (v >> 8);
    v = (((v & mask) * mul1) + (((v >> 16) & mask) * mul2)) >> 32;
    return v;
}

#define IS_DIGIT(c) ((unsigned)((c) - '0') < 10)

/* One number at p: [+-]digits[.digits][(e|E)[+-]digits], at least one mantissa digit.
 * Returns the first byte after it, or NULL if it is not such a number. ``bounded`` = 0
 * when the data end in a byte that ends every number ('\n' or ' '), so that the scans
 * need no bounds checks; the 8-byte loads always check. */
static inline __attribute__((always_inline)) const char *
parse_number_impl(const char *p, const char *end, double *out, const int bounded)
{
#define MORE (!bounded || p < end)
    const char *start = p;
    int negative = 0;
    if (MORE && (*p == '-' || *p == '+')) {
        negative = *p == '-';
        p++;
    }
    uint64_t w = 0;
    int64_t digits = 0;  /* digits in w after the leading zeros */
    int any = 0;
    int64_t exp10 = 0;
    while (MORE && *p == '0') {
        p++;
        any = 1;
    }
    while (MORE && IS_DIGIT(*p)) {
        w = w * 10 + (uint64_t)(*p - '0');
        digits++;
        p++;
    }
    if (MORE && *p == '.') {
        p++;
        const char *frac = p;
        if (!digits) {
            while (MORE && *p == '0')
                p++;
        }
        const char *sig = p;
        uint64_t v;
        while (end - p >= 8 && (memcpy(&v, p, 8), is_8digits(v))) {
            w = w * 100000000 + value_8digits(v);
            p += 8;
        }
        while (MORE && IS_DIGIT(*p)) {
            w = w * 10 + (uint64_t)(*p - '0');
            p++;
        }
        digits += p - sig;
        exp10 = -(int64_t)(p - frac);
        any |= p > frac;
    }
    any |= digits > 0;
    if (!any)
        return NULL;
    if (MORE && (*p == 'e' || *p == 'E')) {
        p++;
        int eneg = 0;
        if (MORE && (*p == '-' || *p == '+')) {
            eneg = *p == '-';
            p++;
        }
        if (!(MORE && IS_DIGIT(*p)))
            return NULL;
        int64_t e = 0;
        while (MORE && IS_DIGIT(*p)) {
            if (e < 100000)
                e = e * 10 + (*p - '0');
            p++;
        }
        exp10 += eneg ? -e : e;
    }
#undef MORE
    double val;
    if (digits == 0) {
        val = 0.0;
    } else if (digits <= 19) {
        uint64_t bits;
        if (w <= (UINT64_C(1) << 53) && exp10 >= -22 && exp10 <= 22) {
            /* Clinger: both factors exact, one rounding */
            val = exp10 < 0 ? (double)w / EXACT_POW10[-exp10] : (double)w * EXACT_POW10[exp10];
        } else if (eisel_lemire(w, exp10, &bits) == 0) {
            memcpy(&val, &bits, sizeof val);
        } else {
            goto slow;
        }
    } else {
        goto slow;
    }
    *out = negative ? -val : val;
    return p;
slow: {
        char buf[128];
        size_t n = (size_t)(p - start);
        if (n >= sizeof buf) {
            char *tmp = PyMem_RawMalloc(n + 1);
            if (!tmp)
                return NULL;
            memcpy(tmp, start, n);
            tmp[n] = 0;
            *out = strtod(tmp, NULL);
            PyMem_RawFree(tmp);
        } else {
            memcpy(buf, start, n);
            buf[n] = 0;
            *out = strtod(buf, NULL);
        }
        return p;
    }
}

/* Rows [0, nrows) from p (not past end) into o: the end of the last row, or NULL with the
 * first row not in the layout in *bad_row. ``bounded``: see parse_number_impl. */
static inline __attribute__((always_inline)) const char *
parse_range_impl(const char *p, const char *end, Py_ssize_t nrows, Py_ssize_t ncols,
                 double *o, Py_ssize_t *bad_row, const int bounded)
{
    for (Py_ssize_t row = 0; row < nrows; row++) {
        *bad_row = row;
        for (Py_ssize_t c = 0; c < ncols; c++) {
            const char *q = parse_number_impl(p, end, o, bounded);
            if (!q)
                return NULL;
            o++;
            p = q;
            if (c + 1 < ncols) {
                if (p >= end || *p != ' ')
                    return NULL;
                p++;
            }
        }
        if (p < end && *p == ' ')
            p++;
        if (p < end) {
            if (*p != '\n')
                return NULL;
            p++;
        } else if (row + 1 < nrows) {
            return NULL;
        }
    }
    return p;
}

static const char *parse_range(const char *p, const char *end, Py_ssize_t nrows,
                               Py_ssize_t ncols, double *o, Py_ssize_t *bad_row)
{
    /* data ending in a separator end every number: unbounded scans */
    if (end > p && (end[-1] == '\n' || end[-1] == ' '))
        return parse_range_impl(p, end, nrows, ncols, o, bad_row, 0);
    return parse_range_impl(p, end, nrows, ncols, o, bad_row, 1);
}

typedef struct {
    const char *p, *end, *stop;
    Py_ssize_t nrows, ncols, bad_row;
    double *o;
} Part;

static void *parse_part(void *arg)
{
    Part *t = arg;
    t->stop = parse_range(t->p, t->end, t->nrows, t->ncols, t->o, &t->bad_row);
    return NULL;
}

/* Blocks above this size are parsed by two threads, split at a line near the middle. */
#define SPLIT_BYTES ((Py_ssize_t)8 << 20)

/* parse_rows(data, offset, nrows, ncols, out[, split_bytes]) -> end offset, or -1 - row of
 * the first row
 * not in the layout (then nothing is promised about out; the caller uses its general
 * parser, which words the error). Layout: ncols numbers separated by one space, at most
 * one trailing space, '\n' (the last row may end the data instead). */
static PyObject *parse_rows(PyObject *self, PyObject *args)
{
    Py_buffer data, out;
    Py_ssize_t offset, nrows, ncols, split_bytes = SPLIT_BYTES;
    if (!PyArg_ParseTuple(args, "y*nnnw*|n", &data, &offset, &nrows, &ncols, &out,
                          &split_bytes))
        return NULL;
    Py_ssize_t result = -1;
    if (offset < 0 || offset > data.len || nrows < 0 || ncols < 1 ||
        out.len < (Py_ssize_t)sizeof(double) * nrows * ncols) {
        PyBuffer_Release(&data);
        PyBuffer_Release(&out);
        PyErr_SetString(PyExc_ValueError, "parse_rows: bad offset or output size");
        return NULL;
    }
    const char *base = (const char *)data.buf;
    const char *p = base + offset, *end = base + data.len;
    double *o = (double *)out.buf;
    Py_ssize_t bad_row = 0;
    Py_BEGIN_ALLOW_THREADS
    const char *stop = NULL;
    int split = 0;
#ifdef __linux__
    if (end - p > split_bytes && nrows > 1) {
        /* the first part: whole lines up to the middle, counted */
        const char *mid = memchr(p + (end - p) / 2, '\n', (size_t)(end - p - (end - p) / 2));
        Py_ssize_t k = 0;
        if (mid) {
            mid++;
            for (const char *q = p; (q = memchr(q, '\n', (size_t)(mid - q))) != NULL; q++)
                k++;
        }
        if (mid && k > 0 && k < nrows) {
            Part second = {mid, end, NULL, nrows - k, ncols, 0, o + k * ncols};
            pthread_t thread;
            if (pthread_create(&thread, NULL, parse_part, &second) == 0) {
                split = 1;
                Py_ssize_t first_bad = 0;
                const char *first_stop = parse_range(p, mid, k, ncols, o, &first_bad);
                pthread_join(thread, NULL);
                if (!first_stop || first_stop != mid) {
                    bad_row = first_bad;
                } else if (!second.stop) {
                    bad_row = k + second.bad_row;
                } else {
                    stop = second.stop;
                }
            }
        }
    }
#endif
    if (!split)
        stop = parse_range(p, end, nrows, ncols, o, &bad_row);
    if (stop)
        result = stop - base;
    Py_END_ALLOW_THREADS
    if (result < 0)
        result = -1 - bad_row;
    PyBuffer_Release(&data);
    PyBuffer_Release(&out);
    return PyLong_FromSsize_t(result);
}

/* ------------------------------------------------------------------------------------ */
/* rotation system and faces                                                              */
/* ------------------------------------------------------------------------------------ */

/* The same strictly increasing function of atan2(y, x) as fast.pseudo_angle. */
static inline double pseudo_angle(double x, double y)
{
    double r = fabs(x) + fabs(y);
    if (r == 0.0)
        return 0.0;
    return copysign(1.0 - x / r, y);
}

typedef struct {
    double angle;
    int64_t he;
} Slot;

static int slot_cmp(const void *a, const void *b)
{
    double x = ((const Slot *)a)->angle, y = ((const Slot *)b)->angle;
    return (x > y) - (x < y);
}

static int check_buffer(Py_buffer *b, Py_ssize_t items, Py_ssize_t size, const char *what)
{
    if (b->len != items * size) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd items of %zd bytes", what, items,
                     size);
        return -1;
    }
    return 0;
}

/* Half-edge h of edge e = h >> 1: 2e runs along l (tail -> head), 2e + 1 against it. */

/* How far ahead the rotation system prefetches the half-edges of the next vertices. */
#define HALF_EDGES_AHEAD 16

/* next_half_edges(etail int32[E], ehead int32[E], evec float64[2E], n_vertices, nxt out
 * int32[2E]) -> -1, or the smallest vertex that two half-edges leave in exactly the same
 * direction. The counting sort files only the half-edge numbers (int32); their angles are
 * taken vertex by vertex into a small buffer, which is sorted (no array of 2E angles). */
static PyObject *next_half_edges(PyObject *self, PyObject *args)
{
    Py_buffer et_b, eh_b, vec_b, nxt_b;
    Py_ssize_t nv;
    if (!PyArg_ParseTuple(args, "y*y*y*nw*", &et_b, &eh_b, &vec_b, &nv, &nxt_b))
        return NULL;
    Py_ssize_t ne = et_b.len / 4, n = 2 * ne;
    PyObject *ret = NULL;
    int32_t *start = NULL;
    int32_t *sorted = NULL;
    if (check_buffer(&eh_b, ne, 4, "head") || check_buffer(&vec_b, 2 * ne, 8, "vec") ||
        check_buffer(&nxt_b, n, 4, "nxt") || nv < 0)
        goto done;
    if (n >= INT32_MAX || nv >= INT32_MAX) {
        PyErr_SetString(PyExc_OverflowError, "next_half_edges: too many half-edges for int32");
        goto done;
    }
    const int32_t *etail = et_b.buf, *ehead = eh_b.buf;
    const double *vec = vec_b.buf;
    int32_t *nxt = nxt_b.buf;
    start = scratch(((size_t)nv + 1) * sizeof(int32_t), 1);
    sorted = scratch(sizeof(int32_t) * (size_t)(n ? n : 1), 0);
    if (!start || !sorted) {
        PyErr_NoMemory();
        goto done;
    }
    int64_t tie = -1;
    int oom = 0, out_of_range = 0;
    Py_BEGIN_ALLOW_THREADS
    /* counting sort by tail, stable in the half-edge index (the vertices checked on the way:
     * no pass of its own) */
    for (Py_ssize_t e = 0; e < ne; e++) {
        const int32_t t = etail[e], h = ehead[e];
        if ((uint32_t)t >= (uint32_t)nv || (uint32_t)h >= (uint32_t)nv) {
            out_of_range = 1;
            break;
        }
        start[t + 1]++;
        start[h + 1]++;
    }
    if (out_of_range)
        ne = nv = 0; /* skip the rest: the loops below run over edges and vertices */
    for (Py_ssize_t v = 0; v < nv; v++)
        start[v + 1] += start[v];
    for (Py_ssize_t e = 0; e < ne; e++) {
        sorted[start[etail[e]]++] = (int32_t)(2 * e);
        sorted[start[ehead[e]]++] = (int32_t)(2 * e + 1);
    }
    /* start[v] is now the end of v's run; each run sorted by angle, ties reported */
    int32_t lo = 0;
    Slot local[32];
    Slot *slots = local;
    Py_ssize_t slots_cap = 32;
    for (Py_ssize_t v = 0; v < nv; v++) {
        int32_t hi = start[v], d = hi - lo;
        if (d > slots_cap) {
            if (slots != local)
                PyMem_RawFree(slots);
            slots = PyMem_RawMalloc(sizeof(Slot) * (size_t)d);
            if (!slots) {
                slots = local;
                oom = 1;
                break;
            }
            slots_cap = d;
        }
        for (int32_t i = 0; i < d; i++) {
            if (lo + i + HALF_EDGES_AHEAD < n) { /* the vectors and next slots further on */
                const int32_t ha = sorted[lo + i + HALF_EDGES_AHEAD];
                __builtin_prefetch(&vec[2 * (ha >> 1)]);
                __builtin_prefetch(&nxt[ha ^ 1], 1);
            }
            const int32_t h = sorted[lo + i];
            const int64_t e = h >> 1;
            const double x = vec[2 * e], y = vec[2 * e + 1];
            slots[i].angle = (h & 1) ? pseudo_angle(-x, -y) : pseudo_angle(x, y);
            slots[i].he = h;
        }
        if (d > 24) {
            qsort(slots, (size_t)d, sizeof(Slot), slot_cmp);
        } else {
            for (int32_t i = 1; i < d; i++) { /* insertion sort: degrees are small */
                Slot t = slots[i];
                int32_t j = i - 1;
                while (j >= 0 && slots[j].angle > t.angle) {
                    slots[j + 1] = slots[j];
                    j--;
                }
                slots[j + 1] = t;
            }
        }
        for (int32_t i = 1; i < d; i++) {
            if (slots[i].angle == slots[i - 1].angle) {
                tie = v;
                break;
            }
        }
        if (tie >= 0)
            break;
        /* prev of the run's k-th is its (k-1)-th, of the first the last; next(h) is the
         * prev of h's twin h ^ 1 */
        for (int32_t i = 0; i < d; i++)
            nxt[slots[i].he ^ 1] = (int32_t)slots[i == 0 ? d - 1 : i - 1].he;
        lo = hi;
    }
    if (slots != local)
        PyMem_RawFree(slots);
    Py_END_ALLOW_THREADS
    if (out_of_range) {
        PyErr_SetString(PyExc_ValueError, "next_half_edges: vertex out of range");
        goto done;
    }
    if (oom) {
        PyErr_NoMemory();
        goto done;
    }
    ret = PyLong_FromLongLong(tie);
done:
    free(start);
    free(sorted);
    PyBuffer_Release(&et_b);
    PyBuffer_Release(&eh_b);
    PyBuffer_Release(&vec_b);
    PyBuffer_Release(&nxt_b);
    return ret;
}

/* rotation_holds(etail int32[E], ehead int32[E], evec float64[2E], n_vertices, nxt
 * int32[2E]) -> whether nxt is the rotation system next_half_edges computes for these
 * edges: then it is that permutation, to the bit. It is when nxt is a permutation in which
 * prev(h) = nxt[h ^ 1], the half-edge before h counter-clockwise round its tail, leaves
 * the same vertex, every prev has a smaller pseudo-angle than its h but for exactly one h
 * per vertex (the wrap from the first to the last; h itself at a vertex of degree 1), and
 * no two half-edges of a vertex have the same angle (then next_half_edges reports a tie:
 * false, and the caller's sort finds it). The same angles as next_half_edges (pseudo_angle
 * of l, of -l for 2e + 1). A network whose contacts are those of the frame before keeps
 * its rotation system while no particle's contacts change their order round it (a slow
 * deformation, frames a few steps apart): one pass instead of the sort. */
static PyObject *rotation_holds(PyObject *self, PyObject *args)
{
    Py_buffer et_b, eh_b, vec_b, nxt_b;
    Py_ssize_t nv;
    if (!PyArg_ParseTuple(args, "y*y*y*ny*", &et_b, &eh_b, &vec_b, &nv, &nxt_b))
        return NULL;
    const Py_ssize_t ne = et_b.len / 4, n = 2 * ne;
    PyObject *ret = NULL;
    double *angle = NULL;
    int32_t *wraps = NULL;
    unsigned char *seen = NULL;
    if (check_buffer(&eh_b, ne, 4, "head") || check_buffer(&vec_b, 2 * ne, 8, "vec") ||
        check_buffer(&nxt_b, n, 4, "nxt") || nv < 0)
        goto done;
    if (n >= INT32_MAX || nv >= INT32_MAX) {
        ret = PyBool_FromLong(0);
        goto done;
    }
    const int32_t *etail = et_b.buf, *ehead = eh_b.buf, *nxt = nxt_b.buf;
    const double *vec = vec_b.buf;
    angle = scratch(sizeof(double) * (size_t)(n ? n : 1), 0);
    wraps = scratch(sizeof(int32_t) * (size_t)(nv ? nv : 1), 1);
    seen = scratch((size_t)(n ? n : 1), 1);
    if (!angle || !wraps || !seen) {
        PyErr_NoMemory();
        goto done;
    }
    int holds = 1;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t e = 0; e < ne; e++) {
        const double x = vec[2 * e], y = vec[2 * e + 1];
        angle[2 * e] = pseudo_angle(x, y);
        angle[2 * e + 1] = pseudo_angle(-x, -y);
        if ((uint32_t)etail[e] >= (uint32_t)nv || (uint32_t)ehead[e] >= (uint32_t)nv)
            holds = 0;
    }
    for (Py_ssize_t h = 0; h < n && holds; h++) {
        const int32_t p = nxt[h ^ 1];
        if ((uint32_t)p >= (uint32_t)n || seen[p]) { /* out of range, or not a permutation */
            holds = 0;
            break;
        }
        seen[p] = 1;
        const int32_t t = (h & 1) ? ehead[h >> 1] : etail[h >> 1];
        const int32_t tp = (p & 1) ? ehead[p >> 1] : etail[p >> 1];
        if (tp != t || (p != h && angle[p] == angle[h])) {
            holds = 0;
            break;
        }
        if (p == h || angle[p] > angle[h])
            wraps[t]++;
    }
    /* a vertex's half-edges in one cycle with one wrap are in the sorted cyclic order; in
     * more cycles (or none sorted) they wrap more than once */
    for (Py_ssize_t v = 0; v < nv && holds; v++)
        if (wraps[v] > 1)
            holds = 0;
    Py_END_ALLOW_THREADS
    ret = PyBool_FromLong(holds);
done:
    free(angle);
    free(wraps);
    free(seen);
    PyBuffer_Release(&et_b);
    PyBuffer_Release(&eh_b);
    PyBuffer_Release(&vec_b);
    PyBuffer_Release(&nxt_b);
    return ret;
}

/* walk_faces(etail int32[E], ehead int32[E], evec float64[2E], eshift int32/int64[2E],
 *            nxt int32[2E], pos
 *            float64[2V], H float64[4] (row-major), face out int32[2E], size out int64[2E],
 *            area out float64[2E], centroid out float64[4E] (per face: the first F rows
 *            used), h out float64[2E][, known int32[2E], F])
 *   -> (F, number of faces that wrap around the cell).
 *
 * known, F: the face of every half-edge and the number of faces, as this walk gave them for
 * the same edges and next (a rotation system kept from the frame before, rotation_holds):
 * the chase of pass (1) is skipped, only the faces with an edge crossing the cell walked.
 *
 * The cycles of next are the faces, numbered in order of their smallest half-edge (the
 * root). The tail of every half-edge is taken in its face's frame, the root's image
 * (rel = x_tail + H m - x_root, m the image shifts passed from the root); the face's area
 * is half the shoelace sum of rel x l, its first moment the sum of (2 rel + l)(rel x l),
 * its centroid x_root + moment / (6 area); the polygon vector (20) of edge e is h = -e g,
 * g from the centroid of the left face (holding 2e) to that of the right face (holding
 * 2e + 1). The area and centroid are the numpy path's operations (fast._face_sums), the
 * sums in its order too (by half-edge, as np.bincount sums); g is summed in another order
 * than _polygon_vectors' (pass 3 below: round-off). A face of non-positive
 * area is the outer face of a planar network (any other is an error the caller reports):
 * its side of a boundary edge is the edge's midpoint (eq. (17)); its centroid is left to
 * the caller. A face wraps if its image shifts do not sum to zero.
 *
 * In three passes, so that only the first chases next: (1) the walk round each face
 * labels its half-edges and nothing else (next and face are all it reads: the chase
 * waits on one load a step, not on six); (2) the sums, and (3) the polygon vectors, in
 * half-edge order (the edge arrays read in order, the faces' arrays near in order), each
 * face's sums in one record (one cache line a half-edge, not three), and (2) leaves each
 * edge what (3) needs of its tails, so that (3) reads only the two faces. Only
 * the half-edges of faces with an edge crossing the cell boundary (a few per cent) have a
 * non-zero m: the walk lists them, in half-edge order for the passes to merge. */
#define HE_TAIL(h) (((h) & 1) ? ehead[(h) >> 1] : etail[(h) >> 1])

/* A half-edge whose tail is in another image than its face's root: m, its image shift. */
typedef struct {
    int64_t he, mx, my;
} Shifted;

/* The shifted half-edges (each once), listed face by face, into half-edge order without a
 * sort: each one's place is the number of them before it, counted on a bitmap of the n
 * half-edges (a word's popcount, prefixed). 0, 1 when a half-edge is listed twice (next
 * is not a permutation), or 4 out of memory. */
static int order_shifted(Shifted *shifted, Py_ssize_t n_shifted, Py_ssize_t n)
{
    if (n_shifted < 2)
        return 0;
    const Py_ssize_t words = n / 64 + 1;
    uint64_t *bits = scratch(sizeof(uint64_t) * (size_t)words, 1);
    Py_ssize_t *before = scratch(sizeof(Py_ssize_t) * (size_t)words, 0);
    Shifted *ordered = scratch(sizeof(Shifted) * (size_t)n_shifted, 0);
    int bad = !bits || !before || !ordered ? 4 : 0;
    for (Py_ssize_t i = 0; i < n_shifted && !bad; i++) {
        const int64_t h = shifted[i].he;
        bits[h >> 6] |= UINT64_C(1) << (h & 63);
    }
    Py_ssize_t count = 0;
    for (Py_ssize_t w = 0; w < words && !bad; w++) {
        before[w] = count;
        count += __builtin_popcountll(bits[w]);
    }
    if (!bad && count != n_shifted)
        bad = 1; /* a half-edge in two faces: next is not a permutation */
    for (Py_ssize_t i = 0; i < n_shifted && !bad; i++) {
        const int64_t h = shifted[i].he;
        const uint64_t below = bits[h >> 6] & ((UINT64_C(1) << (h & 63)) - 1);
        ordered[before[h >> 6] + __builtin_popcountll(below)] = shifted[i];
    }
    if (!bad)
        memcpy(shifted, ordered, sizeof(Shifted) * (size_t)n_shifted);
    free(bits);
    free(before);
    free(ordered);
    return bad;
}

/* Round the face of root r (k half-edges) again: each half-edge whose tail is in another
 * image than the root, with m, the image shifts passed so far, appended to shifted (grown
 * as needed); wraps counts the face when its shifts do not sum to zero. 0, 1 when the
 * face has more than k half-edges (next is not what the labels were walked on), 4 out of
 * memory. */
static inline __attribute__((always_inline)) int
shifts_round_face(int64_t r, int64_t k, const int32_t *nxt, const int32_t *es32,
                  const int64_t *es64, const int shift32, Shifted **shifted,
                  Py_ssize_t *n_shifted, Py_ssize_t *cap_shifted, Py_ssize_t *wraps)
{
#define ES(i) (shift32 ? (int64_t)es32[i] : es64[i])
    int64_t mx = 0, my = 0, g = r, steps = 0;
    do {
        if (++steps > k)
            return 1;
        if (mx | my) {
            if (*n_shifted == *cap_shifted) {
                Py_ssize_t c = *cap_shifted ? 2 * *cap_shifted : 1024;
                Shifted *grown = realloc(*shifted, sizeof(Shifted) * (size_t)c);
                if (!grown)
                    return 4;
                *shifted = grown;
                *cap_shifted = c;
            }
            (*shifted)[(*n_shifted)++] = (Shifted){g, mx, my};
        }
        const int64_t e = g >> 1;
        if (g & 1) {
            mx -= ES(2 * e);
            my -= ES(2 * e + 1);
        } else {
            mx += ES(2 * e);
            my += ES(2 * e + 1);
        }
        g = nxt[g];
    } while (g != r);
    *wraps += (mx | my) != 0;
    return 0;
#undef ES
}

/* Faces beyond which the walk's passes (2) and (3) prefetch the face sums they read (40
 * bytes a face: 1.3 MB, more than a core's L2 cache here), and the walk from known labels
 * the faces' counts and roots; and how many half-edges ahead. Below it the passes run
 * without (each is compiled both ways): the prefetches cost more than they save there. */
#define FACES_IN_CACHE 32768
#define FACES_AHEAD 64

/* Pass (1) of walk_impl from known labels: those the walk gave for the same next (a
 * rotation system kept from the frame before, with the same edges): face, size and the
 * root positions per face, then the faces with an edge crossing the cell walked again for
 * their image shifts, in root order, as pass (1) does. The roots are the first half-edges
 * of their labels (faces are numbered in order of their smallest half-edge), found by
 * writing each half-edge's number at its label from the last half-edge to the first (no
 * branch a half-edge): labels not numbered so are an error (1), as are labels beyond the
 * faces. */
static int known_labels(const int32_t *etail, const int32_t *ehead, const int32_t *nxt,
                        const int32_t *es32, const int64_t *es64, const int shift32,
                        const double *pos, Py_ssize_t n, Py_ssize_t nv, const int32_t *known,
                        Py_ssize_t nf, const uint64_t *crossing, int32_t *face, int64_t *size,
                        double *cen, Shifted **shifted, Py_ssize_t *n_shifted,
                        Py_ssize_t *cap_shifted, Py_ssize_t *wraps)
{
    int32_t *root = scratch(sizeof(int32_t) * (size_t)(nf + 1), 0);
    uint64_t *crosses = scratch(sizeof(uint64_t) * (size_t)(nf / 64 + 1), 1);
    int bad = 0;
    if (!root || !crosses) {
        free(root);
        free(crosses);
        return 4;
    }
    for (Py_ssize_t f = 0; f < nf; f++) {
        size[f] = 0;
        root[f] = -1;
    }
    const int far = nf > FACES_IN_CACHE;
    for (Py_ssize_t h = n - 1; h >= 0; h--) {
        const int32_t f = known[h];
        if (far && h >= FACES_AHEAD) { /* the faces' counts and roots, as (2) does its sums */
            const uint32_t ahead = (uint32_t)known[h - FACES_AHEAD];
            if (ahead < (uint32_t)nf) {
                __builtin_prefetch(&size[ahead], 1);
                __builtin_prefetch(&root[ahead], 1);
            }
        }
        if ((uint32_t)f >= (uint32_t)nf) {
            bad = 1;
            break;
        }
        face[h] = f;
        size[f]++;
        root[f] = (int32_t)h;
    }
    for (Py_ssize_t f = 0; f < nf && !bad; f++) {
        const int32_t r = root[f];
        if (r < 0 || (f > 0 && r <= root[f - 1])) { /* unused, or not in root order */
            bad = 1;
            break;
        }
        const int64_t t = HE_TAIL(r);
        if ((uint64_t)t >= (uint64_t)nv) {
            bad = 2;
            break;
        }
        cen[2 * f] = pos[2 * t];
        cen[2 * f + 1] = pos[2 * t + 1];
    }
    /* the faces of the edges crossing the cell (a few per cent: by the set bits) */
    for (Py_ssize_t w = 0; w < n / 128 + 1 && !bad; w++) {
        uint64_t bits = crossing[w];
        while (bits) {
            const Py_ssize_t e = 64 * w + __builtin_ctzll(bits);
            bits &= bits - 1;
            const int32_t f0 = face[2 * e], f1 = face[2 * e + 1];
            crosses[f0 >> 6] |= UINT64_C(1) << (f0 & 63);
            crosses[f1 >> 6] |= UINT64_C(1) << (f1 & 63);
        }
    }
    for (Py_ssize_t f = 0; f < nf && !bad; f++)
        if ((crosses[f >> 6] >> (f & 63)) & 1)
            bad = shifts_round_face(root[f], size[f], nxt, es32, es64, shift32, shifted,
                                    n_shifted, cap_shifted, wraps);
    free(root);
    free(crosses);
    return bad;
}

/* Per face during the walk: the root tail's position, twice the area (then the area) and
 * the first moment (then the centroid relative to the root). */
typedef struct {
    double rx, ry, a, mx, my;
} FaceSum;

/* Pass (2) of walk_impl: each face's twice area and first moment, by half-edge, relative to
 * its root (shifted: the half-edges in another image than their root, in half-edge order),
 * and per edge x_2e - x_2e+1 + l in hout for pass (3). 0, or 2 (a vertex out of range). */
static inline __attribute__((always_inline)) int
face_sums(const int32_t *etail, const int32_t *ehead, const double *vec, const double *pos,
          const double *H, Py_ssize_t n, Py_ssize_t nv, const int32_t *face, FaceSum *sums,
          const Shifted *shifted, Py_ssize_t n_shifted, double *hout, const int far)
{
    const double h00 = H[0], h01 = H[1], h10 = H[2], h11 = H[3];
    Py_ssize_t next_shifted = 0;
    for (Py_ssize_t h = 0; h < n; h++) {
        const int64_t e = h >> 1, odd = h & 1, f = face[h];
        if (far && h + FACES_AHEAD < n)
            __builtin_prefetch(&sums[face[h + FACES_AHEAD]], 1);
        const int64_t t = odd ? ehead[e] : etail[e];
        if ((uint64_t)t >= (uint64_t)nv)
            return 2;
        FaceSum *s = &sums[f];
        double x = pos[2 * t] - s->rx, y = pos[2 * t + 1] - s->ry;
        if (next_shifted < n_shifted && shifted[next_shifted].he == h) {
            const double mx = (double)shifted[next_shifted].mx;
            const double my = (double)shifted[next_shifted].my;
            x += mx * h00 + my * h01;
            y += mx * h10 + my * h11;
            next_shifted++;
        }
        const double sign = odd ? -1.0 : 1.0;
        const double lx = sign * vec[2 * e], ly = sign * vec[2 * e + 1];
        const double cross = x * ly - y * lx;
        s->a += cross;
        s->mx += (2 * x + lx) * cross;
        s->my += (2 * y + ly) * cross;
        /* for (3): per edge, its tails' places in their faces' frames, x_2e - x_2e+1 + l
         * (here lx = -l for the odd half-edge), in hout, by edge: (3) then reads no
         * positions */
        if (odd) {
            hout[2 * e] = (hout[2 * e] - x) - lx;
            hout[2 * e + 1] = (hout[2 * e + 1] - y) - ly;
        } else {
            hout[2 * e] = x;
            hout[2 * e + 1] = y;
        }
    }
    return 0;
}

/* Pass (3) of walk_impl: the polygon vectors h = -e g (20), by edge, into hout. */
static inline __attribute__((always_inline)) void
polygon_vectors(const int32_t *etail, const int32_t *ehead, const double *vec,
                const double *pos, Py_ssize_t ne, const int32_t *face, const FaceSum *sums,
                double *hout, const int far)
{
    /* (3) the polygon vectors, by edge: each side's vector from its tail to its face's
     * centroid (the outer face's: to the edge's midpoint), the right one + l; g = right -
     * left, h = -e g (20). With x_s the tail of side s in its face's frame and c_s that
     * face's centroid there, g = (c_1 - x_1 + l) - (c_0 - x_0) = (c_1 - c_0) + (x_0 - x_1
     * + l), the last term from (2): only the two faces are read. An edge of the outer face
     * (only in a bounded network, which has no image shifts) takes its tails again, as (2)
     * did. */
    for (Py_ssize_t e = 0; e < ne; e++) {
        if (far && e + FACES_AHEAD / 2 < ne) {
            __builtin_prefetch(&sums[face[2 * e + FACES_AHEAD]]);
            __builtin_prefetch(&sums[face[2 * e + FACES_AHEAD + 1]]);
        }
        const FaceSum *s0 = &sums[face[2 * e]], *s1 = &sums[face[2 * e + 1]];
        double gx, gy;
        if (s0->a > 0.0 && s1->a > 0.0) {
            gx = (s1->mx - s0->mx) + hout[2 * e];
            gy = (s1->my - s0->my) + hout[2 * e + 1];
        } else {
            const double lx = vec[2 * e], ly = vec[2 * e + 1];
            double side[2][2];
            for (int odd = 0; odd < 2; odd++) {
                const FaceSum *sf = odd ? s1 : s0;
                const int64_t t = odd ? ehead[e] : etail[e];
                if (sf->a <= 0.0) {
                    side[odd][0] = 0.5 * (odd ? -lx : lx);
                    side[odd][1] = 0.5 * (odd ? -ly : ly);
                } else { /* no image shifts (a periodic cell's error is raised later) */
                    side[odd][0] = sf->mx - (pos[2 * t] - sf->rx);
                    side[odd][1] = sf->my - (pos[2 * t + 1] - sf->ry);
                }
            }
            gx = (side[1][0] + lx) - side[0][0];
            gy = (side[1][1] + ly) - side[0][1];
        }
        hout[2 * e] = -gy;
        hout[2 * e + 1] = gx;
    }
}

/* The walk of walk_faces (below), for int32 (shift32) or int64 image shifts: 0, or what
 * went wrong (1 next is not a permutation, 2 a vertex out of range, 3 next out of range, 4
 * out of memory). */
static inline __attribute__((always_inline)) int
walk_impl(const int32_t *etail, const int32_t *ehead, const double *vec, const int32_t *es32,
          const int64_t *es64, const int32_t *nxt, const double *pos, const double *H,
          Py_ssize_t n, Py_ssize_t nv, int32_t *face, int64_t *size, double *area,
          double *cen, double *hout, Py_ssize_t *nf_out, Py_ssize_t *wraps_out,
          const int shift32, const int32_t *known, Py_ssize_t nf_known)
{
#define ES(i) (shift32 ? (int64_t)es32[i] : es64[i])
    const Py_ssize_t ne = n / 2;
    Py_ssize_t nf = 0, wraps = 0;
    int bad = 0;
    uint64_t *crossing = NULL;   /* bit e: edge e has a non-zero image shift */
    Shifted *shifted = NULL;     /* half-edges with m != 0 */
    Py_ssize_t n_shifted = 0, cap_shifted = 0;
    FaceSum *sums = NULL;        /* per face: root, area and first moment, then centroid */
    crossing = scratch(sizeof(uint64_t) * (size_t)(ne / 64 + 1), 1);
    if (!crossing)
        return 4;
    for (Py_ssize_t e = 0; e < ne; e++) {
        if (ES(2 * e) | ES(2 * e + 1))
            crossing[e >> 6] |= UINT64_C(1) << (e & 63);
    }
#define CROSSING(e) ((crossing[(e) >> 6] >> ((e) & 63)) & 1)
    if (known) { /* (1) from the labels of the same rotation system: no chase */
        bad = known_labels(etail, ehead, nxt, es32, es64, shift32, pos, n, nv, known, nf_known,
                           crossing, face, size, cen, &shifted, &n_shifted,
                           &cap_shifted, &wraps);
        nf = nf_known;
    }
    for (Py_ssize_t h = 0; h < n && !known; h++)
        face[h] = -1;
    /* (1) labels; per face: size, root position (in cen, for now) */
    for (Py_ssize_t r = 0; r < n && !known; r++) {
        if (face[r] >= 0)
            continue;
        const int64_t tr = HE_TAIL(r);
        if ((uint64_t)tr >= (uint64_t)nv) {
            bad = 2;
            break;
        }
        int64_t g = r, k = 0;
        uint64_t crosses = 0;
        do {
            if (face[g] >= 0) { /* not a permutation */
                bad = 1;
                break;
            }
            face[g] = (int32_t)nf;
            crosses |= CROSSING(g >> 1);
            g = nxt[g];
            if ((uint32_t)g >= (uint32_t)n) {
                bad = 3;
                break;
            }
            k++;
        } while (g != r);
        if (bad)
            break;
        size[nf] = k;
        cen[2 * nf] = pos[2 * tr];
        cen[2 * nf + 1] = pos[2 * tr + 1];
        if (crosses && (bad = shifts_round_face(r, k, nxt, es32, es64, shift32, &shifted,
                                                &n_shifted, &cap_shifted, &wraps)))
            break;
        nf++;
    }
#undef CROSSING
    free(crossing);
    if (bad) {
        free(shifted);
        return bad;
    }
    /* walks in root order list each face's half-edges in walk order: into half-edge order
     * (few: the faces at the cell boundary; each half-edge once, in its one face) */
    if ((bad = order_shifted(shifted, n_shifted, n))) {
        free(shifted);
        return bad;
    }
    /* per face, in one place (one cache line for the sums of (2) and the reads of (3)):
     * the root's position, then twice the area and the first moment */
    sums = scratch(sizeof(FaceSum) * (size_t)(nf + 1), 0);
    if (!sums) {
        free(shifted);
        return 4;
    }
    for (Py_ssize_t f = 0; f < nf; f++)
        sums[f] = (FaceSum){cen[2 * f], cen[2 * f + 1], 0.0, 0.0, 0.0};
    /* (2) the sums, by half-edge; (3) the polygon vectors, by edge. Their reads of the
     * face sums are the walk's random accesses: prefetched ahead where the sums do not fit
     * a cache (each pass compiled twice, with and without, for small networks). */
    if (nf > FACES_IN_CACHE)
        bad = face_sums(etail, ehead, vec, pos, H, n, nv, face, sums, shifted, n_shifted, hout, 1);
    else
        bad = face_sums(etail, ehead, vec, pos, H, n, nv, face, sums, shifted, n_shifted, hout, 0);
    if (bad) {
        free(shifted);
        free(sums);
        return bad;
    }
    /* per face: area 0.5 * twice the area; centroid - x_root = moment / (6.0 * area) */
    for (Py_ssize_t f = 0; f < nf; f++) {
        const double half = 0.5 * sums[f].a;
        const double denom = 6.0 * half;
        area[f] = half;
        sums[f].a = half;
        sums[f].mx = sums[f].mx / denom;
        sums[f].my = sums[f].my / denom;
    }
    if (nf > FACES_IN_CACHE)
        polygon_vectors(etail, ehead, vec, pos, ne, face, sums, hout, 1);
    else
        polygon_vectors(etail, ehead, vec, pos, ne, face, sums, hout, 0);
    /* centroids: x_root + (centroid - x_root) */
    for (Py_ssize_t f = 0; f < nf; f++) {
        cen[2 * f] = sums[f].mx + sums[f].rx;
        cen[2 * f + 1] = sums[f].my + sums[f].ry;
    }
    free(shifted);
    free(sums);
    *nf_out = nf;
    *wraps_out = wraps;
    return 0;
#undef ES
}

static PyObject *walk_faces(PyObject *self, PyObject *args)
{
    Py_buffer tb, hb_, vb, sb, nb, pb, Hb, fb, zb, ab, cb, gb, kb = {0};
    Py_ssize_t nf_known = 0;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*w*w*w*w*w*|y*n", &tb, &hb_, &vb, &sb, &nb, &pb,
                          &Hb, &fb, &zb, &ab, &cb, &gb, &kb, &nf_known))
        return NULL;
    Py_buffer *all[] = {&tb, &hb_, &vb, &sb, &nb, &pb, &Hb, &fb, &zb, &ab, &cb, &gb};
    PyObject *ret = NULL;
    Py_ssize_t ne = tb.len / 4, n = 2 * ne, nv = pb.len / 16;
    if (check_buffer(&hb_, ne, 4, "head") || check_buffer(&vb, 2 * ne, 8, "vec") ||
        (sb.len != 2 * ne * 4 && check_buffer(&sb, 2 * ne, 8, "shift")) ||
        check_buffer(&nb, n, 4, "nxt") ||
        check_buffer(&Hb, 4, 8, "H") || check_buffer(&fb, n, 4, "face") ||
        check_buffer(&zb, n, 8, "size") || check_buffer(&ab, n, 8, "area") ||
        check_buffer(&cb, 2 * n, 8, "centroid") || check_buffer(&gb, 2 * ne, 8, "h") ||
        (kb.buf && kb.len && check_buffer(&kb, n, 4, "known faces")))
        goto done;
    const int32_t *known = kb.buf && kb.len ? kb.buf : NULL;
    if (known && (nf_known < 0 || nf_known > n)) {
        PyErr_SetString(PyExc_ValueError, "walk_faces: number of known faces out of range");
        goto done;
    }
    if (n >= INT32_MAX) {
        PyErr_SetString(PyExc_OverflowError, "walk_faces: too many half-edges for int32");
        goto done;
    }
    const int32_t *etail = tb.buf, *ehead = hb_.buf;
    const int64_t *es64 = sb.buf;
    const int32_t *es32 = sb.len == 2 * ne * 4 && ne > 0 ? sb.buf : NULL;
    const int32_t *nxt = nb.buf;
    const double *vec = vb.buf, *pos = pb.buf, *H = Hb.buf;
    int32_t *face = fb.buf;
    int64_t *size = zb.buf;
    double *area = ab.buf, *cen = cb.buf, *hout = gb.buf;
    if (nv >= INT32_MAX) {
        PyErr_SetString(PyExc_OverflowError, "walk_faces: too many vertices for int32");
        goto done;
    }
    /* vertices and next checked on the walk round each face (no passes of their own) */
    Py_ssize_t nf = 0, wraps = 0;
    int bad = 0;
    Py_BEGIN_ALLOW_THREADS
    if (es32)
        bad = walk_impl(etail, ehead, vec, es32, NULL, nxt, pos, H, n, nv, face, size, area,
                        cen, hout, &nf, &wraps, 1, known, nf_known);
    else
        bad = walk_impl(etail, ehead, vec, NULL, es64, nxt, pos, H, n, nv, face, size, area,
                        cen, hout, &nf, &wraps, 0, known, nf_known);
    Py_END_ALLOW_THREADS
    if (bad) {
        if (bad == 4)
            PyErr_NoMemory();
        else
            PyErr_SetString(PyExc_ValueError,
                            bad == 1   ? "walk_faces: next is not a permutation"
                            : bad == 2 ? "walk_faces: vertex out of range"
                                       : "walk_faces: next out of range");
        goto done;
    }
    ret = Py_BuildValue("nn", nf, wraps);
done:
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        PyBuffer_Release(all[i]);
    if (kb.buf)
        PyBuffer_Release(&kb);
    return ret;
}

#undef HE_TAIL

/* ------------------------------------------------------------------------------------ */
/* duplicate keys                                                                         */
/* ------------------------------------------------------------------------------------ */

static int cmp_u64(const void *x, const void *y)
{
    uint64_t p = *(const uint64_t *)x, q = *(const uint64_t *)y;
    return (p > q) - (p < q);
}

/* has_duplicate_contacts(i1 int64[m], i2 int64[m], shift int64[2m], n[, repeats out
 * uint8[1]]) -> bool: whether two contacts may join the same pair of particles with the
 * same image shift (oriented from the lower row to the higher). repeats[0]: 1 when two
 * contacts may join the same pair, whatever their shifts (a small periodic cell, or a
 * duplicate), else 0: then no change of the shifts alone can make a duplicate (the next
 * frame's check, Snapshot.validated(like=)). Bucketed by the lower row (counting sort), compared
 * inside a bucket: linear for the bounded degrees of a contact network. A key is one
 * uint64 (the higher row, 32 bits, and the two shifts, 16 bits each: 8 bytes a contact);
 * rows beyond int32 or shifts beyond int16 answer True, and the caller's exact check
 * decides. Three passes: the rows are checked as they are counted, the shifts as they are
 * filed. */
static PyObject *has_duplicate_contacts(PyObject *self, PyObject *args)
{
    Py_buffer ab, bb, sb, rb = {0};
    Py_ssize_t na;
    if (!PyArg_ParseTuple(args, "y*y*y*n|w*", &ab, &bb, &sb, &na, &rb))
        return NULL;
    Py_ssize_t m = ab.len / 8;
    int repeats = 0;
    PyObject *ret = NULL;
    int32_t *start = NULL;
    uint64_t *key = NULL;
    if (check_buffer(&bb, m, 8, "i2") || check_buffer(&sb, 2 * m, 8, "shift") || na < 0 ||
        (rb.buf && check_buffer(&rb, 1, 1, "repeats")))
        goto done;
    const int64_t *i1 = ab.buf, *i2 = bb.buf, *sh = sb.buf;
    if (na >= INT32_MAX || m >= INT32_MAX) {
        repeats = 1;
        ret = PyBool_FromLong(1);
        goto done;
    }
    start = scratch(((size_t)na + 1) * sizeof(int32_t), 1);
    key = scratch(sizeof(uint64_t) * (size_t)(m ? m : 1), 0);
    if (!start || !key) {
        PyErr_NoMemory();
        goto done;
    }
    int dup = 0, out_of_range = 0, fits = 1;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k < m; k++) {
        const int64_t a = i1[k], b = i2[k];
        if ((uint64_t)a >= (uint64_t)na || (uint64_t)b >= (uint64_t)na) {
            out_of_range = 1;
            break;
        }
        start[(a <= b ? a : b) + 1]++;
    }
    if (out_of_range)
        m = na = 0; /* skip the rest */
    for (Py_ssize_t v = 0; v < na; v++)
        start[v + 1] += start[v];
    for (Py_ssize_t k = 0; k < m; k++) {
        const int forward = i1[k] <= i2[k];
        const int64_t sx = forward ? sh[2 * k] : -sh[2 * k];
        const int64_t sy = forward ? sh[2 * k + 1] : -sh[2 * k + 1];
        if (sx <= -32768 || sx >= 32768 || sy <= -32768 || sy >= 32768) {
            fits = 0;
            break;
        }
        const int32_t j = start[forward ? i1[k] : i2[k]]++;
        key[j] = (uint64_t)(forward ? i2[k] : i1[k]) << 32 |
                 (uint64_t)(uint16_t)(sx + 32768) << 16 | (uint64_t)(uint16_t)(sy + 32768);
    }
    if (!fits)
        na = 0;
    int32_t lo = 0;
    for (Py_ssize_t v = 0; v < na && !dup; v++) {
        int32_t hi = start[v];
        if (hi - lo > 32) { /* a hub: sort its keys so that equal ones are adjacent */
            qsort(key + lo, (size_t)(hi - lo), sizeof(uint64_t), cmp_u64);
            for (int32_t i = lo + 1; i < hi && !dup; i++) {
                dup = key[i] == key[i - 1];
                repeats |= key[i] >> 32 == key[i - 1] >> 32; /* the same higher row */
            }
        } else {
            for (int32_t i = lo + 1; i < hi && !dup; i++) {
                for (int32_t j = lo; j < i; j++) {
                    repeats |= key[i] >> 32 == key[j] >> 32;
                    if (key[i] == key[j]) {
                        dup = 1;
                        break;
                    }
                }
            }
        }
        lo = hi;
    }
    Py_END_ALLOW_THREADS
    if (out_of_range) {
        PyErr_SetString(PyExc_ValueError, "has_duplicate_contacts: row out of range");
        goto done;
    }
    repeats |= dup || !fits;
    ret = PyBool_FromLong(dup || !fits);
done:
    if (ret && rb.buf)
        *(uint8_t *)rb.buf = (uint8_t)repeats;
    if (rb.buf)
        PyBuffer_Release(&rb);
    free(start);
    free(key);
    PyBuffer_Release(&ab);
    PyBuffer_Release(&bb);
    PyBuffer_Release(&sb);
    return ret;
}

/* ------------------------------------------------------------------------------------ */
/* pruning                                                                                */
/* ------------------------------------------------------------------------------------ */

/* Peeling by XOR: each particle keeps its number of live contacts and the XOR of their
 * indices, so a leaf's one live contact is that XOR (no incidence lists). */
typedef struct {
    int32_t contacts; /* live contacts (a self-contact counts twice, as both its ends) */
    int32_t walls;    /* live wall contacts */
    int32_t xor_of;   /* XOR of the live contacts' indices (int32: 12 bytes a particle) */
} Peel;

static inline int32_t uf_find(int32_t *parent, int32_t x)
{
    while (parent[x] != x) {
        parent[x] = parent[parent[x]]; /* path halving */
        x = parent[x];
    }
    return x;
}

/* prune_contacts(i1 int64[m], i2 int64[m], wall_rows int64[w], floating, alive out
 *                bool[n], edge_alive out bool[m]) -> (rattlers, dangling, floating)
 *
 * graph.prune in one call, the same sets. The 2-core (the particles left when those of
 * degree < 2 are removed over and over, which does not depend on the order of removal):
 * a queue of leaves, peeled by XOR (wall contacts count; the wall is never removed). With
 * ``floating``, the connected components by union-find (int32 roots, path halving) in the
 * same pass over the contacts: of all the contacts and every wall contact joined to one
 * node for the walls. Peeling leaves never cuts the 2-core (what it removes are trees
 * hanging from one vertex of it, or from the walls), so the components of all the
 * contacts, restricted to the 2-core, are the 2-core's own. The main
 * one is the walls' when a wall contact is alive, else the one with the most alive
 * particles, the first such in order of each component's smallest alive particle (numpy's
 * argmax over labels numbered by smallest node, as graph.prune's); every other alive
 * particle floats and is dropped. The edges' flags are those of the 2-core (graph.prune
 * returns only the particles). */
static PyObject *prune_contacts(PyObject *self, PyObject *args)
{
    Py_buffer ab, bb, wb, lb, eb;
    int floating;
    if (!PyArg_ParseTuple(args, "y*y*y*pw*w*", &ab, &bb, &wb, &floating, &lb, &eb))
        return NULL;
    Py_buffer *all[] = {&ab, &bb, &wb, &lb, &eb};
    PyObject *ret = NULL;
    Py_ssize_t m = ab.len / 8, nw = wb.len / 8, n = lb.len;
    Peel *peel = NULL;
    int32_t *queue = NULL, *parent = NULL, *count = NULL;
    if (check_buffer(&bb, m, 8, "i2") || check_buffer(&eb, m, 1, "edge_alive"))
        goto done;
    if (2 * m + nw >= INT32_MAX || n >= INT32_MAX) {
        PyErr_SetString(PyExc_OverflowError, "prune_contacts: too many contacts for int32");
        goto done;
    }
    const int64_t *i1 = ab.buf, *i2 = bb.buf, *wr = wb.buf;
    unsigned char *alive = lb.buf, *ealive = eb.buf;
    for (Py_ssize_t k = 0; k < nw; k++) {
        if (wr[k] < 0 || wr[k] >= n) {
            PyErr_SetString(PyExc_ValueError, "prune_contacts: wall row out of range");
            goto done;
        }
    }
    peel = scratch(sizeof(Peel) * (size_t)(n + 1), 1);
    queue = scratch(sizeof(int32_t) * (size_t)(n + 1), 0); /* later: each particle's root */
    parent = floating ? scratch(sizeof(int32_t) * (size_t)(n + 2), 0) : NULL;
    if (!peel || !queue || (floating && !parent)) {
        PyErr_NoMemory();
        goto done;
    }
    Py_ssize_t n_rattlers = 0, n_dangling = 0, n_floating = 0;
    int out_of_range = 0, oom = 0;
    const int32_t wall_node = (int32_t)n;
    Py_BEGIN_ALLOW_THREADS
    if (floating)
        for (Py_ssize_t v = 0; v <= n; v++)
            parent[v] = (int32_t)v;
    for (Py_ssize_t k = 0; k < m; k++) {
        const int64_t a = i1[k], b = i2[k];
        if ((uint64_t)a >= (uint64_t)n || (uint64_t)b >= (uint64_t)n) {
            out_of_range = 1; /* checked on the way: no pass of its own */
            break;
        }
        peel[a].contacts++;
        peel[a].xor_of ^= (int32_t)k;
        peel[b].contacts++;
        peel[b].xor_of ^= (int32_t)k;
        ealive[k] = 1;
        if (floating) { /* roots are the smallest nodes */
            const int32_t x = uf_find(parent, (int32_t)a), y = uf_find(parent, (int32_t)b);
            if (x < y)
                parent[y] = x;
            else if (y < x)
                parent[x] = y;
        }
    }
    for (Py_ssize_t k = 0; k < nw && !out_of_range; k++) {
        peel[wr[k]].walls++;
        if (floating) {
            const int32_t x = uf_find(parent, (int32_t)wr[k]), y = uf_find(parent, wall_node);
            if (x < y)
                parent[y] = x;
            else if (y < x)
                parent[x] = y;
        }
    }
    Py_ssize_t head = 0, tail = 0;
    for (Py_ssize_t v = 0; v < n && !out_of_range; v++) {
        const int32_t deg = peel[v].contacts + peel[v].walls;
        alive[v] = deg > 0;
        n_rattlers += deg == 0;
        if (deg == 1)
            queue[tail++] = (int32_t)v; /* removed once, when first a leaf */
    }
    while (head < tail) {
        const int32_t v = queue[head++];
        alive[v] = 0;
        if (peel[v].contacts == 0) { /* its one live edge, if any, is a wall contact */
            peel[v].walls = 0;
            continue;
        }
        /* a leaf has one live contact (a self-contact counts twice: never a leaf's) */
        const int32_t k = peel[v].xor_of;
        ealive[k] = 0;
        peel[v].contacts = 0;
        peel[v].xor_of = 0;
        const int64_t w = i1[k] == v ? i2[k] : i1[k];
        peel[w].xor_of ^= k;
        peel[w].contacts--;
        if (alive[w] && peel[w].contacts + peel[w].walls == 1) /* (from 1 to 0: queued) */
            queue[tail++] = (int32_t)w;
    }
    n_dangling = tail; /* each leaf queued once; rattlers never */
    int any_alive = 0;
    for (Py_ssize_t v = 0; v < n && floating && !any_alive && !out_of_range; v++)
        any_alive = alive[v];
    if (floating && any_alive) {
        int32_t *root = queue, main = -1;
        int walls_alive = 0;
        for (Py_ssize_t k = 0; k < nw && !walls_alive; k++)
            walls_alive = alive[wr[k]];
        for (Py_ssize_t v = 0; v < n; v++)
            root[v] = alive[v] ? uf_find(parent, (int32_t)v) : -1;
        if (walls_alive) {
            main = uf_find(parent, wall_node);
        } else if ((count = scratch(sizeof(int32_t) * (size_t)(n + 1), 1))) {
            for (Py_ssize_t v = 0; v < n; v++)
                if (root[v] >= 0)
                    count[root[v]]++;
            /* components met in order of their smallest alive particle; the first of the
             * largest wins (each component's count read once, then cleared) */
            int32_t best = 0;
            for (Py_ssize_t v = 0; v < n; v++) {
                const int32_t r = root[v];
                if (r >= 0 && count[r]) {
                    if (count[r] > best) {
                        best = count[r];
                        main = r;
                    }
                    count[r] = 0;
                }
            }
        } else {
            oom = 1;
        }
        for (Py_ssize_t v = 0; v < n && !oom; v++) {
            if (root[v] >= 0 && root[v] != main) {
                alive[v] = 0;
                n_floating++;
            }
        }
    }
    Py_END_ALLOW_THREADS
    if (out_of_range) {
        PyErr_SetString(PyExc_ValueError, "prune_contacts: row out of range");
        goto done;
    }
    if (oom) {
        PyErr_NoMemory();
        goto done;
    }
    ret = Py_BuildValue("nnn", n_rattlers, n_dangling, n_floating);
done:
    free(peel);
    free(queue);
    free(parent);
    free(count);
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        PyBuffer_Release(all[i]);
    return ret;
}

/* network_edges(i1 int64[m], i2 int64[m], vertex_of_row int32[n], pos float64[2n],
 *               periodic, H float64[4], shift int64[2m], tail out int32[m], head out
 *               int32[m], vec out float64[2m], eshift out int32 or int64[2m], contact out
 *               int32 or int64[m])
 *   -> E, or -1 when a shift does not fit int32 eshift (the caller asks again with int64):
 * the contacts between two kept particles (vertex_of_row >= 0), in order, as edges of the
 * network: their vertices, contact vectors, shifts and contact rows in the first E rows of
 * the outputs (int32 shifts and rows: half the memory of the network's copies). The
 * contact vector l = x2 - x1 + H n with the operations of contact_geometry (the same
 * numbers), so the snapshot needs to keep no (M, 2) array of them for the network. */
static PyObject *network_edges(PyObject *self, PyObject *args)
{
    Py_buffer ab, bb, vb, pb, Hb, sb, tb, hb, ob, eb, cb;
    int periodic;
    if (!PyArg_ParseTuple(args, "y*y*y*y*py*y*w*w*w*w*w*", &ab, &bb, &vb, &pb, &periodic, &Hb,
                          &sb, &tb, &hb, &ob, &eb, &cb))
        return NULL;
    Py_buffer *all[] = {&ab, &bb, &vb, &pb, &Hb, &sb, &tb, &hb, &ob, &eb, &cb};
    PyObject *ret = NULL;
    Py_ssize_t m = ab.len / 8, n = vb.len / 4;
    if (check_buffer(&bb, m, 8, "i2") || check_buffer(&pb, 2 * n, 8, "pos") ||
        check_buffer(&Hb, 4, 8, "H") || check_buffer(&sb, 2 * m, 8, "shift") ||
        check_buffer(&tb, m, 4, "tail") || check_buffer(&hb, m, 4, "head") ||
        check_buffer(&ob, 2 * m, 8, "vec"))
        goto done;
    const int es32 = eb.len == 2 * m * 4 && m > 0, c32 = cb.len == m * 4 && m > 0;
    if ((!es32 && check_buffer(&eb, 2 * m, 8, "eshift")) ||
        (!c32 && check_buffer(&cb, m, 8, "contact")))
        goto done;
    if ((c32 && m >= INT32_MAX) || n >= INT32_MAX) {
        PyErr_SetString(PyExc_OverflowError, "network_edges: too many contacts for int32");
        goto done;
    }
    const int64_t *i1 = ab.buf, *i2 = bb.buf, *sh = sb.buf;
    const int32_t *vr = vb.buf;
    const double *pos = pb.buf, *H = Hb.buf;
    int32_t *tail = tb.buf, *head = hb.buf;
    int64_t *es = eb.buf, *contact = cb.buf;
    int32_t *es_32 = eb.buf, *contact_32 = cb.buf;
    double *vec = ob.buf;
    Py_ssize_t e = 0;
    int overflow = 0, out_of_range = 0;
    Py_BEGIN_ALLOW_THREADS
    const double ha = H[0], hb_ = H[1], hc = H[2], hd = H[3];
    for (Py_ssize_t k = 0; k < m; k++) {
        if ((uint64_t)i1[k] >= (uint64_t)n || (uint64_t)i2[k] >= (uint64_t)n) {
            out_of_range = 1; /* checked on the way: no pass of its own */
            break;
        }
        const int32_t a = vr[i1[k]], b = vr[i2[k]];
        if (a < 0 || b < 0)
            continue;
        double lx = pos[2 * i2[k]] - pos[2 * i1[k]];
        double ly = pos[2 * i2[k] + 1] - pos[2 * i1[k] + 1];
        const int64_t nx = sh[2 * k], ny = sh[2 * k + 1];
        if (periodic) { /* as contact_geometry: l = sep + H n */
            double tx = (double)nx * ha + hb_ * (double)ny;
            double ty = (double)ny * hd;
            if (hc != 0.0)
                ty += hc * (double)nx;
            lx += tx;
            ly += ty;
        }
        tail[e] = a;
        head[e] = b;
        vec[2 * e] = lx;
        vec[2 * e + 1] = ly;
        if (es32) {
            if (nx <= -INT32_MAX || nx >= INT32_MAX || ny <= -INT32_MAX || ny >= INT32_MAX) {
                overflow = 1;
                break;
            }
            es_32[2 * e] = (int32_t)nx;
            es_32[2 * e + 1] = (int32_t)ny;
        } else {
            es[2 * e] = nx;
            es[2 * e + 1] = ny;
        }
        if (c32)
            contact_32[e] = (int32_t)k;
        else
            contact[e] = k;
        e++;
    }
    Py_END_ALLOW_THREADS
    if (out_of_range) {
        PyErr_SetString(PyExc_ValueError, "network_edges: row out of range");
        goto done;
    }
    ret = PyLong_FromSsize_t(overflow ? -1 : e);
done:
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        PyBuffer_Release(all[i]);
    return ret;
}

/* ------------------------------------------------------------------------------------ */
/* snapshot validation                                                                    */
/* ------------------------------------------------------------------------------------ */

/* How far ahead the id lookups prefetch (ids in no order: random access to the table). */
#define ROWS_AHEAD 32

/* id_table(ids int64[n], lo, table out int32[range]) -> whether the ids are unique:
 * table[id - lo] = row, -1 where no id (the caller checked lo <= ids < lo + range). The
 * rows are int32 (n < 2^31): half the bytes of int64 for the lookups' random reads. */
static PyObject *id_table(PyObject *self, PyObject *args)
{
    Py_buffer ib, tb;
    long long lo;
    if (!PyArg_ParseTuple(args, "y*Lw*", &ib, &lo, &tb))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = ib.len / 8, range = tb.len / 4;
    if (n >= INT32_MAX) {
        PyErr_SetString(PyExc_OverflowError, "id_table: too many ids for int32 rows");
        goto done;
    }
    const int64_t *ids = ib.buf;
    int32_t *tab = tb.buf;
    int unique = 1, out_of_range = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k < range; k++)
        tab[k] = -1;
    for (Py_ssize_t i = 0; i < n; i++) {
        if (i + ROWS_AHEAD < n) /* random writes: ask for a slot further on (see rows_of_ids) */
            __builtin_prefetch(&tab[ids[i + ROWS_AHEAD] - lo], 1);
        const uint64_t j = (uint64_t)ids[i] - (uint64_t)lo; /* ids below lo wrap round */
        if (j >= (uint64_t)range) {
            out_of_range = 1; /* checked on the way: no pass of its own */
            break;
        }
        int32_t *slot = &tab[j];
        if (*slot >= 0)
            unique = 0;
        *slot = (int32_t)i;
    }
    Py_END_ALLOW_THREADS
    if (out_of_range) {
        PyErr_SetString(PyExc_ValueError, "id_table: id out of range");
        goto done;
    }
    ret = PyBool_FromLong(unique);
done:
    PyBuffer_Release(&ib);
    PyBuffer_Release(&tb);
    return ret;
}

/* rows_of_ids(ids int64[m], lo, table int32[range], rows out int64[m]) -> (number of ids
 * not in the table, index of the first): rows[k] = table[ids[k] - lo] (-1 if unknown). */
static PyObject *rows_of_ids(PyObject *self, PyObject *args)
{
    Py_buffer ib, tb, rb;
    long long lo;
    if (!PyArg_ParseTuple(args, "y*Ly*w*", &ib, &lo, &tb, &rb))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t m = ib.len / 8, range = tb.len / 4;
    if (check_buffer(&rb, m, 8, "rows"))
        goto done;
    const int64_t *ids = ib.buf;
    const int32_t *tab = tb.buf;
    int64_t *rows = rb.buf;
    Py_ssize_t bad = 0, first = -1;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k < m; k++) {
        /* ids in no order (a dump's rows) make these gathers random: ask for the row of
         * an id further on while this one is looked up (a prefetch never faults) */
        if (k + ROWS_AHEAD < m) {
            uint64_t ja = (uint64_t)ids[k + ROWS_AHEAD] - (uint64_t)lo;
            if (ja < (uint64_t)range)
                __builtin_prefetch(&tab[ja]);
        }
        /* unsigned compare: ids below lo wrap round to huge values */
        uint64_t j = (uint64_t)ids[k] - (uint64_t)lo;
        int64_t r = j < (uint64_t)range ? tab[j] : -1;
        rows[k] = r;
        if (r < 0) {
            if (!bad)
                first = k;
            bad++;
        }
    }
    Py_END_ALLOW_THREADS
    ret = Py_BuildValue("nn", bad, first);
done:
    PyBuffer_Release(&ib);
    PyBuffer_Release(&tb);
    PyBuffer_Release(&rb);
    return ret;
}

/* rint to an integer (ties to even, as numpy's rint): adding and subtracting 1.5 * 2^52
 * rounds any |x| < 2^51 in the default rounding mode, without a libm call per value. */
static inline int64_t round_to_int(double x)
{
    const double big = 6755399441055744.0; /* 1.5 * 2^52 */
    if (fabs(x) < 2251799813685248.0)      /* 2^51 */
        return (int64_t)((x + big) - big);
    return (int64_t)nearbyint(x);
}

/* The image shift n = round(-Hinv r) of a contact whose separation is s = x2 - x1 and whose
 * approximate vector is r (s + branch, or s), and l = s + H n, with snapshot._times'
 * operations in its order (x a + b y; y d, + c x when c != 0): contact_geometry and
 * frame_geometry get the same numbers. Hinv = (ia ib; ic id), H = (ha hb; hc hd). */
static inline __attribute__((always_inline)) void
image_shift(double ia, double ib, double ic, double id, double ha, double hb, double hc,
            double hd, double sx, double sy, double rx, double ry, int64_t *nx, int64_t *ny,
            double *lx, double *ly)
{
    double fx = rx * ia + ib * ry;
    double fy = ry * id;
    if (ic != 0.0)
        fy += ic * rx;
    *nx = round_to_int(-fx);
    *ny = round_to_int(-fy);
    double tx = (double)*nx * ha + hb * (double)*ny;
    double ty = (double)*ny * hd;
    if (hc != 0.0)
        ty += hc * (double)*nx;
    *lx = sx + tx;
    *ly = sy + ty;
}

/* contact_geometry(pos float64[2N], i1 int64[M], i2 int64[M], branch float64[2M] or empty,
 *                  periodic, H float64[4], Hinv float64[4], shift out int64[2M], l out
 *                  float64[2M] or empty, tolerance, absolute) -> (number of bad branch
 *                  vectors, first)
 *
 * Snapshot.contact_shifts in one pass, with the same operations in the same order (the same
 * numbers to the bit): sep = x2 - x1; on a periodic cell n = rint(-Hinv (sep + branch))
 * (sep alone without branch vectors), l = sep + H n; a branch vector is bad when
 * max|l + branch| > tolerance max|branch| + absolute. l is written only when asked for
 * (network_edges computes it again, the same way, for the network's edges). */
static PyObject *contact_geometry(PyObject *self, PyObject *args)
{
    Py_buffer pb, ab, bb, brb, Hb, Ib, sb, lb;
    int periodic;
    double tol, abs_tol;
    if (!PyArg_ParseTuple(args, "y*y*y*y*py*y*w*w*dd", &pb, &ab, &bb, &brb, &periodic, &Hb,
                          &Ib, &sb, &lb, &tol, &abs_tol))
        return NULL;
    Py_buffer *all[] = {&pb, &ab, &bb, &brb, &Hb, &Ib, &sb, &lb};
    PyObject *ret = NULL;
    Py_ssize_t n = pb.len / 16, m = ab.len / 8;
    int has_branch = brb.len != 0;
    if (check_buffer(&bb, m, 8, "i2") || (has_branch && check_buffer(&brb, 2 * m, 8, "branch")) ||
        check_buffer(&Hb, 4, 8, "H") || check_buffer(&Ib, 4, 8, "Hinv") ||
        check_buffer(&sb, 2 * m, 8, "shift") || (lb.len != 0 && check_buffer(&lb, 2 * m, 8, "l")))
        goto done;
    const int keep_l = lb.len != 0;
    const double *pos = pb.buf, *br = brb.buf, *H = Hb.buf, *Hi = Ib.buf;
    const int64_t *i1 = ab.buf, *i2 = bb.buf;
    int64_t *sh = sb.buf;
    double *l = lb.buf;
    Py_ssize_t bad = 0, first = -1;
    int out_of_range = 0;
    Py_BEGIN_ALLOW_THREADS
    const double ia = Hi[0], ib = Hi[1], ic = Hi[2], id = Hi[3];
    const double ha = H[0], hb = H[1], hc = H[2], hd = H[3];
    for (Py_ssize_t k = 0; k < m; k++) {
        if ((uint64_t)i1[k] >= (uint64_t)n || (uint64_t)i2[k] >= (uint64_t)n) {
            out_of_range = 1; /* checked on the way: no pass of its own */
            break;
        }
        double sx = pos[2 * i2[k]] - pos[2 * i1[k]];
        double sy = pos[2 * i2[k] + 1] - pos[2 * i1[k] + 1];
        int64_t nx = 0, ny = 0;
        double lx = sx, ly = sy;
        if (periodic) {
            double rx = sx, ry = sy;
            if (has_branch) {
                rx = sx + br[2 * k];
                ry = sy + br[2 * k + 1];
            }
            /* as snapshot._times: x a + b y; y d (+ c x when c != 0) */
            image_shift(ia, ib, ic, id, ha, hb, hc, hd, sx, sy, rx, ry, &nx, &ny, &lx, &ly);
        }
        sh[2 * k] = nx;
        sh[2 * k + 1] = ny;
        if (keep_l) {
            l[2 * k] = lx;
            l[2 * k + 1] = ly;
        }
        if (has_branch) {
            double ex = fabs(lx + br[2 * k]), ey = fabs(ly + br[2 * k + 1]);
            double err = ex > ey ? ex : ey;
            double bx = fabs(br[2 * k]), by = fabs(br[2 * k + 1]);
            double size = bx > by ? bx : by;
            if (err > tol * size + abs_tol) {
                if (!bad)
                    first = k;
                bad++;
            }
        }
    }
    Py_END_ALLOW_THREADS
    if (out_of_range) {
        PyErr_SetString(PyExc_ValueError, "contact_geometry: row out of range");
        goto done;
    }
    ret = Py_BuildValue("nn", bad, first);
done:
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        PyBuffer_Release(all[i]);
    return ret;
}

/* ------------------------------------------------------------------------------------ */
/* sums over the contacts                                                                 */
/* ------------------------------------------------------------------------------------ */

#define N_CONTACT_SUMS 20
#define SUM_BLOCK 256

typedef double v2d __attribute__((vector_size(16))); /* two lanes (GCC/clang vectors) */

/* The square roots of both lanes: one sqrtpd on x86-64 (SSE2), correctly rounded as the
 * scalar sqrt is (the same bits). */
#if defined(__SSE2__)
#include <emmintrin.h>
static inline v2d sqrt_lanes(v2d x) { return (v2d)_mm_sqrt_pd((__m128d)x); }
#else
static inline v2d sqrt_lanes(v2d x) { return (v2d){sqrt(x[0]), sqrt(x[1])}; }
#endif

/* contact_sums' block of contacts lo .. hi, W at a time (one in each lane of vector type
 * VT, W = 2 or 4), into t[0 .. N_CONTACT_SUMS) (t[8], the count, is the caller's): each
 * lane's terms are the scalar ones, the lanes added in pairs. Returns where the contacts
 * left over (fewer than W) begin. */
#define DEFINE_CONTACT_BLOCK(NAME, VT, W, SQRT, ATTR)                                      \
    ATTR static inline Py_ssize_t NAME(const double *f, const double *lv, double sign,     \
                                const int64_t *sh, int has_shift, const double *H,         \
                                Py_ssize_t lo, Py_ssize_t hi, double *t)                   \
    {                                                                                      \
        const double ha = H[0], hb = H[1], hc = H[2], hd = H[3];                           \
        VT b[N_CONTACT_SUMS];                                                              \
        for (int i = 0; i < N_CONTACT_SUMS; i++)                                           \
            b[i] = (VT){0.0};                                                              \
        Py_ssize_t k = lo;                                                                 \
        for (; k + (W) - 1 < hi; k += (W)) {                                               \
            VT fx, fy, lx, ly;                                                             \
            for (int j = 0; j < (W); j++) {                                                \
                fx[j] = f[2 * (k + j)];                                                    \
                fy[j] = f[2 * (k + j) + 1];                                                \
                lx[j] = lv[2 * (k + j)];                                                   \
                ly[j] = lv[2 * (k + j) + 1];                                               \
            }                                                                              \
            lx = sign * lx;                                                                \
            ly = sign * ly;                                                                \
            b[0] += fx * lx;                                                               \
            b[1] += fx * ly;                                                               \
            b[2] += fy * lx;                                                               \
            b[3] += fy * ly;                                                               \
            if (has_shift) {                                                               \
                VT nxs, nys;                                                               \
                for (int j = 0; j < (W); j++) {                                            \
                    nxs[j] = (double)sh[2 * (k + j)];                                      \
                    nys[j] = (double)sh[2 * (k + j) + 1];                                  \
                }                                                                          \
                const VT tx = nxs * ha + hb * nys;                                         \
                VT ty = nys * hd;                                                          \
                if (hc != 0.0)                                                             \
                    ty += hc * nxs;                                                        \
                b[4] += fx * tx;                                                           \
                b[5] += fx * ty;                                                           \
                b[6] += fy * tx;                                                           \
                b[7] += fy * ty;                                                           \
            }                                                                              \
            const VT r2 = lx * lx + ly * ly;                                               \
            const VT inv = 1.0 / SQRT(r2);                                                 \
            const VT nx = lx * inv, ny = ly * inv;                                         \
            const VT c = nx * nx - ny * ny, sn = 2.0 * nx * ny;                            \
            const VT fn = -(fx * nx + fy * ny), ft = fy * nx - fx * ny;                    \
            b[9] += c;                                                                     \
            b[10] += sn;                                                                   \
            b[11] += c * c;                                                                \
            b[12] += c * sn;                                                               \
            b[13] += sn * sn;                                                              \
            b[14] += fn;                                                                   \
            b[15] += c * fn;                                                               \
            b[16] += sn * fn;                                                              \
            b[17] += ft;                                                                   \
            b[18] += c * ft;                                                               \
            b[19] += sn * ft;                                                              \
        }                                                                                  \
        for (int i = 0; i < N_CONTACT_SUMS; i++) {                                         \
            double sum = b[i][0] + b[i][1];                                                \
            if ((W) == 4)                                                                  \
                sum += b[i][(W) - 2] + b[i][(W) - 1];                                      \
            t[i] = sum;                                                                    \
        }                                                                                  \
        return k;                                                                          \
    }

DEFINE_CONTACT_BLOCK(contact_block_2, v2d, 2, sqrt_lanes, )

/* Four lanes where the machine has AVX2 (asked once, at run time; the build stays for any
 * x86-64): the same terms, a quarter of the divisions and square roots. No FMA: the
 * products are rounded as the scalar ones are. */
#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define HAVE_CONTACT_BLOCK_4 1
typedef double v4d __attribute__((vector_size(32)));
__attribute__((target("avx2"))) static inline v4d sqrt_lanes_4(v4d x)
{
    return (v4d)_mm256_sqrt_pd((__m256d)x);
}
DEFINE_CONTACT_BLOCK(contact_block_4, v4d, 4, sqrt_lanes_4, __attribute__((target("avx2"))))
#endif

/* contact_sums(force float64[2M], l float64[2M], l_sign, shift int64[2M] or empty, H
 * float64[4], out float64[20]): the sums over contacts of the stress (8), sum f_i l_j
 * (out[0:4], l = l_sign * the given l), of the periodic boundary stress (4), sum f_i (H n)_j
 * (out[4:8], zero without shifts), and of the orientation statistics with n = l / |l|,
 * c = nx^2 - ny^2, s = 2 nx ny, fn = -f.n, ft = fy nx - fx ny: out[8:14] = M, sum c,
 * sum s, sum c c, sum c s, sum s s; out[14:20] = sum fn, sum c fn, sum s fn, sum ft,
 * sum c ft, sum s ft. The terms from n = l / |l| (the numpy path rounds them its own way),
 * summed by blocks, four contacts at a time (AVX2) or two: the paths agree to round-off.
 * lanes (optional): 2 keeps to two lanes. */
static PyObject *contact_sums(PyObject *self, PyObject *args)
{
    Py_buffer fb, lb, sb, Hb, ob;
    double sign;
    int lanes = 0; /* 0: four where the machine can, else two (2: two, for the tests) */
    if (!PyArg_ParseTuple(args, "y*y*dy*y*w*|i", &fb, &lb, &sign, &sb, &Hb, &ob, &lanes))
        return NULL;
    Py_buffer *all[] = {&fb, &lb, &sb, &Hb, &ob};
    PyObject *ret = NULL;
    Py_ssize_t m = fb.len / 16;
    int has_shift = sb.len != 0;
    if (check_buffer(&lb, 2 * m, 8, "l") || (has_shift && check_buffer(&sb, 2 * m, 8, "shift")) ||
        check_buffer(&Hb, 4, 8, "H") || check_buffer(&ob, N_CONTACT_SUMS, 8, "out"))
        goto done;
    const double *f = fb.buf, *lv = lb.buf, *H = Hb.buf;
    const int64_t *sh = sb.buf;
    double *out = ob.buf;
#ifdef HAVE_CONTACT_BLOCK_4
    static int avx2 = -1;
    if (avx2 < 0) {
        __builtin_cpu_init();
        avx2 = __builtin_cpu_supports("avx2") ? 1 : 0;
    }
    const int lanes4 = avx2 && lanes != 2;
#else
    const int lanes4 = 0;
#endif
    Py_BEGIN_ALLOW_THREADS
    double total[N_CONTACT_SUMS] = {0};
    const double ha = H[0], hb = H[1], hc = H[2], hd = H[3];
    for (Py_ssize_t lo = 0; lo < m; lo += SUM_BLOCK) {
        Py_ssize_t hi = lo + SUM_BLOCK < m ? lo + SUM_BLOCK : m;
        double t[N_CONTACT_SUMS];
        Py_ssize_t k = lanes4 ? contact_block_4(f, lv, sign, sh, has_shift, H, lo, hi, t)
                              : contact_block_2(f, lv, sign, sh, has_shift, H, lo, hi, t);
        for (; k < hi; k++) { /* those the lanes left over, one at a time */
            double fx = f[2 * k], fy = f[2 * k + 1];
            double lx = sign * lv[2 * k], ly = sign * lv[2 * k + 1];
            t[0] += fx * lx;
            t[1] += fx * ly;
            t[2] += fy * lx;
            t[3] += fy * ly;
            if (has_shift) {
                double nxs = (double)sh[2 * k], nys = (double)sh[2 * k + 1];
                double tx = nxs * ha + hb * nys, ty = nys * hd;
                if (hc != 0.0)
                    ty += hc * nxs;
                t[4] += fx * tx;
                t[5] += fx * ty;
                t[6] += fy * tx;
                t[7] += fy * ty;
            }
            double inv = 1.0 / sqrt(lx * lx + ly * ly);
            double nx = lx * inv, ny = ly * inv;
            double c = nx * nx - ny * ny, sn = 2.0 * nx * ny;
            double fn = -(fx * nx + fy * ny), ft = fy * nx - fx * ny;
            t[9] += c;
            t[10] += sn;
            t[11] += c * c;
            t[12] += c * sn;
            t[13] += sn * sn;
            t[14] += fn;
            t[15] += c * fn;
            t[16] += sn * fn;
            t[17] += ft;
            t[18] += c * ft;
            t[19] += sn * ft;
        }
        t[8] = (double)(hi - lo);
        for (int i = 0; i < N_CONTACT_SUMS; i++)
            total[i] += t[i];
    }
    for (int i = 0; i < N_CONTACT_SUMS; i++)
        out[i] = total[i];
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        PyBuffer_Release(all[i]);
    return ret;
}

/* edge_sums(a float64[2E], b float64[2E], out float64[4]): sum a_i b_j over the rows (the
 * sums of (19) and (25)), by blocks. */
static PyObject *edge_sums(PyObject *self, PyObject *args)
{
    Py_buffer ab, bb, ob;
    if (!PyArg_ParseTuple(args, "y*y*w*", &ab, &bb, &ob))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t m = ab.len / 16;
    if (check_buffer(&bb, 2 * m, 8, "b") || check_buffer(&ob, 4, 8, "out"))
        goto done;
    const double *a = ab.buf, *b = bb.buf;
    double *out = ob.buf;
    Py_BEGIN_ALLOW_THREADS
    double t0 = 0, t1 = 0, t2 = 0, t3 = 0;
    for (Py_ssize_t lo = 0; lo < m; lo += SUM_BLOCK) {
        Py_ssize_t hi = lo + SUM_BLOCK < m ? lo + SUM_BLOCK : m;
        double s0 = 0, s1 = 0, s2 = 0, s3 = 0;
        for (Py_ssize_t k = lo; k < hi; k++) {
            s0 += a[2 * k] * b[2 * k];
            s1 += a[2 * k] * b[2 * k + 1];
            s2 += a[2 * k + 1] * b[2 * k];
            s3 += a[2 * k + 1] * b[2 * k + 1];
        }
        t0 += s0;
        t1 += s1;
        t2 += s2;
        t3 += s3;
    }
    out[0] = t0;
    out[1] = t1;
    out[2] = t2;
    out[3] = t3;
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&ab);
    PyBuffer_Release(&bb);
    PyBuffer_Release(&ob);
    return ret;
}

/* ------------------------------------------------------------------------------------ */
/* the increment                                                                          */
/* ------------------------------------------------------------------------------------ */

/* periodic_displacements(pos0 float64[2N0], rows0 int64[n], o0 float64[2], Hinv0 float64[4],
 *                        pos1 float64[2N1], rows1 int64[n], o1 float64[2], Hinv1
 *                        float64[4], H1 float64[4], u out float64[2n]): the displacement
 * X1 - x0 of each particle (rows0 at the reference time, rows1 now) to its image nearest
 * the affinely mapped reference position, as strain._unwrapped_pair computes it without
 * image flags, operation for operation: s0 = Hinv0 (x0 - o0), ds = Hinv1 (x1 - o1) - s0,
 * ds -= rint(ds), X1 = H1 (s0 + ds) + o1. */
static void times2(const double *M, double x, double y, double *ox, double *oy)
{
    /* snapshot._times: x a + b y; y d (+ c x when c != 0) */
    *ox = x * M[0] + M[1] * y;
    double t = y * M[3];
    if (M[2] != 0.0)
        t += M[2] * x;
    *oy = t;
}

static PyObject *periodic_displacements(PyObject *self, PyObject *args)
{
    Py_buffer p0b, r0b, o0b, i0b, p1b, r1b, o1b, i1b, h1b, ub;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*y*w*", &p0b, &r0b, &o0b, &i0b, &p1b, &r1b,
                          &o1b, &i1b, &h1b, &ub))
        return NULL;
    Py_buffer *all[] = {&p0b, &r0b, &o0b, &i0b, &p1b, &r1b, &o1b, &i1b, &h1b, &ub};
    PyObject *ret = NULL;
    Py_ssize_t n = r0b.len / 8, n0 = p0b.len / 16, n1 = p1b.len / 16;
    if (check_buffer(&r1b, n, 8, "rows1") || check_buffer(&o0b, 2, 8, "o0") ||
        check_buffer(&o1b, 2, 8, "o1") || check_buffer(&i0b, 4, 8, "Hinv0") ||
        check_buffer(&i1b, 4, 8, "Hinv1") || check_buffer(&h1b, 4, 8, "H1") ||
        check_buffer(&ub, 2 * n, 8, "u"))
        goto done;
    const double *p0 = p0b.buf, *p1 = p1b.buf, *o0 = o0b.buf, *o1 = o1b.buf;
    const double *I0 = i0b.buf, *I1 = i1b.buf, *H1 = h1b.buf;
    const int64_t *r0 = r0b.buf, *r1 = r1b.buf;
    double *u = ub.buf;
    int out_of_range = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k < n; k++) {
        if ((uint64_t)r0[k] >= (uint64_t)n0 || (uint64_t)r1[k] >= (uint64_t)n1) {
            out_of_range = 1; /* checked on the way: no pass of its own */
            break;
        }
        double x0 = p0[2 * r0[k]], y0 = p0[2 * r0[k] + 1];
        double x1 = p1[2 * r1[k]], y1 = p1[2 * r1[k] + 1];
        double s0x, s0y, dx, dy, X, Y;
        times2(I0, x0 - o0[0], y0 - o0[1], &s0x, &s0y);
        times2(I1, x1 - o1[0], y1 - o1[1], &dx, &dy);
        dx -= s0x;
        dy -= s0y;
        dx -= nearbyint(dx);
        dy -= nearbyint(dy);
        s0x += dx;
        s0y += dy;
        times2(H1, s0x, s0y, &X, &Y);
        X += o1[0];
        Y += o1[1];
        u[2 * k] = X - x0;
        u[2 * k + 1] = Y - y0;
    }
    Py_END_ALLOW_THREADS
    if (out_of_range) {
        PyErr_SetString(PyExc_ValueError, "periodic_displacements: row out of range");
        goto done;
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        PyBuffer_Release(all[i]);
    return ret;
}

/* edge_differences(u float64[2V], tail int32[E], head int32[E], out float64[2E]):
 * out[e] = u[head[e]] - u[tail[e]], the relative displacements Delta l of (19). */
static PyObject *edge_differences(PyObject *self, PyObject *args)
{
    Py_buffer ub, tb, hb, ob;
    if (!PyArg_ParseTuple(args, "y*y*y*w*", &ub, &tb, &hb, &ob))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t nv = ub.len / 16, ne = tb.len / 4;
    if (check_buffer(&hb, ne, 4, "head") || check_buffer(&ob, 2 * ne, 8, "out"))
        goto done;
    const double *u = ub.buf;
    const int32_t *t = tb.buf, *h = hb.buf;
    double *out = ob.buf;
    int out_of_range = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t e = 0; e < ne; e++) {
        if ((uint32_t)t[e] >= (uint64_t)nv || (uint32_t)h[e] >= (uint64_t)nv) {
            out_of_range = 1; /* checked on the way: no pass of its own */
            break;
        }
        out[2 * e] = u[2 * h[e]] - u[2 * t[e]];
        out[2 * e + 1] = u[2 * h[e] + 1] - u[2 * t[e] + 1];
    }
    Py_END_ALLOW_THREADS
    if (out_of_range) {
        PyErr_SetString(PyExc_ValueError, "edge_differences: vertex out of range");
        goto done;
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&ub);
    PyBuffer_Release(&tb);
    PyBuffer_Release(&hb);
    PyBuffer_Release(&ob);
    return ret;
}

/* same_bytes(a, b) -> whether the two buffers hold the same bytes (memcmp): equality of
 * two integer arrays of one dtype in one call (np.array_equal makes a bool array first). */
static PyObject *same_bytes(PyObject *self, PyObject *args)
{
    Py_buffer ab, bb;
    if (!PyArg_ParseTuple(args, "y*y*", &ab, &bb))
        return NULL;
    int same = ab.len == bb.len && (ab.len == 0 || memcmp(ab.buf, bb.buf, (size_t)ab.len) == 0);
    PyBuffer_Release(&ab);
    PyBuffer_Release(&bb);
    return PyBool_FromLong(same);
}

/* find(data, offset, marker) -> position of the first marker at or after offset, or -1:
 * memchr for its first byte (rare in numeric rows), then a compare. */
static PyObject *find(PyObject *self, PyObject *args)
{
    Py_buffer db, mb;
    Py_ssize_t offset;
    if (!PyArg_ParseTuple(args, "y*ny*", &db, &offset, &mb))
        return NULL;
    Py_ssize_t found = -1;
    if (mb.len > 0 && offset >= 0 && offset <= db.len) {
        const char *base = db.buf, *p = base + offset, *end = base + db.len;
        const char *m = mb.buf;
        Py_BEGIN_ALLOW_THREADS
        while (end - p >= mb.len) {
            const char *q = memchr(p, m[0], (size_t)(end - p - mb.len + 1));
            if (!q)
                break;
            if (memcmp(q, m, (size_t)mb.len) == 0) {
                found = q - base;
                break;
            }
            p = q + 1;
        }
        Py_END_ALLOW_THREADS
    }
    PyBuffer_Release(&db);
    PyBuffer_Release(&mb);
    return PyLong_FromSsize_t(found);
}

/* keep_freed_memory(mmap_threshold, trim_threshold[, mmap_max]) -> bool: glibc malloc
 * serves blocks below mmap_threshold from the heap (all blocks when mmap_max = 0: no block
 * gets its own mapping) and keeps up to trim_threshold of free heap instead of returning it
 * to the system, so arrays freed and allocated again frame after frame are not faulted in
 * afresh each time. False where the allocator is not glibc's. */
static PyObject *keep_freed_memory(PyObject *self, PyObject *args)
{
    Py_ssize_t mmap_threshold, trim_threshold, mmap_max = -1;
    if (!PyArg_ParseTuple(args, "nn|n", &mmap_threshold, &trim_threshold, &mmap_max))
        return NULL;
#ifdef __GLIBC__
    int ok = mallopt(M_MMAP_THRESHOLD, (int)mmap_threshold) &&
             mallopt(M_TRIM_THRESHOLD, (int)trim_threshold);
    if (ok && mmap_max >= 0)
        ok = mallopt(M_MMAP_MAX, (int)mmap_max);
    return PyBool_FromLong(ok);
#else
    return PyBool_FromLong(0);
#endif
}

/* reserve_hugepage_heap(nbytes) -> int: grow the heap by about nbytes at once (one block
 * malloc'ed and freed: with keep_freed_memory's trim threshold above nbytes the free heap is
 * kept, untouched, so it costs address space, not memory) and advise transparent huge pages
 * on the new part (madvise MADV_HUGEPAGE). Blocks later carved from it are faulted in 2 MB at
 * a time instead of 4 kB: a 200 000-disk frame in a fresh process takes ~20 000 page faults
 * fewer. Returns the bytes advised, 0 where the block did not come from the heap (mmap'ed,
 * or not glibc), the kernel has no THP, or madvise refused. */
static PyObject *reserve_hugepage_heap(PyObject *self, PyObject *args)
{
    Py_ssize_t nbytes;
    if (!PyArg_ParseTuple(args, "n", &nbytes))
        return NULL;
    long advised = 0;
#if defined(__GLIBC__) && defined(MADV_HUGEPAGE)
    const uintptr_t huge = (uintptr_t)2 << 20;
    if (nbytes > 0) {
        uintptr_t lo = (uintptr_t)sbrk(0);
        void *block = malloc((size_t)nbytes);
        uintptr_t hi = (uintptr_t)sbrk(0);
        /* from the heap only if the block ends below the break and the break moved (it
         * may start in the free top of the heap, below the old break) */
        int from_heap = block && lo != (uintptr_t)-1 && hi > lo
                        && (uintptr_t)block + (size_t)nbytes <= hi;
        free(block);
        if (from_heap) {
            uintptr_t start = (lo + huge - 1) & ~(huge - 1), end = hi & ~(huge - 1);
            if (end > start && madvise((void *)start, end - start, MADV_HUGEPAGE) == 0)
                advised = (long)(end - start);
        }
    }
#endif
    return PyLong_FromLong(advised);
}

/* line_end(data, offset, n) -> (end, count): end is the offset just past the n-th newline
 * at or after offset, or -1 when fewer follow; count is how many were found (at most n).
 * memchr per line, without the GIL: the readers' row counting (bytes.count runs at about
 * 1 GB/s here, and numpy's nonzero over a mask costs a pass and an array more). */
static PyObject *line_end(PyObject *self, PyObject *args)
{
    Py_buffer db;
    Py_ssize_t offset, n;
    if (!PyArg_ParseTuple(args, "y*nn", &db, &offset, &n))
        return NULL;
    if (offset < 0 || offset > db.len || n < 0) {
        PyBuffer_Release(&db);
        PyErr_SetString(PyExc_ValueError, "line_end: offset or count out of range");
        return NULL;
    }
    Py_ssize_t count = 0, found = -1;
    const char *base = db.buf, *p = base + offset, *end = base + db.len;
    Py_BEGIN_ALLOW_THREADS
    while (count < n && p < end) {
        const char *q = memchr(p, '\n', (size_t)(end - p));
        if (!q)
            break;
        count++;
        p = q + 1;
    }
    if (count == n)
        found = p - base;
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&db);
    return Py_BuildValue("nn", found, count);
}

#include "_kernel_frames.h" /* the in-situ frame's kernels */

static PyMethodDef methods[] = {
    FRAME_METHODS
    {"reserve_hugepage_heap", reserve_hugepage_heap, METH_VARARGS,
     "reserve_hugepage_heap(nbytes) -> bytes advised"},
    {"keep_freed_memory", keep_freed_memory, METH_VARARGS,
     "keep_freed_memory(mmap_threshold, trim_threshold[, mmap_max]) -> bool"},
    {"parse_rows", parse_rows, METH_VARARGS,
     "parse_rows(data, offset, nrows, ncols, out[, split_bytes]) -> end offset or -1 - "
     "first bad row"},
    {"next_half_edges", next_half_edges, METH_VARARGS,
     "next_half_edges(tail, head, vec, n_vertices, nxt) -> -1 or a vertex with a tie"},
    {"walk_faces", walk_faces, METH_VARARGS,
     "walk_faces(tail, head, vec, shift, nxt, pos, H, face, size, area, centroid, h[, known, "
     "F]) -> (number of faces, number wrapping)"},
    {"same_bytes", same_bytes, METH_VARARGS, "same_bytes(a, b) -> whether a and b hold the same bytes"},
    {"rotation_holds", rotation_holds, METH_VARARGS,
     "rotation_holds(tail, head, vec, n_vertices, nxt) -> whether nxt is next_half_edges'"},
    {"has_duplicate_contacts", has_duplicate_contacts, METH_VARARGS,
     "has_duplicate_contacts(i1, i2, shift, n_particles) -> bool"},
    {"find", find, METH_VARARGS, "find(data, offset, marker) -> position or -1"},
    {"line_end", line_end, METH_VARARGS,
     "line_end(data, offset, n) -> (offset past the n-th newline or -1, newlines found)"},
    {"network_edges", network_edges, METH_VARARGS,
     "network_edges(i1, i2, vertex_of_row, pos, periodic, H, shift, tail, head, vec, eshift, "
     "contact) -> E"},
    {"prune_contacts", prune_contacts, METH_VARARGS,
     "prune_contacts(i1, i2, wall_rows, floating, alive, edge_alive) -> (rattlers, "
     "dangling, floating)"},
    {"id_table", id_table, METH_VARARGS, "id_table(ids, lo, table) -> unique"},
    {"contact_sums", contact_sums, METH_VARARGS,
     "contact_sums(force, l, l_sign, shift, H, out[20][, lanes])"},
    {"edge_sums", edge_sums, METH_VARARGS, "edge_sums(a, b, out[4])"},
    {"periodic_displacements", periodic_displacements, METH_VARARGS,
     "periodic_displacements(pos0, rows0, o0, Hinv0, pos1, rows1, o1, Hinv1, H1, u)"},
    {"edge_differences", edge_differences, METH_VARARGS,
     "edge_differences(u, tail, head, out)"},
    {"rows_of_ids", rows_of_ids, METH_VARARGS,
     "rows_of_ids(ids, lo, table, rows) -> (number unknown, first unknown)"},
    {"contact_geometry", contact_geometry, METH_VARARGS,
     "contact_geometry(pos, i1, i2, branch, periodic, H, Hinv, shift, l, tolerance, "
     "absolute) -> (number of bad branch vectors, first)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel",
                                    "Compiled kernels of dem_strain (optional).", -1,
                                    methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
