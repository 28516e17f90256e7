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
 *  frame_forces    frame_contacts' forces and branch vectors for contacts already in its
 *                  order (the overlapped in-situ frame: pairs sorted before pair/local ran).
 *  max_overlap     the blow-up check's largest overlap / smaller radius.
 *  frame_geometry  contact_geometry, max_overlap and the finiteness checks of a frame in one
 *                  pass.
 *  frame_contacts_geometry  frame_contacts and frame_geometry in one call, for atoms that
 *                  are the ids lo .. lo + N - 1 (three passes over the contacts, not five).
 *  frame_atoms     the atom part of build_frame (id order, gathers, image flags) in one pass.
 *  nonzero_rows    the edges with a non-zero image shift.
 *  tilt_fit_sums, unwrapped_displacements  the increment's box-flip fit and displacements
 *                  with image flags, one pass each.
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

/* pair/local row f (fnx fny ftx fty dx dy) seen from id1 = min(a, b): sign -1.0 if flipped
 * (a > b) else 1.0 (numpy's 1 - 2 flip, exactly), force = (fn + ft) * sign, branch = (dx,
 * dy) * sign. The one place these operations are written: frame_forces repeats the sort's. */
static inline void oriented_row(const double *f, int64_t a, int64_t b, double *fx, double *fy,
                                double *bx, double *by)
{
    const double s = a > b ? -1.0 : 1.0;
    *fx = (f[0] + f[2]) * s;
    *fy = (f[1] + f[3]) * s;
    *bx = f[4] * s;
    *by = f[5] * s;
}

/* The counting sort's second pass: each contact's key filed at start[id1 - lo]++ (start
 * holds the runs' starts), stable in the input row. a, b = the ids (float64 -> int64 as
 * numpy's astype), id1 = min, id2 = max, sign = -1.0 if flipped else 1.0 (numpy's 1 - 2 flip:
 * exactly -1.0 or 1.0), force = (fn + ft) * sign, branch = (dx, dy) * sign. fr NULL: no
 * pair/local rows yet, force and branch 0. */
