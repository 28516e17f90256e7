/* Kernels of the in-situ frame (dem_strain.protocols.frames), included by _kernel.c after
 * its helpers (scratch, check_buffer). Each replaces a chain of numpy calls on the frames
 * the LAMMPS runner builds every k steps, where at ~3x10^4 contacts the per-call overhead
 * and the temporaries of numpy cost more than the arithmetic; the numpy code stays the
 * reference (tests/test_kernel.py compares them).
 *
 *  frame_contacts  canonical_contacts: property/local and pair/local rows oriented
 *                  id1 < id2 and sorted by (id1, id2) (a counting sort by id1, then by
 *                  id2 within each id1), force = normal + tangential and branch, with the
 *                  flips; and, when the atom ids are lo .. lo + n - 1, each contact's rows.
 *  max_overlap     the blow-up check's largest overlap / smaller radius.
 */

/* One contact as it is sorted: the sort keys and what the output needs (read from the
 * input once, in order: the input rows are never gathered at random afterwards). */
typedef struct {
    int64_t id2;
    double bx, by; /* the branch, flipped */
    double fx, fy; /* normal + tangential force, flipped */
    int64_t k;     /* input row */
} ContactKey;

/* (id2, branch x, branch y, input row): the order of np.lexsort((by, bx, id2)) (stable) */
static inline int contact_key_less(const ContactKey *a, const ContactKey *b)
{
    if (a->id2 != b->id2)
        return a->id2 < b->id2;
    if (a->bx != b->bx)
        return a->bx < b->bx;
    if (a->by != b->by)
        return a->by < b->by;
    return a->k < b->k;
}

static int contact_key_cmp(const void *x, const void *y)
{
    const ContactKey *a = x, *b = y;
    return contact_key_less(a, b) ? -1 : (contact_key_less(b, a) ? 1 : 0);
}

/* frame_contacts(pairs float64[2M], forces float64[6M] (fnx fny ftx fty dx dy), lo, n,
 *                id1 out int64[M], id2 out int64[M], force out float64[2M], branch out
 *                float64[2M], rows1 out int64[M], rows2 out int64[M]) -> (status, flags)
 *
 * frames.canonical_contacts, operation for operation: a, b = the ids (float64 -> int64 as
 * numpy's astype, truncation), flip = a > b, id1 = min, id2 = max, sign = -1.0 if flip
 * else 1.0, force = (fn + ft) * sign, branch = (dx, dy) * sign, rows sorted by (id1, id2)
 * and, where a pair comes twice (seen through two images: tiny cells), by the flipped
 * branch, then by input row (numpy's stable sorts). status 1: not done, the caller takes
 * the numpy path (an id not finite or beyond 2^53, an id1 range wider than 4M + 1024 for
 * the counting sort, a repeated pair with a non-finite branch, which numpy's lexsort
 * orders its own way). flags: 1 = every id lies in lo .. lo + n - 1, and rows1/rows2 are
 * id - lo (the snapshot's rows when its ids are lo .. lo + n - 1 in row order; n = 0:
 * never); 2 = id1 < id2 everywhere and no pair repeated (canonical: Snapshot.validated's
 * duplicate search has nothing to find); 4 = some contact joins a particle to itself. */
