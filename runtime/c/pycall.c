/* itogen's Python entry point into generated C: a CasADi-generated function called on the
 * buffers of numpy arrays with no conversion, its outputs made by numpy's C API, and a batch
 * form that loops over N states in C.
 *
 * CasADi's generated functions share one calling convention:
 *     int f(const double** arg, double** res, long long* iw, double* w, int mem)
 * A Kernel holds f's address, its arg/res pointer arrays and work arrays, allocated once (one
 * Kernel per thread: the work arrays are its own). A sparse output is computed into a scratch
 * buffer and scattered into a dense one, so every output a caller sees is dense.
 *
 *   kernel(in_0, ..., in_{n-1})
 *       the common call: each input a float (a one-value port) or a buffer of the port's
 *       doubles, F-contiguous; returns the outputs as a list of new arrays (a column vector
 *       1-D, else F-ordered rows × cols). Anything else — inputs by name, other layouts,
 *       out= — goes to the Python method `_slow_call(*args, **kwargs)` of the object.
 *   kernel.call_into((in_0, ...), [out_0, ...])   -> status
 *       writes into the outputs given (each a writable F-contiguous buffer of the port's
 *       dense size, or None: not computed).
 *   kernel.batch_into(count, (in_0, ...), [out_0, ...])   -> (status, failed_at)
 *       each input count × size doubles (C-contiguous: state k's values together) or one
 *       state's (shared); each output count × dense size, or None. Runs without the GIL.
 *
 * Built by runtime.core.compile.compile_extension into the cache against this Python's and
 * numpy's headers; where it cannot be built runtime.core.fastcall calls through ctypes.
 */
#define PY_SSIZE_T_CLEAN
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <Python.h>
#include <numpy/arrayobject.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

typedef int (*casadi_function)(const double **arg, double **res, long long *iw, double *w,
                               int mem);

typedef struct {
    Py_ssize_t rows, cols, nnz;
    Py_ssize_t *scatter;   /* column-major positions of the nonzeros; NULL when dense */
    double *scratch;       /* the nonzeros of a sparse output */
} Output;

typedef struct {
    PyObject_HEAD
    PyObject *dict;        /* a Python subclass's attributes */
    casadi_function f;
    Py_ssize_t n_in, n_out;
    Py_ssize_t *in_size;
    Output *outs;
    const double **arg;
    double **res;
    long long *iw;
    double *w;
    double *scalars;       /* a float input is copied here */
    Py_buffer *views;      /* one per input and output, held during a call */
    Py_ssize_t *strides;
    double **targets;      /* where each output's dense values go */
} Kernel;

static void kernel_free(Kernel *self) {
    if (self->outs)
        for (Py_ssize_t j = 0; j < self->n_out; ++j) {
            free(self->outs[j].scatter);
            free(self->outs[j].scratch);
        }
    free(self->in_size); free(self->outs); free(self->arg); free(self->res);
    free(self->iw); free(self->w); free(self->scalars); free(self->views);
    free(self->strides); free(self->targets);
    self->outs = NULL; self->in_size = NULL; self->arg = NULL; self->res = NULL;
    self->iw = NULL; self->w = NULL; self->scalars = NULL; self->views = NULL;
    self->strides = NULL; self->targets = NULL;
}

static int kernel_traverse(Kernel *self, visitproc visit, void *arg) {
    Py_VISIT(self->dict);
    return 0;
}

static int kernel_clear(Kernel *self) {
    Py_CLEAR(self->dict);
    return 0;
}

static void kernel_dealloc(Kernel *self) {
    PyTypeObject *type = Py_TYPE(self);
    PyObject_GC_UnTrack(self);
    kernel_clear(self);
    kernel_free(self);
    type->tp_free((PyObject *)self);   /* a subclass's type is released by CPython */
}

static void *zeros(Py_ssize_t n, size_t size) { return calloc(n > 0 ? n : 1, size); }

/* Kernel.__init__(address, in_sizes, outputs, sz_arg, sz_res, sz_iw, sz_w), each output
 * (rows, cols, scatter) with scatter None (dense) or the nonzeros' column-major positions. */