static inline void file_contact_keys(const double *pairs, const double *fr, Py_ssize_t m,
                                     int64_t lo, int64_t *start, ContactKey *keys)
{
    static const double none[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    for (Py_ssize_t k = 0; k < m; k++) {
        int64_t a = (int64_t)pairs[2 * k], b = (int64_t)pairs[2 * k + 1];
        ContactKey *key = &keys[start[(a < b ? a : b) - lo]++];
        key->id2 = a > b ? a : b;
        oriented_row(fr ? fr + 6 * k : none, a, b, &key->fx, &key->fy, &key->bx, &key->by);
        key->k = k;
    }
}

/* One id1's run keys[run .. end) sorted by (id2, branch, row): insertion sort for the
 * short runs of a contact network, qsort beyond 32. */
static inline void sort_contact_run(ContactKey *keys, int64_t run, int64_t end)
{
    if (end - run > 32) {
        qsort(keys + run, (size_t)(end - run), sizeof(ContactKey), contact_key_cmp);
        return;
    }
    for (int64_t i = run + 1; i < end; i++) {
        ContactKey key = keys[i];
        int64_t j = i - 1;
        while (j >= run && contact_key_less(&key, &keys[j])) {
            keys[j + 1] = keys[j];
            j--;
        }
        keys[j + 1] = key;
    }
}

/* frame_contacts(pairs float64[2M], forces float64[6M] (fnx fny ftx fty dx dy), lo, n,
 *                id1 out int64[M], id2 out int64[M], force out float64[2M], branch out
 *                float64[2M], rows1 out int64[M], rows2 out int64[M][, order out
 *                int64[M]]) -> (status, flags)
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
 * duplicate search has nothing to find); 4 = some contact joins a particle to itself.
 * order (optional): the input row of each output row (what frame_forces takes). Empty
 * forces, force and branch: the pairs alone (before pair/local ran), the order of all-zero
 * forces and branch vectors. */
static PyObject *frame_contacts(PyObject *self, PyObject *args)
{
    Py_buffer pb, fb, ab, bb, ob, rb, r1b, r2b, kb = {0};
    long long lo_id, n_ids;
    if (!PyArg_ParseTuple(args, "y*y*LLw*w*w*w*w*w*|w*", &pb, &fb, &lo_id, &n_ids, &ab, &bb,
                          &ob, &rb, &r1b, &r2b, &kb))
        return NULL;
    Py_buffer *all[] = {&pb, &fb, &ab, &bb, &ob, &rb, &r1b, &r2b, &kb};
    PyObject *ret = NULL;
    Py_ssize_t m = pb.len / 16;
    int64_t *start = NULL;
    ContactKey *keys = NULL;
    const int pairs_only = m > 0 && fb.len == 0 && ob.len == 0 && rb.len == 0;
    if ((!pairs_only && (check_buffer(&fb, 6 * m, 8, "forces") ||
                         check_buffer(&ob, 2 * m, 8, "force") ||
                         check_buffer(&rb, 2 * m, 8, "branch"))) ||
        check_buffer(&ab, m, 8, "id1") || check_buffer(&bb, m, 8, "id2") ||
        check_buffer(&r1b, m, 8, "rows1") || check_buffer(&r2b, m, 8, "rows2") ||
        (kb.obj && check_buffer(&kb, m, 8, "order")))
        goto done;
    const double *pairs = pb.buf, *fr = pairs_only ? NULL : fb.buf;
    int64_t *id1 = ab.buf, *id2 = bb.buf, *rows1 = r1b.buf, *rows2 = r2b.buf;
    int64_t *order = kb.obj ? kb.buf : NULL;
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
    file_contact_keys(pairs, fr, m, lo, start, keys);
    /* start[v] is now the end of id1 = lo + v's run: sort each run by (id2, branch, row)
     * and write it out while it is in cache */
    int canonical = 1, self_contact = 0, in_range = n_ids > 0;
    int64_t run = 0;
    for (Py_ssize_t v = 0; v < range && !status; v++) {
        int64_t end = start[v];
        sort_contact_run(keys, run, end);
        const int64_t first = lo + v, r1 = first - (int64_t)lo_id;
        const int r1_ok = r1 >= 0 && r1 < n_ids;
        for (int64_t i = run; i < end; i++) {
            const ContactKey *key = &keys[i];
            if (key->id2 == first)
                self_contact = 1;
            if (i > run && key->id2 == keys[i - 1].id2) {
                canonical = 0; /* a pair twice: only a finite branch orders it like numpy */
                if (!(isfinite(key->bx) && isfinite(key->by) && isfinite(keys[i - 1].bx) &&
                      isfinite(keys[i - 1].by)))
                    status = 1;
            }
            id1[i] = first;
            id2[i] = key->id2;
            if (!pairs_only) {
                force[2 * i] = key->fx;
                force[2 * i + 1] = key->fy;
                branch[2 * i] = key->bx;
                branch[2 * i + 1] = key->by;
            }
            const int64_t r2 = key->id2 - (int64_t)lo_id;
            if (order)
                order[i] = key->k;
            rows1[i] = r1;
            rows2[i] = r2;
            if (!(r1_ok && r2 >= 0 && r2 < n_ids))
                in_range = 0;
        }
        run = end;
    }
    if (!status)
        flags = in_range | (canonical && !self_contact ? 2 : 0) | (self_contact ? 4 : 0);
    Py_END_ALLOW_THREADS
    ret = Py_BuildValue("ii", status, flags);
done:
    free(start);
    free(keys);
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        if (all[i]->obj)
            PyBuffer_Release(all[i]);
    return ret;
}

/* frame_forces(pairs float64[2M], forces float64[6M] (fnx fny ftx fty dx dy), order
 *              int64[M], force out float64[2M], branch out float64[2M]) -> None
 *
 * The forces and branch vectors of frame_contacts for contacts already in order (order[i]
 * = the input row of output row i, as frame_contacts gives it): the same operations
 * (oriented_row), so the same numbers, without sorting again. */
static PyObject *frame_forces(PyObject *self, PyObject *args)
{
    Py_buffer pb, fb, kb, ob, rb;
    if (!PyArg_ParseTuple(args, "y*y*y*w*w*", &pb, &fb, &kb, &ob, &rb))
        return NULL;
    Py_buffer *all[] = {&pb, &fb, &kb, &ob, &rb};
    PyObject *ret = NULL;
    Py_ssize_t m = pb.len / 16;
    if (check_buffer(&fb, 6 * m, 8, "forces") || check_buffer(&kb, m, 8, "order") ||
        check_buffer(&ob, 2 * m, 8, "force") || check_buffer(&rb, 2 * m, 8, "branch"))
        goto done;
    const double *pairs = pb.buf, *fr = fb.buf;
    const int64_t *order = kb.buf;
    double *force = ob.buf, *branch = rb.buf;
    int out_of_range = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < m; i++) {
        const int64_t k = order[i];
        if ((uint64_t)k >= (uint64_t)m) {
            out_of_range = 1;
            break;
        }
        oriented_row(fr + 6 * k, (int64_t)pairs[2 * k], (int64_t)pairs[2 * k + 1],
                     &force[2 * i], &force[2 * i + 1], &branch[2 * i], &branch[2 * i + 1]);
    }
    Py_END_ALLOW_THREADS
    if (out_of_range) {
        PyErr_SetString(PyExc_ValueError, "frame_forces: order out of range");
        goto done;
    }
    ret = Py_NewRef(Py_None);
done:
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        PyBuffer_Release(all[i]);
    return ret;
}

/* Whether a contact's branch vector b misses the image vector l of its shift by more than
 * tol * max|b| + abs_tol in either component (frame_geometry's check, in its operations). */
static inline int branch_misses(double lx, double ly, double bx, double by, double tol,
                                double abs_tol)
{
    double ex = fabs(lx + bx), ey = fabs(ly + by);
    double err = ex > ey ? ex : ey;
    double ax = fabs(bx), ay = fabs(by);
    double size = ax > ay ? ax : ay;
    return err > tol * size + abs_tol;
}

/* max_overlap's step: the overlap of radii a, b at branch (bx, by) over the smaller radius,
 * folded into the largest so far (worst) or the NaN flag. */
static inline void fold_overlap(double a, double b, double bx, double by, int *nan,
                                double *worst)
{
    double dist = bx * bx;
    dist += by * by;
    dist = sqrt(dist);
    double small = (a != a || b != b) ? NAN : (a <= b ? a : b); /* np.minimum */
    double ratio = ((a + b) - dist) / small;
    if (ratio != ratio)
        *nan = 1;
    else if (ratio > *worst)
        *worst = ratio;
}