static PyObject *frame_contacts(PyObject *self, PyObject *args)
{
    Py_buffer pb, fb, ab, bb, ob, rb, r1b, r2b;
    long long lo_id, n_ids;
    if (!PyArg_ParseTuple(args, "y*y*LLw*w*w*w*w*w*", &pb, &fb, &lo_id, &n_ids, &ab, &bb,
                          &ob, &rb, &r1b, &r2b))
        return NULL;
    Py_buffer *all[] = {&pb, &fb, &ab, &bb, &ob, &rb, &r1b, &r2b};
    PyObject *ret = NULL;
    Py_ssize_t m = pb.len / 16;
    int64_t *start = NULL;
    ContactKey *keys = NULL;
    if (check_buffer(&fb, 6 * m, 8, "forces") || check_buffer(&ab, m, 8, "id1") ||
        check_buffer(&bb, m, 8, "id2") || check_buffer(&ob, 2 * m, 8, "force") ||
        check_buffer(&rb, 2 * m, 8, "branch") || check_buffer(&r1b, m, 8, "rows1") ||
        check_buffer(&r2b, m, 8, "rows2"))
        goto done;
    const double *pairs = pb.buf, *fr = fb.buf;
    int64_t *id1 = ab.buf, *id2 = bb.buf, *rows1 = r1b.buf, *rows2 = r2b.buf;
    double *force = ob.buf, *branch = rb.buf;
    int status = 0, flags = 0;
    if (m == 0) {
        ret = Py_BuildValue("ii", 0, n_ids > 0 ? 3 : 2);
        goto done;
    }
    const double limit = 9007199254740992.0; /* 2^53: exact integers, no overflow */
    int64_t lo = INT64_MAX, hi = INT64_MIN;
    for (Py_ssize_t k = 0; k < m; k++) {
        double x = pairs[2 * k], y = pairs[2 * k + 1];
        if (!(x > -limit && x < limit && y > -limit && y < limit)) { /* NaN too */
            status = 1;
            break;
        }
        int64_t a = (int64_t)x, b = (int64_t)y;
        int64_t lower = a < b ? a : b;
        if (lower < lo)
            lo = lower;
        if (lower > hi)
            hi = lower;
    }
    if (!status && (uint64_t)(hi - lo) > 4 * (uint64_t)m + 1024)
        status = 1;
    if (status) {
        ret = Py_BuildValue("ii", status, 0);
        goto done;
    }
    Py_ssize_t range = (Py_ssize_t)(hi - lo) + 1;
    start = scratch(((size_t)range + 1) * sizeof(int64_t), 1);
    keys = scratch(sizeof(ContactKey) * (size_t)m, 0);
    if (!start || !keys) {
        PyErr_NoMemory();
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    /* counting sort by id1, stable in the input row */
    for (Py_ssize_t k = 0; k < m; k++) {
        int64_t a = (int64_t)pairs[2 * k], b = (int64_t)pairs[2 * k + 1];
        start[(a < b ? a : b) - lo + 1]++;
    }
    for (Py_ssize_t v = 0; v < range; v++)
        start[v + 1] += start[v];
    for (Py_ssize_t k = 0; k < m; k++) {
        int64_t a = (int64_t)pairs[2 * k], b = (int64_t)pairs[2 * k + 1];
        /* the flip's sign, as numpy's 1 - 2 flip: exactly -1.0 or 1.0 */
        double s = a > b ? -1.0 : 1.0;
        const double *f = fr + 6 * k;
        ContactKey *key = &keys[start[(a < b ? a : b) - lo]++];
        key->id2 = a > b ? a : b;
        key->bx = f[4] * s;
        key->by = f[5] * s;
        key->fx = (f[0] + f[2]) * s;
        key->fy = (f[1] + f[3]) * s;
        key->k = k;
    }
    /* start[v] is now the end of id1 = lo + v's run: sort each run by (id2, branch, row) */
    int canonical = 1, self_contact = 0;
    int64_t run = 0;
    for (Py_ssize_t v = 0; v < range && !status; v++) {
        int64_t end = start[v], d = end - run;
        if (d > 32) {
            qsort(keys + run, (size_t)d, sizeof(ContactKey), contact_key_cmp);
        } else {
            for (int64_t i = run + 1; i < end; i++) { /* insertion sort: runs are short */
                ContactKey key = keys[i];
                int64_t j = i - 1;
                while (j >= run && contact_key_less(&key, &keys[j])) {
                    keys[j + 1] = keys[j];
                    j--;
                }
                keys[j + 1] = key;
            }
        }
        const int64_t first = lo + v;
        for (int64_t i = run; i < end; i++) {
            if (keys[i].id2 == first)
                self_contact = 1;
            if (i > run && keys[i].id2 == keys[i - 1].id2) {
                canonical = 0; /* a pair twice: only a finite branch orders it like numpy */
                if (!(isfinite(keys[i].bx) && isfinite(keys[i].by) &&
                      isfinite(keys[i - 1].bx) && isfinite(keys[i - 1].by)))
                    status = 1;
            }
        }
        run = end;
    }
    if (!status) {
        int in_range = n_ids > 0;
        int64_t i = 0;
        for (Py_ssize_t v = 0; v < range; v++) {
            const int64_t first = lo + v;
            for (; i < start[v]; i++) {
                const ContactKey *key = &keys[i];
                id1[i] = first;
                id2[i] = key->id2;
                force[2 * i] = key->fx;
                force[2 * i + 1] = key->fy;
                branch[2 * i] = key->bx;
                branch[2 * i + 1] = key->by;
                const int64_t r1 = first - (int64_t)lo_id, r2 = key->id2 - (int64_t)lo_id;
                rows1[i] = r1;
                rows2[i] = r2;
                if (!(r1 >= 0 && r1 < n_ids && r2 >= 0 && r2 < n_ids))
                    in_range = 0;
            }
        }
        flags = in_range | (canonical && !self_contact ? 2 : 0) | (self_contact ? 4 : 0);
    }
    Py_END_ALLOW_THREADS
    ret = Py_BuildValue("ii", status, flags);
done:
    free(start);
    free(keys);
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        PyBuffer_Release(all[i]);
    return ret;
}

/* max_overlap(radii float64[N], rows1 int64[M], rows2 int64[M], branch float64[2M]) ->
 * float: the largest (r1 + r2 - |branch|) / min(r1, r2) over the contacts, as
 * frames.blowup_reason computes it (|branch| = sqrt(bx bx + by by)); NaN if any term is
 * NaN (numpy's max propagates it); -inf without contacts. */
static PyObject *max_overlap(PyObject *self, PyObject *args)
{
    Py_buffer rb, ab, bb, cb;
    if (!PyArg_ParseTuple(args, "y*y*y*y*", &rb, &ab, &bb, &cb))
        return NULL;
    Py_buffer *all[] = {&rb, &ab, &bb, &cb};
    PyObject *ret = NULL;
    Py_ssize_t n = rb.len / 8, m = ab.len / 8;
    if (check_buffer(&bb, m, 8, "rows2") || check_buffer(&cb, 2 * m, 8, "branch"))
        goto done;
    const double *radii = rb.buf, *br = cb.buf;
    const int64_t *r1 = ab.buf, *r2 = bb.buf;
    for (Py_ssize_t k = 0; k < m; k++) {
        if (r1[k] < 0 || r1[k] >= n || r2[k] < 0 || r2[k] >= n) {
            PyErr_SetString(PyExc_ValueError, "max_overlap: row out of range");
            goto done;
        }
    }
    double worst = -INFINITY;
    int nan = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k < m; k++) {
        double a = radii[r1[k]], b = radii[r2[k]];
        double bx = br[2 * k], by = br[2 * k + 1];
        double dist = bx * bx;
        dist += by * by;
        dist = sqrt(dist);
        double small = (a != a || b != b) ? NAN : (a <= b ? a : b); /* np.minimum */
        double ratio = ((a + b) - dist) / small;
        if (ratio != ratio)
            nan = 1;
        else if (ratio > worst)
            worst = ratio;
    }
    Py_END_ALLOW_THREADS
    ret = PyFloat_FromDouble(nan ? NAN : worst);
done:
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        PyBuffer_Release(all[i]);
    return ret;
}

#define FRAME_METHODS                                                                      \
    {"frame_contacts", frame_contacts, METH_VARARGS,                                       \
     "frame_contacts(pairs, forces, lo, n, id1, id2, force, branch, rows1, rows2) -> "     \
     "(status, flags)"},                                                                   \
    {"max_overlap", max_overlap, METH_VARARGS,                                             \
     "max_overlap(radii, rows1, rows2, branch) -> largest overlap / smaller radius"},