static int kernel_init(Kernel *self, PyObject *args, PyObject *kwds) {
    unsigned long long address;
    PyObject *ins, *outs;
    Py_ssize_t sz_arg, sz_res, sz_iw, sz_w;
    if (!PyArg_ParseTuple(args, "KO!O!nnnn", &address, &PyTuple_Type, &ins, &PyTuple_Type,
                          &outs, &sz_arg, &sz_res, &sz_iw, &sz_w))
        return -1;
    kernel_free(self);
    self->f = (casadi_function)(uintptr_t)address;
    self->n_in = PyTuple_GET_SIZE(ins);
    self->n_out = PyTuple_GET_SIZE(outs);
    if (sz_arg < self->n_in || sz_res < self->n_out) {
        PyErr_SetString(PyExc_ValueError, "fewer pointer slots than ports");
        return -1;
    }
    Py_ssize_t n = self->n_in + self->n_out;
    self->in_size = zeros(self->n_in, sizeof(Py_ssize_t));
    self->outs = zeros(self->n_out, sizeof(Output));
    self->arg = zeros(sz_arg, sizeof(double *));
    self->res = zeros(sz_res, sizeof(double *));
    self->iw = zeros(sz_iw, sizeof(long long));
    self->w = zeros(sz_w, sizeof(double));
    self->scalars = zeros(self->n_in, sizeof(double));
    self->views = zeros(n, sizeof(Py_buffer));
    self->strides = zeros(n, sizeof(Py_ssize_t));
    self->targets = zeros(self->n_out, sizeof(double *));
    if (!self->in_size || !self->outs || !self->arg || !self->res || !self->iw || !self->w
        || !self->scalars || !self->views || !self->strides || !self->targets) {
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < self->n_in; ++i) {
        self->in_size[i] = PyLong_AsSsize_t(PyTuple_GET_ITEM(ins, i));
        if (self->in_size[i] < 0) {
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "negative input size");
            return -1;
        }
    }
    for (Py_ssize_t j = 0; j < self->n_out; ++j) {
        Output *o = &self->outs[j];
        PyObject *scatter;
        if (!PyArg_ParseTuple(PyTuple_GET_ITEM(outs, j), "nnO", &o->rows, &o->cols, &scatter))
            return -1;
        o->nnz = o->rows * o->cols;
        if (scatter != Py_None) {
            PyObject *seq = PySequence_Fast(scatter, "scatter must be a sequence");
            if (seq == NULL) return -1;
            o->nnz = PySequence_Fast_GET_SIZE(seq);
            o->scatter = zeros(o->nnz, sizeof(Py_ssize_t));
            o->scratch = zeros(o->nnz, sizeof(double));
            if (!o->scatter || !o->scratch) { Py_DECREF(seq); PyErr_NoMemory(); return -1; }
            for (Py_ssize_t k = 0; k < o->nnz; ++k) {
                o->scatter[k] = PyLong_AsSsize_t(PySequence_Fast_GET_ITEM(seq, k));
                if (o->scatter[k] < 0 || o->scatter[k] >= o->rows * o->cols) {
                    Py_DECREF(seq);
                    if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "bad scatter");
                    return -1;
                }
            }
            Py_DECREF(seq);
        }
    }
    return 0;
}

static int is_double(const Py_buffer *view) {
    const char *f = view->format;
    if (view->itemsize != sizeof(double) || f == NULL) return 0;
    if (f[0] == '<' || f[0] == '=' || f[0] == '@') ++f;
    return f[0] == 'd' && f[1] == '\0';
}

/* Whether a numpy array's data can be used as it is: native doubles, contiguous in the order
 * asked for (C for a batch, F for one call), writable for an output. Anything else goes
 * through the buffer protocol, which gives the same refusals as for any other object. */
static int numpy_takes(PyArrayObject *a, int batch, int is_out) {
    return PyArray_TYPE(a) == NPY_DOUBLE && PyArray_ISNOTSWAPPED(a)
           && (batch ? PyArray_IS_C_CONTIGUOUS(a) : PyArray_IS_F_CONTIGUOUS(a))
           && (!is_out || PyArray_ISWRITEABLE(a));
}

static void release(Kernel *self, Py_ssize_t taken) {
    for (Py_ssize_t k = 0; k < taken; ++k) PyBuffer_Release(&self->views[k]);
}

/* Point arg at the inputs and targets at the outputs' buffers (NULL: not computed): each
 * input `size` or `count * size` doubles (its stride 0 or size), each output count × its
 * dense size. Returns the number of buffer views taken (numpy arrays need none), or -1 with
 * an exception set. */