/* Whether every position (2n values) and every radius (n, when there are radii) is finite. */
static inline void finite_atoms(const double *pos, const double *radii, Py_ssize_t n,
                                int has_radii, int *finite_pos, int *finite_radii)
{
    for (Py_ssize_t i = 0; i < 2 * n; i++)
        *finite_pos &= isfinite(pos[i]) != 0;
    for (Py_ssize_t i = 0; has_radii && i < n; i++)
        *finite_radii &= isfinite(radii[i]) != 0;
}

/* frame_contacts_geometry(pairs float64[2M], forces float64[6M], lo, pos float64[2n],
 *                         radii float64[n] or empty, periodic, H float64[4], Hinv float64[4],
 *                         tolerance, absolute, id1 out int64[M], id2 out int64[M], force
 *                         out float64[2M], branch out float64[2M], rows1 out int64[M], rows2
 *                         out int64[M], shift out int64[2M][, order out int64[M]])
 *   -> (status, flags, bad, first, worst)
 *
 * frame_contacts and frame_geometry in one call, for a frame whose atoms are the ids lo ..
 * lo + n - 1 in row order (pos and radii sorted by id): the same outputs, operation for
 * operation (the same numbers to the bit), in three passes over the contacts instead of
 * five and one call instead of two. Every id must lie in lo .. lo + n - 1 (then the
 * counting sort's range is the atoms' and every row is in range: no separate scans);
 * status 1 when one does not, or is not finite, or a repeated pair has a non-finite
 * branch: nothing is written that the caller may use, and it takes the two-kernel (or
 * numpy) path, which names the problem. flags: 2 = canonical (id1 < id2, no pair twice),
 * 4 = a contact joins a particle to itself, and frame_geometry's finite flags shifted by 4
 * (16 = every position finite, 32 = every radius, 64 = every force, 128 = every branch).
 * bad / first / worst: frame_geometry's (the bad branch vectors' count, the first one, the
 * largest overlap / smaller radius: NaN if any is, -inf without contacts or radii).
 * order (optional): the input row of each output row, as frame_contacts'. */
