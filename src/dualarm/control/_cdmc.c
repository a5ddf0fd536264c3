/*
 * dualarm.control._cdmc: the DMC sample of dualarm.control._kernels.dmc_ws_step, in C.
 *
 * DMC.step calls this when the extension is built (it is optional: without a
 * compiler the numba kernel does the same work).  The arithmetic is the numba
 * kernel's, operation for operation and in the same order, so both leave the
 * same workspace to the last bit (tested); it exists because a C function
 * called from Python costs about 0.1 us against numba's 0.75 us of argument
 * handling, which was a quarter of DMC.step.
 *
 * step(ws, w, y) -> u (new float64 array of nu), None when an argument is
 * not what the fast path takes (the caller converts and retries), or False
 * when y or w holds a value that is not finite (the caller raises
 * MeasurementError); nothing is changed in either case.  ws: the flat workspace (float64, C-contiguous, layout of
 * _kernels.workspace_layout); w: reference y_r(k+1..k+P), float64 (P, ny)
 * C-contiguous; y: y(k), float64 (ny,).  Units those of the model (m here).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_2_0_API_VERSION
#include <numpy/arrayobject.h>

#define HEADER 8

/* a float64 array in native byte order, C-contiguous and aligned (and writeable when written to) */
static int is_f64_c(PyObject *o, int ndim, int writeable)
{
    if (!PyArray_Check(o))
        return 0;
    PyArrayObject *a = (PyArrayObject *)o;
    return PyArray_NDIM(a) == ndim && PyArray_TYPE(a) == NPY_DOUBLE && PyArray_ISNOTSWAPPED(a) &&
           PyArray_IS_C_CONTIGUOUS(a) && PyArray_ISALIGNED(a) && (!writeable || PyArray_ISWRITEABLE(a));
}