static Py_ssize_t take(Kernel *self, PyObject *const *ins, PyObject *const *outs,
                       Py_ssize_t count, int batch) {
    Py_ssize_t taken = 0;
    for (Py_ssize_t i = 0; i < self->n_in + self->n_out; ++i) {
        int is_out = i >= self->n_in;
        Py_ssize_t j = is_out ? i - self->n_in : i;
        Py_ssize_t size = is_out ? self->outs[j].rows * self->outs[j].cols : self->in_size[j];
        PyObject *obj = is_out ? outs[j] : ins[j];
        if (is_out && obj == Py_None) {
            self->targets[j] = NULL;
            self->strides[i] = 0;
            continue;
        }
        if (!is_out && PyFloat_CheckExact(obj) && size == 1) {
            self->scalars[j] = PyFloat_AS_DOUBLE(obj);
            self->arg[j] = &self->scalars[j];
            self->strides[i] = 0;
            continue;
        }
        void *buf;
        Py_ssize_t n;
        int doubles;
        if (PyArray_CheckExact(obj) && numpy_takes((PyArrayObject *)obj, batch, is_out)) {
            /* a numpy array of the layout wanted: its data, no buffer view (~0.1 µs each) */
            buf = PyArray_DATA((PyArrayObject *)obj);
            n = PyArray_SIZE((PyArrayObject *)obj);
            doubles = 1;
        } else {
            int flags = (batch ? PyBUF_C_CONTIGUOUS : PyBUF_F_CONTIGUOUS) | PyBUF_FORMAT
                        | (is_out ? PyBUF_WRITABLE : 0);
            Py_buffer *view = &self->views[taken];
            if (PyObject_GetBuffer(obj, view, flags) != 0) goto fail;
            ++taken;
            buf = view->buf;
            n = view->len / (Py_ssize_t)sizeof(double);
            doubles = is_double(view);
        }
        if (!doubles || !(n == count * size || (!is_out && n == size))) {
            PyErr_Format(PyExc_ValueError, "%s %zd: %zd doubles, expected %zd%s",
                         is_out ? "output" : "input", j, doubles ? n : -1,
                         count * size, (!is_out && count > 1) ? " (or one state's)" : "");
            goto fail;
        }
        self->strides[i] = (!is_out && n == size && count > 1) ? 0 : size;
        if (is_out) self->targets[j] = (double *)buf;
        else self->arg[j] = (const double *)buf;
    }
    return taken;
fail:
    release(self, taken);
    return -1;
}

/* One evaluation: outputs into targets + k·stride (sparse ones through their scratch). */
static int evaluate(Kernel *self, const double **base_in, Py_ssize_t k) {
    for (Py_ssize_t i = 0; i < self->n_in; ++i)
        self->arg[i] = base_in[i] + k * self->strides[i];
    for (Py_ssize_t j = 0; j < self->n_out; ++j) {
        double *t = self->targets[j];
        self->res[j] = t == NULL ? NULL : self->outs[j].scatter ? self->outs[j].scratch
                                        : t + k * self->strides[self->n_in + j];
    }
    int status = self->f(self->arg, self->res, self->iw, self->w, 0);
    for (Py_ssize_t j = 0; j < self->n_out; ++j) {
        Output *o = &self->outs[j];
        if (self->targets[j] == NULL || o->scatter == NULL) continue;
        double *t = self->targets[j] + k * self->strides[self->n_in + j];
        memset(t, 0, o->rows * o->cols * sizeof(double));
        for (Py_ssize_t m = 0; m < o->nnz; ++m) t[o->scatter[m]] = o->scratch[m];
    }
    return status;
}

static PyObject *slow(PyObject *self, PyObject *args, PyObject *kwargs) {
    PyObject *method = PyObject_GetAttrString(self, "_slow_call");
    if (method == NULL) return NULL;
    PyObject *result = PyObject_Call(method, args, kwargs);
    Py_DECREF(method);
    return result;
}

static PyObject *kernel_tp_call(Kernel *self, PyObject *args, PyObject *kwargs) {
    Py_ssize_t nargs = PyTuple_GET_SIZE(args);
    if ((kwargs != NULL && PyDict_GET_SIZE(kwargs) > 0) || nargs != self->n_in
        || self->f == NULL)
        return slow((PyObject *)self, args, kwargs);
    PyObject *list = PyList_New(self->n_out);
    if (list == NULL) return NULL;
    for (Py_ssize_t j = 0; j < self->n_out; ++j) {
        Output *o = &self->outs[j];
        npy_intp dims[2] = {o->rows, o->cols};
        PyObject *a = PyArray_EMPTY(o->cols == 1 ? 1 : 2, dims, NPY_DOUBLE, 1);
        if (a == NULL) { Py_DECREF(list); return NULL; }
        PyList_SET_ITEM(list, j, a);
    }
    Py_ssize_t taken = take(self, &PyTuple_GET_ITEM(args, 0),
                            &PyList_GET_ITEM(list, 0), 1, 0);
    if (taken < 0) {             /* another layout or type: converted by the Python side */
        PyErr_Clear();
        Py_DECREF(list);
        return slow((PyObject *)self, args, kwargs);
    }
    const double **base = self->arg;
    const double *in[64];
    if (self->n_in <= 64) {      /* evaluate() rewrites arg from these */
        memcpy(in, self->arg, self->n_in * sizeof(double *));
        base = in;
    } else {
        base = malloc(self->n_in * sizeof(double *));
        if (base == NULL) { release(self, taken); Py_DECREF(list); return PyErr_NoMemory(); }
        memcpy((void *)base, self->arg, self->n_in * sizeof(double *));
    }
    int status = evaluate(self, base, 0);
    if (base != self->arg && base != in) free((void *)base);
    release(self, taken);
    if (status != 0) {
        Py_DECREF(list);
        PyErr_Format(PyExc_RuntimeError, "the generated function returned %d", status);
        return NULL;
    }
    return list;
}