static PyObject *frame_contacts_geometry(PyObject *self, PyObject *args)
{
    Py_buffer pb, fb, xb, qb, Hb, Ib, ab, bb, ob, rb, r1b, r2b, sb;
    long long lo_id;
    int periodic;
    double tol, abs_tol;
    Py_buffer kb = {0};
    if (!PyArg_ParseTuple(args, "y*y*Ly*y*py*y*ddw*w*w*w*w*w*w*|w*", &pb, &fb, &lo_id, &xb, &qb,
                          &periodic, &Hb, &Ib, &tol, &abs_tol, &ab, &bb, &ob, &rb, &r1b, &r2b,
                          &sb, &kb))
        return NULL;
    Py_buffer *all[] = {&pb, &fb, &xb, &qb, &Hb, &Ib, &ab, &bb, &ob, &rb, &r1b, &r2b, &sb};
    PyObject *ret = NULL;
    Py_ssize_t m = pb.len / 16, n = xb.len / 16;
    int64_t *start = NULL;
    ContactKey *keys = NULL;
    const int has_radii = qb.len != 0;
    if (check_buffer(&fb, 6 * m, 8, "forces") || (has_radii && check_buffer(&qb, n, 8, "radii")) ||
        check_buffer(&Hb, 4, 8, "H") || check_buffer(&Ib, 4, 8, "Hinv") ||
        check_buffer(&ab, m, 8, "id1") || check_buffer(&bb, m, 8, "id2") ||
        check_buffer(&ob, 2 * m, 8, "force") || check_buffer(&rb, 2 * m, 8, "branch") ||
        check_buffer(&r1b, m, 8, "rows1") || check_buffer(&r2b, m, 8, "rows2") ||
        check_buffer(&sb, 2 * m, 8, "shift") || (kb.buf && check_buffer(&kb, m, 8, "order")))
        goto done;
    int64_t *order = kb.buf; /* optional: the input row of each output row */
    if (n <= 0) {
        ret = Py_BuildValue("iinnd", 1, 0, (Py_ssize_t)0, (Py_ssize_t)-1, -INFINITY);
        goto done;
    }
    const double *pairs = pb.buf, *fr = fb.buf, *pos = xb.buf, *radii = qb.buf;
    const double *H = Hb.buf, *Hi = Ib.buf;
    int64_t *id1 = ab.buf, *id2 = bb.buf, *rows1 = r1b.buf, *rows2 = r2b.buf, *sh = sb.buf;
    double *force = ob.buf, *branch = rb.buf;
    /* ids as exact doubles: lo .. lo + n - 1, compared as doubles (NaN fails) */
    const double dlo = (double)lo_id, dhi = (double)lo_id + (double)(n - 1);
    if (!(fabs(dlo) < 9007199254740992.0 && fabs(dhi) < 9007199254740992.0)) {
        ret = Py_BuildValue("iinnd", 1, 0, (Py_ssize_t)0, (Py_ssize_t)-1, -INFINITY);
        goto done;
    }
    start = scratch(((size_t)n + 1) * sizeof(int64_t), 1);
    keys = scratch(sizeof(ContactKey) * (size_t)(m ? m : 1), 0);
    if (!start || !keys) {
        PyErr_NoMemory();
        goto done;
    }
    int status = 0, flags = 0, canonical = 1, self_contact = 0, nan = 0;
    Py_ssize_t bad = 0, first = -1;
    double worst = -INFINITY;
    Py_BEGIN_ALLOW_THREADS
    /* pass 1: every id in range, and the counts of the counting sort by id1 (the smaller,
     * truncated as numpy's astype: the ids are whole numbers in range, so exactly) */
    for (Py_ssize_t k = 0; k < m; k++) {
        double x = pairs[2 * k], y = pairs[2 * k + 1];
        if (!(x >= dlo && x <= dhi && y >= dlo && y <= dhi)) {
            status = 1;
            break;
        }
        int64_t a = (int64_t)x, b = (int64_t)y;
        start[(a < b ? a : b) - lo_id + 1]++;
    }
    if (!status) {
        for (Py_ssize_t v = 0; v < n; v++)
            start[v + 1] += start[v];
        /* pass 2: the keys, stable in the input row (frame_contacts' operations) */
        file_contact_keys(pairs, fr, m, (int64_t)lo_id, start, keys);
    }
    int finite_pos = 1, finite_radii = 1, finite_force = 1, finite_branch = 1;
    if (!status)
        finite_atoms(pos, radii, n, has_radii, &finite_pos, &finite_radii);
    const double ia = Hi[0], ib = Hi[1], ic = Hi[2], id = Hi[3];
    const double ha = H[0], hb = H[1], hc = H[2], hd = H[3];
    /* pass 3: each id1's run sorted by (id2, branch, row), written out, and the geometry of
     * each contact (frame_geometry's loop body) while it is in cache */
    int64_t run = 0;
    for (Py_ssize_t v = 0; v < n && !status; v++) {
        int64_t end = start[v];
        sort_contact_run(keys, run, end);
        const int64_t r1 = (int64_t)v, first_id = lo_id + (int64_t)v;
        const double x1 = pos[2 * r1], y1 = pos[2 * r1 + 1];
        const double a = has_radii ? radii[r1] : 0.0;
        for (int64_t i = run; i < end; i++) {
            const ContactKey *key = &keys[i];
            if (key->id2 == first_id)
                self_contact = 1;
            if (i > run && key->id2 == keys[i - 1].id2) {
                canonical = 0;
                if (!(isfinite(key->bx) && isfinite(key->by) && isfinite(keys[i - 1].bx) &&
                      isfinite(keys[i - 1].by)))
                    status = 1;
            }
            const int64_t r2 = key->id2 - lo_id;
            const double bx = key->bx, by = key->by;
            id1[i] = first_id;
            id2[i] = key->id2;
            force[2 * i] = key->fx;
            force[2 * i + 1] = key->fy;
            branch[2 * i] = bx;
            branch[2 * i + 1] = by;
            rows1[i] = r1;
            rows2[i] = r2;
            if (order)
                order[i] = key->k;
            /* frame_geometry */
            double sx = pos[2 * r2] - x1;
            double sy = pos[2 * r2 + 1] - y1;
            int64_t nx = 0, ny = 0;
            double lx = sx, ly = sy;
            if (periodic) {
                double rx = sx + bx, ry = sy + by;
                image_shift(ia, ib, ic, id, ha, hb, hc, hd, sx, sy, rx, ry, &nx, &ny, &lx, &ly);
            }
            sh[2 * i] = nx;
            sh[2 * i + 1] = ny;
            if (branch_misses(lx, ly, bx, by, tol, abs_tol)) {
                if (!bad)
                    first = i;
                bad++;
            }
            finite_force &= (isfinite(key->fx) && isfinite(key->fy)) != 0;
            finite_branch &= (isfinite(bx) && isfinite(by)) != 0;
            if (has_radii)
                fold_overlap(a, radii[r2], bx, by, &nan, &worst);
        }
        run = end;
    }
    if (!status)
        flags = (canonical && !self_contact ? 2 : 0) | (self_contact ? 4 : 0) |
                ((finite_pos | (finite_radii << 1) | (finite_force << 2) | (finite_branch << 3))
                 << 4);
    Py_END_ALLOW_THREADS
    ret = Py_BuildValue("iinnd", status, flags, bad, first, nan ? NAN : worst);
done:
    free(start);
    free(keys);
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        PyBuffer_Release(all[i]);
    if (kb.buf)
        PyBuffer_Release(&kb);
    return ret;
}

/* an integer of 4 or 8 bytes, widened */
static inline int64_t int_at(const void *base, int bytes, Py_ssize_t k)
{
    return bytes == 4 ? (int64_t)((const int32_t *)base)[k] : ((const int64_t *)base)[k];
}