static PyObject *step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "step(ws, w, y) takes 3 arguments");
        return NULL;
    }
    PyObject *o_ws = args[0], *o_w = args[1], *o_y = args[2];
    if (!is_f64_c(o_ws, 1, 1) || !is_f64_c(o_w, 2, 0) || !is_f64_c(o_y, 1, 0))
        Py_RETURN_NONE;
    PyArrayObject *a_y = (PyArrayObject *)o_y;
    double *ws = (double *)PyArray_DATA((PyArrayObject *)o_ws);
    const double *w_in = (const double *)PyArray_DATA((PyArrayObject *)o_w);
    const double *y = (const double *)PyArray_DATA(a_y);
    npy_intp wsn = PyArray_DIM((PyArrayObject *)o_ws, 0);
    if (wsn < HEADER)
        Py_RETURN_NONE;
    /* a header that is not the layout's (sizes >= 1, P <= N, start in [0, N)): not ours */
    for (int i = 0; i < 4; i++)
        if (!(ws[i] >= 1.0 && ws[i] <= 1e7))
            Py_RETURN_NONE;
    if (!(ws[5] >= 0.0 && ws[5] < ws[0]) || ws[3] > ws[0])
        Py_RETURN_NONE;
    {
        /* the layout's length, in doubles (no integer overflow), against the array's */
        const double dN = ws[0], dny = ws[1], dnu = ws[2], dP = ws[3];
        const double need = HEADER + dny * dN + 2.0 * dny * dN + 2.0 * dny * dnu * dN + dny * dnu + dnu * dP * dny +
                            dnu * dny + dP * dny + dny + 2.0 * dnu + 2.0 * dP * dny;
        if (need > (double)wsn)
            Py_RETURN_NONE;
    }
    const npy_intp N = (npy_intp)ws[0], ny = (npy_intp)ws[1], nu = (npy_intp)ws[2], P = (npy_intp)ws[3];
    const int soften = ws[4] != 0.0;
    const npy_intp start = (npy_intp)ws[5];
    const int h_ones = ws[6] != 0.0;
    const npy_intp PN = P * ny, N2 = 2 * N;
    if (PyArray_DIM(a_y, 0) != ny || PyArray_DIM((PyArrayObject *)o_w, 0) != P || PyArray_DIM((PyArrayObject *)o_w, 1) != ny)
        Py_RETURN_NONE;
    const npy_intp o_p = HEADER, o_h = o_p + ny * N, o_a = o_h + ny * N2, o_am = o_a + ny * nu * N2,
                   o_k = o_am + ny * nu, o_km = o_k + nu * PN, o_al = o_km + nu * ny, o_e = o_al + PN,
                   o_u = o_e + ny, o_d = o_u + nu, o_f = o_d + nu, o_r = o_f + PN;
    if (wsn < o_r + PN || start < 0 || start >= N)
        Py_RETURN_NONE;
    /* a NaN or inf in y or w: refused before anything is changed.  x * 0 is +-0 for a finite x and
       NaN otherwise, so the sums are 0 exactly when all are finite.  Four partial sums (vectorised):
       DMC.step on bench/run.py's problem measured -2 to +0.4 % (noise), where a compare per value cost 13 % */
    {
        double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
        const npy_intp n4 = PN - PN % 4;
        for (npy_intp r = 0; r < n4; r += 4) {
            s0 += w_in[r] * 0.0;
            s1 += w_in[r + 1] * 0.0;
            s2 += w_in[r + 2] * 0.0;
            s3 += w_in[r + 3] * 0.0;
        }
        for (npy_intp r = n4; r < PN; r++)
            s0 += w_in[r] * 0.0;
        for (npy_intp o = 0; o < ny; o++)
            s1 += y[o] * 0.0;
        if ((s0 + s1) + (s2 + s3) != 0.0)
            Py_RETURN_FALSE;
    }
    double *pred = ws + o_p;
    const double *hs = ws + o_h, *A = ws + o_a, *amask = ws + o_am, *K = ws + o_k, *kmask = ws + o_km, *al = ws + o_al;
    double *e = ws + o_e, *u = ws + o_u, *du = ws + o_d, *fr = ws + o_f, *er = ws + o_r;

    /* shift: the ring starts one later; the held last value overwrites the old first */
    const npy_intp nw = start + 1 < N ? start + 1 : 0;
    const npy_intp last_old = start > 0 ? start - 1 : N - 1;
    for (npy_intp o = 0; o < ny; o++) {
        npy_intp b = o * N;
        e[o] = y[o] - pred[b + start];
        pred[b + start] = pred[b + last_old];
    }
    ws[5] = (double)nw;
    /* corrected free response over the prediction horizon, and the (softened) error */
    for (npy_intp o = 0; o < ny; o++) {
        const double eo = e[o];
        const npy_intp b = o * N;
        double e0 = 0.0;
        if (soften)
            e0 = (P > 1 ? 2.0 * w_in[o] - w_in[ny + o] : w_in[o]) - y[o];
        for (npy_intp i = 0; i < P; i++) {
            npy_intp p = nw + i;
            if (p >= N)
                p -= N;
            const double f = pred[b + p] + (h_ones ? eo : hs[o * N2 + i] * eo);
            const npy_intp r = o * P + i;
            fr[r] = f;
            er[r] = w_in[i * ny + o] - al[r] * e0 - f;
        }
    }
    /* the first move: du = K1 err over the blocks that are not zero */
    for (npy_intp j = 0; j < nu; j++) {
        double s = 0.0;
        for (npy_intp o = 0; o < ny; o++) {
            if (kmask[j * ny + o] == 0.0)
                continue;
            const double *kv = K + j * PN + o * P, *ev = er + o * P;
            double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
            const npy_intp n4 = P - P % 4;
            for (npy_intp t = 0; t < n4; t += 4) {
                s0 += kv[t] * ev[t];
                s1 += kv[t + 1] * ev[t + 1];
                s2 += kv[t + 2] * ev[t + 2];
                s3 += kv[t + 3] * ev[t + 3];
            }
            for (npy_intp t = n4; t < P; t++)
                s0 += kv[t] * ev[t];
            s += (s0 + s1) + (s2 + s3);
        }
        du[j] = s;
        u[j] += s;
    }
    /* correction and the applied move over the whole ring in one contiguous run */
    const npy_intp off = N - nw;
    for (npy_intp o = 0; o < ny; o++) {
        const double eo = e[o];
        double *restrict dst = pred + o * N;
        const double *restrict hv = hs + o * N2 + off;
        npy_intp n_nz = 0, j_nz = 0;
        for (npy_intp j = 0; j < nu; j++)
            if (amask[o * nu + j] != 0.0) {
                n_nz++;
                j_nz = j;
            }
        if (n_nz == 1) {
            const double d = du[j_nz];
            const double *restrict av = A + (o * nu + j_nz) * N2 + off;
            if (h_ones)
                for (npy_intp t = 0; t < N; t++)
                    dst[t] += eo + av[t] * d;
            else
                for (npy_intp t = 0; t < N; t++)
                    dst[t] += hv[t] * eo + av[t] * d;
            continue;
        }
        if (nu == 3 && n_nz == 3) {
            const double d0 = du[0], d1 = du[1], d2 = du[2];
            const double *restrict a0 = A + o * 3 * N2 + off, *restrict a1 = a0 + N2, *restrict a2 = a0 + 2 * N2;
            for (npy_intp t = 0; t < N; t++)
                dst[t] += hv[t] * eo + a0[t] * d0 + a1[t] * d1 + a2[t] * d2;
            continue;
        }
        for (npy_intp t = 0; t < N; t++)
            dst[t] += hv[t] * eo;
        for (npy_intp j = 0; j < nu; j++) {
            if (amask[o * nu + j] == 0.0)
                continue;
            const double d = du[j];
            const double *restrict av = A + (o * nu + j) * N2 + off;
            for (npy_intp t = 0; t < N; t++)
                dst[t] += av[t] * d;
        }
    }
    npy_intp dims[1] = {nu};
    PyObject *out = PyArray_SimpleNew(1, dims, NPY_DOUBLE);
    if (out == NULL)
        return NULL;
    double *uo = (double *)PyArray_DATA((PyArrayObject *)out);
    for (npy_intp j = 0; j < nu; j++)
        uo[j] = u[j];
    return out;
}

static PyMethodDef methods[] = {
    {"step", (PyCFunction)(void (*)(void))step, METH_FASTCALL,
     "step(ws, w, y) -> u, None or False: one DMC sample on the workspace (see dualarm.control._kernels.dmc_ws_step)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_cdmc", "The DMC sample in C (see dualarm.control._kernels).", -1, methods};

PyMODINIT_FUNC PyInit__cdmc(void)
{
    import_array();
    return PyModule_Create(&module);
}