static int unpack(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t first, Kernel *self) {
    if (nargs != first + 2 || !PyTuple_Check(args[first]) || !PyList_Check(args[first + 1])) {
        PyErr_SetString(PyExc_TypeError, "expected (inputs: tuple, outputs: list)");
        return -1;
    }
    if (PyTuple_GET_SIZE(args[first]) != self->n_in
        || PyList_GET_SIZE(args[first + 1]) != self->n_out) {
        PyErr_Format(PyExc_TypeError, "expected %zd inputs and %zd outputs, got %zd and %zd",
                     self->n_in, self->n_out, PyTuple_GET_SIZE(args[first]),
                     PyList_GET_SIZE(args[first + 1]));
        return -1;
    }
    return 0;
}

static PyObject *run(Kernel *self, PyObject *ins, PyObject *outs, Py_ssize_t count, int batch) {
    Py_ssize_t taken = take(self, &PyTuple_GET_ITEM(ins, 0), &PyList_GET_ITEM(outs, 0), count,
                            batch);
    if (taken < 0) return NULL;
    const double **base = malloc((self->n_in > 0 ? self->n_in : 1) * sizeof(double *));
    if (base == NULL) { release(self, taken); return PyErr_NoMemory(); }
    memcpy((void *)base, self->arg, self->n_in * sizeof(double *));
    int status = 0;
    Py_ssize_t failed_at = -1;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k < count; ++k) {
        status = evaluate(self, base, k);
        if (status != 0) { failed_at = k; break; }
    }
    Py_END_ALLOW_THREADS
    free((void *)base);
    release(self, taken);
    return batch ? Py_BuildValue("(in)", status, failed_at) : PyLong_FromLong(status);
}

static PyObject *kernel_call(Kernel *self, PyObject *const *args, Py_ssize_t nargs) {
    if (unpack(args, nargs, 0, self) < 0) return NULL;
    return run(self, args[0], args[1], 1, 0);
}

static PyObject *kernel_batch(Kernel *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs < 1) {
        PyErr_SetString(PyExc_TypeError, "expected (count, inputs: tuple, outputs: list)");
        return NULL;
    }
    Py_ssize_t count = PyLong_AsSsize_t(args[0]);
    if (count < 0) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "negative count");
        return NULL;
    }
    if (unpack(args, nargs, 1, self) < 0) return NULL;
    return run(self, args[1], args[2], count, 1);
}

static PyMethodDef kernel_methods[] = {
    {"call_into", (PyCFunction)(void (*)(void))kernel_call, METH_FASTCALL,
     "call_into(inputs: tuple, outputs: list) -> status: one call into the outputs given"},
    {"batch_into", (PyCFunction)(void (*)(void))kernel_batch, METH_FASTCALL,
     "batch_into(count, inputs: tuple, outputs: list) -> (status, failed_at): count calls in C"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "_itogen_call.Kernel",
    .tp_basicsize = sizeof(Kernel),
    .tp_dictoffset = offsetof(Kernel, dict),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE | Py_TPFLAGS_HAVE_GC,
    .tp_doc = "A generated C function called on buffers (see runtime/c/pycall.c).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)kernel_init,
    .tp_dealloc = (destructor)kernel_dealloc,
    .tp_traverse = (traverseproc)kernel_traverse,
    .tp_clear = (inquiry)kernel_clear,
    .tp_call = (ternaryfunc)kernel_tp_call,
    .tp_methods = kernel_methods,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_itogen_call",
    "Generated C functions called on numpy buffers (itogen).", -1, NULL,
};

PyMODINIT_FUNC PyInit__itogen_call(void) {
    import_array();
    if (PyType_Ready(&KernelType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    Py_INCREF(&KernelType);
    if (PyModule_AddObject(m, "Kernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(&KernelType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