/* frame_atoms(ids int32/int64[n], id bytes, x float64 (rows of ``stride`` doubles, the first
 *             two x y), stride, radius float64[n], types int32/int64[n], type bytes, image
 *             int32/int64[n], image bytes, ids out int64[n], x out float64[2n], radius out
 *             float64[n], types out int64[n], image out int64[2n]) -> lo, or None
 *
 * The atom part of frames.build_frame when the ids are lo .. lo + n - 1, each once (LAMMPS
 * atom ids): every array gathered into id order (row = id - lo; np.take's copies, so the
 * same numbers) and the packed image flags unpacked as build_frame does ((img & 1023) -
 * 512, ((img >> 10) & 1023) - 512, on the int64 value). None when the ids are not that
 * (nothing usable written: the caller sorts by numpy). One pass over the atoms instead of
 * ~20 numpy calls. */
static PyObject *frame_atoms(PyObject *self, PyObject *args)
{
    Py_buffer ib, xb, rb, tb, gb, iob, xob, rob, tob, gob;
    int id_bytes, stride, type_bytes, image_bytes;
    if (!PyArg_ParseTuple(args, "y*iy*iy*y*iy*iw*w*w*w*w*", &ib, &id_bytes, &xb, &stride, &rb,
                          &tb, &type_bytes, &gb, &image_bytes, &iob, &xob, &rob, &tob, &gob))
        return NULL;
    Py_buffer *all[] = {&ib, &xb, &rb, &tb, &gb, &iob, &xob, &rob, &tob, &gob};
    PyObject *ret = NULL;
    int64_t *row_of = NULL;
    if ((id_bytes != 4 && id_bytes != 8) || (type_bytes != 4 && type_bytes != 8) ||
        (image_bytes != 4 && image_bytes != 8) || stride < 2) {
        PyErr_SetString(PyExc_ValueError, "frame_atoms: bad item sizes or stride");
        goto done;
    }
    Py_ssize_t n = ib.len / id_bytes;
    if (check_buffer(&xb, n ? (n - 1) * (Py_ssize_t)stride + 2 : 0, 8, "x") ||
        check_buffer(&rb, n, 8, "radius") || check_buffer(&tb, n, type_bytes, "types") ||
        check_buffer(&gb, n, image_bytes, "image") || check_buffer(&iob, n, 8, "ids out") ||
        check_buffer(&xob, 2 * n, 8, "x out") || check_buffer(&rob, n, 8, "radius out") ||
        check_buffer(&tob, n, 8, "types out") || check_buffer(&gob, 2 * n, 8, "image out"))
        goto done;
    if (n == 0) {
        Py_INCREF(Py_None);
        ret = Py_None;
        goto done;
    }
    const void *ids = ib.buf, *types = tb.buf, *image = gb.buf;
    const double *x = xb.buf, *radius = rb.buf;
    int64_t *ids_out = iob.buf, *types_out = tob.buf, *image_out = gob.buf;
    double *x_out = xob.buf, *radius_out = rob.buf;
    int64_t lo = INT64_MAX, hi = INT64_MIN;
    for (Py_ssize_t k = 0; k < n; k++) {
        int64_t v = int_at(ids, id_bytes, k);
        if (v < lo)
            lo = v;
        if (v > hi)
            hi = v;
    }
    if ((uint64_t)hi - (uint64_t)lo != (uint64_t)(n - 1)) { /* also catches overflow */
        Py_INCREF(Py_None);
        ret = Py_None;
        goto done;
    }
    row_of = scratch(sizeof(int64_t) * (size_t)n, 0);
    if (!row_of) {
        PyErr_NoMemory();
        goto done;
    }
    memset(row_of, 0xff, sizeof(int64_t) * (size_t)n); /* -1: no atom with this id yet */
    int dense = 1;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k < n; k++) {
        int64_t r = int_at(ids, id_bytes, k) - lo;
        if (row_of[r] >= 0) { /* an id twice (so another one missing) */
            dense = 0;
            break;
        }
        row_of[r] = k;
    }
    for (Py_ssize_t r = 0; dense && r < n; r++) {
        const Py_ssize_t k = (Py_ssize_t)row_of[r];
        ids_out[r] = lo + r;
        x_out[2 * r] = x[k * stride];
        x_out[2 * r + 1] = x[k * stride + 1];
        radius_out[r] = radius[k];
        types_out[r] = int_at(types, type_bytes, k);
        const int64_t img = int_at(image, image_bytes, k);
        image_out[2 * r] = (img & 1023) - 512;
        image_out[2 * r + 1] = ((img >> 10) & 1023) - 512;
    }
    Py_END_ALLOW_THREADS
    if (dense) {
        ret = PyLong_FromLongLong(lo);
    } else {
        Py_INCREF(Py_None);
        ret = Py_None;
    }
done:
    free(row_of);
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
    for (Py_ssize_t k = 0; k < m; k++)
        fold_overlap(radii[r1[k]], radii[r2[k]], br[2 * k], br[2 * k + 1], &nan, &worst);
    Py_END_ALLOW_THREADS
    ret = PyFloat_FromDouble(nan ? NAN : worst);
done:
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        PyBuffer_Release(all[i]);
    return ret;
}

/* unwrap(x, y, ix, iy, H): x + H (ix, iy), as x += cell.shift(image) computes it
 * (snapshot._times: ix a + b iy; iy d, + c ix when c != 0). */
static inline void unwrap(const double *H, double x, double y, int64_t ix, int64_t iy,
                          double *ox, double *oy)
{
    double fx = (double)ix, fy = (double)iy;
    double sx = fx * H[0] + H[1] * fy, sy = fy * H[3];
    if (H[2] != 0.0)
        sy += H[2] * fx;
    *ox = x + sx;
    *oy = y + sy;
}

/* tilt_fit_sums(pos0 float64[2N0], img0 int64[2N0], H0 float64[4], rows0 int64[s], pos1
 *               float64[2N1], img1 int64[2N1], H1 float64[4], rows1 int64[s]) ->
 *               (sxx, sxy, syy, rx, ry)
 *
 * The sums of snapshot.continue_cell's affine fit of the unwrapped positions X = x + H
 * image, sampled at rows0 (reference) and rows1 (current): with a = X0 - mean, b = X1_x -
 * mean, sxx = a_x.a_x, sxy = a_x.a_y, syy = a_y.a_y, rx = a_x.b, ry = a_y.b. Summed in
 * order (numpy's means and dot products sum pairwise or by BLAS: the same to round-off;
 * the fit only has to find xy to within half a cell). */
static PyObject *tilt_fit_sums(PyObject *self, PyObject *args)
{
    Py_buffer p0b, i0b, h0b, r0b, p1b, i1b, h1b, r1b;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*", &p0b, &i0b, &h0b, &r0b, &p1b, &i1b,
                          &h1b, &r1b))
        return NULL;
    Py_buffer *all[] = {&p0b, &i0b, &h0b, &r0b, &p1b, &i1b, &h1b, &r1b};
    PyObject *ret = NULL;
    Py_ssize_t n0 = p0b.len / 16, n1 = p1b.len / 16, ns = r0b.len / 8;
    if (check_buffer(&i0b, 2 * n0, 8, "img0") || check_buffer(&h0b, 4, 8, "H0") ||
        check_buffer(&i1b, 2 * n1, 8, "img1") || check_buffer(&h1b, 4, 8, "H1") ||
        check_buffer(&r1b, ns, 8, "rows1"))
        goto done;
    const double *p0 = p0b.buf, *p1 = p1b.buf, *H0 = h0b.buf, *H1 = h1b.buf;
    const int64_t *g0 = i0b.buf, *g1 = i1b.buf, *r0 = r0b.buf, *r1 = r1b.buf;
    for (Py_ssize_t k = 0; k < ns; k++) {
        if (r0[k] < 0 || r0[k] >= n0 || r1[k] < 0 || r1[k] >= n1) {
            PyErr_SetString(PyExc_ValueError, "tilt_fit_sums: row out of range");
            goto done;
        }
    }
    double sxx = 0.0, sxy = 0.0, syy = 0.0, rx = 0.0, ry = 0.0;
    if (ns) {
        double max = 0.0, may = 0.0, mbx = 0.0;
        for (Py_ssize_t k = 0; k < ns; k++) {
            double ax, ay, bx, by;
            unwrap(H0, p0[2 * r0[k]], p0[2 * r0[k] + 1], g0[2 * r0[k]], g0[2 * r0[k] + 1],
                   &ax, &ay);
            unwrap(H1, p1[2 * r1[k]], p1[2 * r1[k] + 1], g1[2 * r1[k]], g1[2 * r1[k] + 1],
                   &bx, &by);
            max += ax;
            may += ay;
            mbx += bx;
        }
        max /= (double)ns;
        may /= (double)ns;
        mbx /= (double)ns;
        for (Py_ssize_t k = 0; k < ns; k++) {
            double ax, ay, bx, by;
            unwrap(H0, p0[2 * r0[k]], p0[2 * r0[k] + 1], g0[2 * r0[k]], g0[2 * r0[k] + 1],
                   &ax, &ay);
            unwrap(H1, p1[2 * r1[k]], p1[2 * r1[k] + 1], g1[2 * r1[k]], g1[2 * r1[k] + 1],
                   &bx, &by);
            ax -= max;
            ay -= may;
            bx -= mbx;
            sxx += ax * ax;
            sxy += ax * ay;
            syy += ay * ay;
            rx += ax * bx;
            ry += ay * bx;
        }
    }
    ret = Py_BuildValue("ddddd", sxx, sxy, syy, rx, ry);
done:
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        PyBuffer_Release(all[i]);
    return ret;
}

/* unwrapped_displacements(pos0 float64[2N0], img0 int64[2N0], H0 float64[4], rows0
 *                         int64[n], pos1 float64[2N1], img1 int64[2N1], H1 float64[4],
 *                         rows1 int64[n], u out float64[2n]) -> whether any image flag of
 * the reference rows is non-zero: u = X1 - X0 with X = x + H image, as
 * strain._unwrapped_pair and Increment.compute compute it with image flags in both
 * snapshots, operation for operation (the same numbers). */
static PyObject *unwrapped_displacements(PyObject *self, PyObject *args)
{
    Py_buffer p0b, i0b, h0b, r0b, p1b, i1b, h1b, r1b, ub;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*w*", &p0b, &i0b, &h0b, &r0b, &p1b, &i1b,
                          &h1b, &r1b, &ub))
        return NULL;
    Py_buffer *all[] = {&p0b, &i0b, &h0b, &r0b, &p1b, &i1b, &h1b, &r1b, &ub};
    PyObject *ret = NULL;
    Py_ssize_t n0 = p0b.len / 16, n1 = p1b.len / 16, n = r0b.len / 8;
    if (check_buffer(&i0b, 2 * n0, 8, "img0") || check_buffer(&h0b, 4, 8, "H0") ||
        check_buffer(&i1b, 2 * n1, 8, "img1") || check_buffer(&h1b, 4, 8, "H1") ||
        check_buffer(&r1b, n, 8, "rows1") || check_buffer(&ub, 2 * n, 8, "u"))
        goto done;
    const double *p0 = p0b.buf, *p1 = p1b.buf, *H0 = h0b.buf, *H1 = h1b.buf;
    const int64_t *g0 = i0b.buf, *g1 = i1b.buf, *r0 = r0b.buf, *r1 = r1b.buf;
    double *u = ub.buf;
    for (Py_ssize_t k = 0; k < n; k++) {
        if (r0[k] < 0 || r0[k] >= n0 || r1[k] < 0 || r1[k] >= n1) {
            PyErr_SetString(PyExc_ValueError, "unwrapped_displacements: row out of range");
            goto done;
        }
    }
    int any = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k < n; k++) {
        const int64_t a = r0[k], b = r1[k];
        double X0, Y0, X1, Y1;
        unwrap(H0, p0[2 * a], p0[2 * a + 1], g0[2 * a], g0[2 * a + 1], &X0, &Y0);
        unwrap(H1, p1[2 * b], p1[2 * b + 1], g1[2 * b], g1[2 * b + 1], &X1, &Y1);
        any |= (g0[2 * a] | g0[2 * a + 1]) != 0;
        u[2 * k] = X1 - X0;
        u[2 * k + 1] = Y1 - Y0;
    }
    Py_END_ALLOW_THREADS
    ret = PyBool_FromLong(any);
done:
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        PyBuffer_Release(all[i]);
    return ret;
}

/* frame_geometry(pos float64[2N], radii float64[N] or empty, rows1 int64[M], rows2
 *                int64[M], branch float64[2M], force float64[2M], periodic, H float64[4],
 *                Hinv float64[4], shift out int64[2M], l out float64[2M] or empty, tolerance,
 *                absolute) -> (bad, first, worst, flags)
 *
 * What Snapshot.validated and frames.blowup_reason compute on a frame's contacts, in one
 * pass: the image shifts and contact vectors of contact_geometry (the same operations, the
 * same numbers; bad branch vectors counted, the first named), the largest overlap of
 * max_overlap (NaN if any is; -inf without contacts or radii), and flags: 1 = every
 * position finite, 2 = every radius finite (or no radii), 4 = every force finite, 8 =
 * every branch finite. */
static PyObject *frame_geometry(PyObject *self, PyObject *args)
{
    Py_buffer pb, qb, ab, bb, brb, fb, Hb, Ib, sb, lb;
    int periodic;
    double tol, abs_tol;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*py*y*w*w*dd", &pb, &qb, &ab, &bb, &brb, &fb,
                          &periodic, &Hb, &Ib, &sb, &lb, &tol, &abs_tol))
        return NULL;
    Py_buffer *all[] = {&pb, &qb, &ab, &bb, &brb, &fb, &Hb, &Ib, &sb, &lb};
    PyObject *ret = NULL;
    Py_ssize_t n = pb.len / 16, m = ab.len / 8;
    int has_radii = qb.len != 0;
    if ((has_radii && check_buffer(&qb, n, 8, "radii")) || check_buffer(&bb, m, 8, "rows2") ||
        check_buffer(&brb, 2 * m, 8, "branch") || check_buffer(&fb, 2 * m, 8, "force") ||
        check_buffer(&Hb, 4, 8, "H") || check_buffer(&Ib, 4, 8, "Hinv") ||
        check_buffer(&sb, 2 * m, 8, "shift") || (lb.len && check_buffer(&lb, 2 * m, 8, "l")))
        goto done;
    const int keep_l = lb.len != 0;
    const double *pos = pb.buf, *radii = qb.buf, *br = brb.buf, *f = fb.buf;
    const double *H = Hb.buf, *Hi = Ib.buf;
    const int64_t *i1 = ab.buf, *i2 = bb.buf;
    int64_t *sh = sb.buf;
    double *l = lb.buf;
    for (Py_ssize_t k = 0; k < m; k++) {
        if (i1[k] < 0 || i1[k] >= n || i2[k] < 0 || i2[k] >= n) {
            PyErr_SetString(PyExc_ValueError, "frame_geometry: row out of range");
            goto done;
        }
    }
    Py_ssize_t bad = 0, first = -1;
    double worst = -INFINITY;
    int nan = 0, flags = 0;
    Py_BEGIN_ALLOW_THREADS
    int finite_pos = 1, finite_radii = 1, finite_force = 1, finite_branch = 1;
    finite_atoms(pos, radii, n, has_radii, &finite_pos, &finite_radii);
    const double ia = Hi[0], ib = Hi[1], ic = Hi[2], id = Hi[3];
    const double ha = H[0], hb = H[1], hc = H[2], hd = H[3];
    for (Py_ssize_t k = 0; k < m; k++) {
        /* contact_geometry, with a branch */
        double sx = pos[2 * i2[k]] - pos[2 * i1[k]];
        double sy = pos[2 * i2[k] + 1] - pos[2 * i1[k] + 1];
        int64_t nx = 0, ny = 0;
        double lx = sx, ly = sy;
        if (periodic) {
            double rx = sx + br[2 * k], ry = sy + br[2 * k + 1];
            image_shift(ia, ib, ic, id, ha, hb, hc, hd, sx, sy, rx, ry, &nx, &ny, &lx, &ly);
        }
        sh[2 * k] = nx;
        sh[2 * k + 1] = ny;
        if (keep_l) {
            l[2 * k] = lx;
            l[2 * k + 1] = ly;
        }
        if (branch_misses(lx, ly, br[2 * k], br[2 * k + 1], tol, abs_tol)) {
            if (!bad)
                first = k;
            bad++;
        }
        finite_force &= (isfinite(f[2 * k]) && isfinite(f[2 * k + 1])) != 0;
        finite_branch &= (isfinite(br[2 * k]) && isfinite(br[2 * k + 1])) != 0;
        if (has_radii) /* max_overlap */
            fold_overlap(radii[i1[k]], radii[i2[k]], br[2 * k], br[2 * k + 1], &nan, &worst);
    }
    flags = finite_pos | (finite_radii << 1) | (finite_force << 2) | (finite_branch << 3);
    Py_END_ALLOW_THREADS
    ret = Py_BuildValue("nndi", bad, first, nan ? NAN : worst, flags);
done:
    for (size_t i = 0; i < sizeof all / sizeof all[0]; i++)
        PyBuffer_Release(all[i]);
    return ret;
}

/* nonzero_rows(a int32 or int64[2E], out int64[E]) -> k: the rows of an (E, 2) integer
 * array with a non-zero entry (the edges crossing the cell: non-zero image shift), in
 * order, in the first k entries of out; np.flatnonzero((a[:, 0] != 0) | (a[:, 1] != 0)) in
 * one pass. The width of a is told by its size against out's (a network's shifts are int32:
 * no int64 copy of them). */
static PyObject *nonzero_rows(PyObject *self, PyObject *args)
{
    Py_buffer ab, ob;
    if (!PyArg_ParseTuple(args, "y*w*", &ab, &ob))
        return NULL;
    PyObject *ret = NULL;
    const Py_ssize_t ne = ob.len / 8;
    if (ob.len != 8 * ne || (ab.len != 16 * ne && ab.len != 8 * ne)) {
        PyErr_SetString(PyExc_ValueError,
                        "nonzero_rows: a must be (E, 2) int32 or int64 and out int64[E]");
        goto done;
    }
    int64_t *out = ob.buf;
    Py_ssize_t k = 0;
    if (ab.len == 16 * ne) {
        const int64_t *a = ab.buf;
        for (Py_ssize_t e = 0; e < ne; e++) {
            out[k] = e;
            k += (a[2 * e] | a[2 * e + 1]) != 0;
        }
    } else {
        const int32_t *a = ab.buf;
        for (Py_ssize_t e = 0; e < ne; e++) {
            out[k] = e;
            k += (a[2 * e] | a[2 * e + 1]) != 0;
        }
    }
    ret = PyLong_FromSsize_t(k);
done:
    PyBuffer_Release(&ab);
    PyBuffer_Release(&ob);
    return ret;
}

#define FRAME_METHODS                                                                      \
    {"frame_contacts", frame_contacts, METH_VARARGS,                                       \
     "frame_contacts(pairs, forces, lo, n, id1, id2, force, branch, rows1, rows2[, order]) " \
     "-> (status, flags)"},                                                                \
    {"frame_forces", frame_forces, METH_VARARGS,                                           \
     "frame_forces(pairs, forces, order, force, branch) -> None"},                         \
    {"frame_contacts_geometry", frame_contacts_geometry, METH_VARARGS,                     \
     "frame_contacts_geometry(pairs, forces, lo, pos, radii, periodic, H, Hinv, tolerance, " \
     "absolute, id1, id2, force, branch, rows1, rows2, shift) -> (status, flags, bad, "     \
     "first, largest overlap)"},                                                           \
    {"frame_atoms", frame_atoms, METH_VARARGS,                                             \
     "frame_atoms(ids, id_bytes, x, stride, radius, types, type_bytes, image, image_bytes, " \
     "ids_out, x_out, radius_out, types_out, image_out) -> lo or None"},                    \
    {"max_overlap", max_overlap, METH_VARARGS,                                             \
     "max_overlap(radii, rows1, rows2, branch) -> largest overlap / smaller radius"},        \
    {"tilt_fit_sums", tilt_fit_sums, METH_VARARGS,                                         \
     "tilt_fit_sums(pos0, img0, H0, rows0, pos1, img1, H1, rows1) -> (sxx, sxy, syy, rx, "  \
     "ry)"},                                                                                \
    {"unwrapped_displacements", unwrapped_displacements, METH_VARARGS,                     \
     "unwrapped_displacements(pos0, img0, H0, rows0, pos1, img1, H1, rows1, u) -> any "     \
     "reference image flag"},                                                             \
    {"frame_geometry", frame_geometry, METH_VARARGS,                                       \
     "frame_geometry(pos, radii, rows1, rows2, branch, force, periodic, H, Hinv, shift, l, " \
     "tolerance, absolute) -> (bad, first, largest overlap, finite flags)"},              \
    {"nonzero_rows", nonzero_rows, METH_VARARGS, "nonzero_rows(a, out) -> count"},
