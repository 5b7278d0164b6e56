/* _dyngen_fastcall: call CasADi-generated C functions from Python without per-call overhead.
 *
 * One generic extension for every model. A Function object wraps one generated function
 *
 *     int f(const double **arg, double **res, long long *iw, double *w, int mem)
 *
 * through its address in an already loaded model library (taken from ctypes by
 * dyngen.native; the Function keeps a reference to the library object so it stays loaded).
 * Calls use the vectorcall protocol. Inputs may be lists or tuples of numbers, float64
 * C-contiguous arrays (used in place, no copy) or anything numpy converts safely to float64.
 * Every input is checked for its length and for finite values before the call; results are
 * fresh C-contiguous float64 arrays (column vectors as 1-D arrays, matrices with their shape).
 *
 * A batched Function (batched=True) takes inputs of shape (K, n_i), or (n_i,) for an input
 * shared by all K states, evaluates the K states in one C loop (without the GIL) and returns
 * arrays of shape (K, ...). Function objects hold no mutable state: calls are reentrant and
 * thread-safe. They cannot be pickled by value (dyngen.native gives them a __reduce__ that
 * rebuilds them from the library path).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#define MAX_IO 16        /* inputs and outputs per function (dyngen.native checks) */
#define STACK_DOUBLES 1024
#define STACK_INTS 64
#define STACK_PTRS 64
#define GIL_FREE_STATES 64 /* batched calls of at least this many states release the GIL */

typedef long long casadi_int;
typedef int (*casadi_fn)(const double **arg, double **res, casadi_int *iw, double *w, int mem);

typedef struct {
  PyObject_HEAD
  vectorcallfunc vectorcall;
  casadi_fn fn;
  PyObject *name;      /* str: the generated function's name */
  PyObject *in_names;  /* tuple of str */
  PyObject *keepalive; /* the loaded library (ctypes.CDLL) */
  PyObject *reduce;    /* (callable, args) for __reduce__, or None */
  int batched;
  int n_in, n_out;
  Py_ssize_t in_size[MAX_IO];
  Py_ssize_t out_rows[MAX_IO], out_cols[MAX_IO];
  Py_ssize_t sz_arg, sz_res, sz_iw, sz_w;
  Py_ssize_t in_total;   /* sum of in_size */
  Py_ssize_t out_matrix; /* largest rows*cols of an output stored transposed (rows, cols > 1) */
} FunctionObject;

/* Work memory of one call: on the stack when small, else on the heap. */
typedef struct {
  const double *arg_stack[STACK_PTRS];
  double *res_stack[STACK_PTRS];
  casadi_int iw_stack[STACK_INTS];
  double d_stack[STACK_DOUBLES];
  const double **arg;
  double **res;
  casadi_int *iw;
  double *inbuf;   /* in_total doubles: list/tuple inputs (pointwise calls) */
  double *w;       /* sz_w doubles */
  double *scratch; /* out_matrix doubles per output */
  void *heap[4];
} Work;

static int work_init(Work *wk, const FunctionObject *f) {
  memset(wk->heap, 0, sizeof(wk->heap));
  Py_ssize_t n_ptr = f->sz_arg > f->sz_res ? f->sz_arg : f->sz_res;
  Py_ssize_t n_d = f->in_total + f->sz_w + f->out_matrix * f->n_out;
  if (n_ptr > STACK_PTRS) {
    wk->heap[0] = PyMem_Calloc((size_t)f->sz_arg + 1, sizeof(double *));
    wk->heap[1] = PyMem_Calloc((size_t)f->sz_res + 1, sizeof(double *));
    wk->arg = (const double **)wk->heap[0];
    wk->res = (double **)wk->heap[1];
    if (!wk->arg || !wk->res) goto nomem;
  } else {
    memset(wk->arg_stack, 0, (size_t)f->sz_arg * sizeof(double *));
    memset(wk->res_stack, 0, (size_t)f->sz_res * sizeof(double *));
    wk->arg = wk->arg_stack;
    wk->res = wk->res_stack;
  }
  if (f->sz_iw > STACK_INTS) {
    wk->iw = (casadi_int *)(wk->heap[2] = PyMem_Malloc((size_t)f->sz_iw * sizeof(casadi_int)));
    if (!wk->iw) goto nomem;
  } else {
    wk->iw = wk->iw_stack;
  }
  double *d = wk->d_stack;
  if (n_d > STACK_DOUBLES) {
    d = (double *)(wk->heap[3] = PyMem_Malloc((size_t)n_d * sizeof(double)));
    if (!d) goto nomem;
  }
  wk->inbuf = d;
  wk->w = d + f->in_total;
  wk->scratch = d + f->in_total + f->sz_w;
  return 0;
nomem:
  PyErr_NoMemory();
  return -1;
}

static void work_free(Work *wk) {
  for (int i = 0; i < 4; ++i) PyMem_Free(wk->heap[i]);
}

static PyObject *in_name(const FunctionObject *f, int i) { return PyTuple_GET_ITEM(f->in_names, i); }

/* Re-raise the current exception as `type` with "<function>: input <name>: <message>". */
static void prefix_error(const FunctionObject *f, int i, PyObject *type) {
  PyObject *et, *ev, *tb;
  PyErr_Fetch(&et, &ev, &tb);
  PyErr_NormalizeException(&et, &ev, &tb);
  PyObject *msg = ev ? PyObject_Str(ev) : NULL;
  if (msg) {
    PyErr_Format(type, "%U: input %U: %U", f->name, in_name(f, i), msg);
    Py_DECREF(msg);
  } else {
    PyErr_Format(type, "%U: input %U is not a float64 array", f->name, in_name(f, i));
  }
  Py_XDECREF(et);
  Py_XDECREF(ev);
  Py_XDECREF(tb);
}

static int check_finite(const FunctionObject *f, int i, const double *x, Py_ssize_t n, Py_ssize_t row) {
  for (Py_ssize_t j = 0; j < n; ++j) {
    if (!isfinite(x[j])) {
      const Py_ssize_t len = f->in_size[i];
      const char *value = isnan(x[j]) ? "nan" : (x[j] > 0 ? "inf" : "-inf");
      if (row < 0)
        PyErr_Format(PyExc_ValueError, "%U: input %U[%zd] is %s (inputs must be finite)", f->name, in_name(f, i), j,
                     value);
      else
        PyErr_Format(PyExc_ValueError, "%U: input %U[%zd, %zd] is %s (inputs must be finite)", f->name,
                     in_name(f, i), row + j / len, j % len, value);
      return -1;
    }
  }
  return 0;
}

/* A float64 C-contiguous array of `obj` (new reference), or NULL with a prefixed error. */
static PyArrayObject *as_array(const FunctionObject *f, int i, PyObject *obj) {
  if (PyArray_Check(obj)) {
    PyArrayObject *a = (PyArrayObject *)obj;
    if (PyArray_TYPE(a) == NPY_DOUBLE && PyArray_ISCARRAY_RO(a) && PyArray_ISNOTSWAPPED(a)) {
      Py_INCREF(obj);
      return a;
    }
  }
  PyArrayObject *a = (PyArrayObject *)PyArray_FROMANY(obj, NPY_DOUBLE, 0, 0, NPY_ARRAY_CARRAY_RO);
  if (!a) {
    PyObject *type = PyErr_ExceptionMatches(PyExc_TypeError) ? PyExc_TypeError : PyExc_ValueError;
    prefix_error(f, i, type);
  }
  return a;
}

static PyObject *shape_string(PyArrayObject *a) {
  PyObject *shape = PyObject_GetAttrString((PyObject *)a, "shape");
  if (!shape) return NULL;
  PyObject *s = PyObject_Repr(shape);
  Py_DECREF(shape);
  return s;
}

/* Allocate the outputs of one (batched: K) evaluation. */
static int new_outputs(const FunctionObject *f, Py_ssize_t K, PyObject **out) {
  for (int j = 0; j < f->n_out; ++j) {
    npy_intp dims[3];
    int nd = 0;
    if (f->batched) dims[nd++] = (npy_intp)K;
    dims[nd++] = (npy_intp)f->out_rows[j];
    if (f->out_cols[j] > 1) dims[nd++] = (npy_intp)f->out_cols[j];
    out[j] = PyArray_SimpleNew(nd, dims, NPY_DOUBLE);
    if (!out[j]) return -1;
  }
  return 0;
}

static PyObject *pack(const FunctionObject *f, PyObject **out) {
  if (f->n_out == 1) return out[0];
  PyObject *t = PyTuple_New(f->n_out);
  if (!t) {
    for (int j = 0; j < f->n_out; ++j) Py_DECREF(out[j]);
    return NULL;
  }
  for (int j = 0; j < f->n_out; ++j) PyTuple_SET_ITEM(t, j, out[j]);
  return t;
}

/* Column-major (rows x cols) -> row-major. */
static void transpose_into(double *dst, const double *src, Py_ssize_t rows, Py_ssize_t cols) {
  for (Py_ssize_t r = 0; r < rows; ++r)
    for (Py_ssize_t c = 0; c < cols; ++c) dst[r * cols + c] = src[c * rows + r];
}

static int is_transposed(const FunctionObject *f, int j) { return f->out_rows[j] > 1 && f->out_cols[j] > 1; }

static PyObject *call_point(FunctionObject *f, PyObject *const *args) {
  Work wk;
  PyObject *held[MAX_IO] = {NULL};
  PyObject *out[MAX_IO] = {NULL};
  PyObject *result = NULL;
  if (work_init(&wk, f) < 0) return NULL;
  double *buf = wk.inbuf;
  for (int i = 0; i < f->n_in; ++i) {
    PyObject *obj = args[i];
    const Py_ssize_t n = f->in_size[i];
    const double *data;
    if (PyList_CheckExact(obj) || PyTuple_CheckExact(obj)) {
      Py_ssize_t len = PySequence_Fast_GET_SIZE(obj);
      if (len != n) {
        PyErr_Format(PyExc_ValueError, "%U: input %U must have %zd values, got %zd", f->name, in_name(f, i), n, len);
        goto done;
      }
      PyObject **items = PySequence_Fast_ITEMS(obj);
      for (Py_ssize_t j = 0; j < n; ++j) {
        PyObject *item = items[j];
        double v = PyFloat_CheckExact(item) ? PyFloat_AS_DOUBLE(item) : PyFloat_AsDouble(item);
        if (v == -1.0 && PyErr_Occurred()) {
          PyErr_Clear();
          PyErr_Format(PyExc_TypeError, "%U: input %U[%zd] is not a number (%.80s)", f->name, in_name(f, i), j,
                       Py_TYPE(item)->tp_name);
          goto done;
        }
        buf[j] = v;
      }
      data = buf;
      buf += n;
    } else {
      PyArrayObject *a = as_array(f, i, obj);
      if (!a) goto done;
      held[i] = (PyObject *)a;
      /* any shape with n elements and at most one axis longer than 1: (n,), (n, 1), (1, n) */
      int axes = 0;
      for (int d = 0; d < PyArray_NDIM(a); ++d) axes += PyArray_DIM(a, d) > 1;
      if (PyArray_SIZE(a) != n || axes > 1) {
        PyObject *s = shape_string(a);
        if (s) {
          PyErr_Format(PyExc_ValueError, "%U: input %U must have %zd values (shape (%zd,)), got shape %U", f->name,
                       in_name(f, i), n, n, s);
          Py_DECREF(s);
        }
        goto done;
      }
      data = (const double *)PyArray_DATA(a);
    }
    if (check_finite(f, i, data, n, -1) < 0) goto done;
    wk.arg[i] = data;
  }
  if (new_outputs(f, 1, out) < 0) goto done;
  for (int j = 0; j < f->n_out; ++j)
    wk.res[j] = is_transposed(f, j) ? wk.scratch + j * f->out_matrix : (double *)PyArray_DATA((PyArrayObject *)out[j]);
  if (f->fn(wk.arg, wk.res, wk.iw, wk.w, 0) != 0) {
    PyErr_Format(PyExc_RuntimeError, "%U failed (the generated function returned an error)", f->name);
    goto done;
  }
  for (int j = 0; j < f->n_out; ++j)
    if (is_transposed(f, j))
      transpose_into((double *)PyArray_DATA((PyArrayObject *)out[j]), wk.res[j], f->out_rows[j], f->out_cols[j]);
  result = pack(f, out);
  memset(out, 0, sizeof(out));
done:
  for (int i = 0; i < MAX_IO; ++i) {
    Py_XDECREF(held[i]);
    Py_XDECREF(out[i]);
  }
  work_free(&wk);
  return result;
}

static PyObject *call_batch(FunctionObject *f, PyObject *const *args) {
  Work wk;
  PyObject *held[MAX_IO] = {NULL};
  PyObject *out[MAX_IO] = {NULL};
  PyObject *result = NULL;
  const double *base[MAX_IO];
  Py_ssize_t stride[MAX_IO];
  Py_ssize_t K = -1;
  int K_from = -1;
  if (work_init(&wk, f) < 0) return NULL;
  for (int i = 0; i < f->n_in; ++i) {
    PyArrayObject *a = as_array(f, i, args[i]);
    if (!a) goto done;
    held[i] = (PyObject *)a;
    const Py_ssize_t n = f->in_size[i];
    int nd = PyArray_NDIM(a);
    if (nd == 1 && PyArray_DIM(a, 0) == n) {
      stride[i] = 0; /* shared by every state */
    } else if (nd == 2 && PyArray_DIM(a, 1) == n) {
      Py_ssize_t k = (Py_ssize_t)PyArray_DIM(a, 0);
      if (K >= 0 && k != K) {
        PyErr_Format(PyExc_ValueError, "%U: input %U has %zd states (rows) but input %U has %zd", f->name,
                     in_name(f, i), k, in_name(f, K_from), K);
        goto done;
      }
      K = k;
      K_from = i;
      stride[i] = n;
    } else {
      PyObject *s = shape_string(a);
      if (s) {
        PyErr_Format(PyExc_ValueError, "%U: input %U must have shape (K, %zd) or (%zd,), got shape %U", f->name,
                     in_name(f, i), n, n, s);
        Py_DECREF(s);
      }
      goto done;
    }
    base[i] = (const double *)PyArray_DATA(a);
  }
  if (K < 0) {
    PyErr_Format(PyExc_ValueError, "%U: a batched call needs at least one input of shape (K, n) (got only shared inputs)",
                 f->name);
    goto done;
  }
  for (int i = 0; i < f->n_in; ++i)
    if (check_finite(f, i, base[i], stride[i] ? K * f->in_size[i] : f->in_size[i], stride[i] ? 0 : -1) < 0) goto done;
  if (new_outputs(f, K, out) < 0) goto done;
  {
    double *obase[MAX_IO];
    Py_ssize_t osize[MAX_IO];
    for (int j = 0; j < f->n_out; ++j) {
      obase[j] = (double *)PyArray_DATA((PyArrayObject *)out[j]);
      osize[j] = f->out_rows[j] * f->out_cols[j];
    }
    Py_ssize_t failed = -1;
    PyThreadState *ts = K >= GIL_FREE_STATES ? PyEval_SaveThread() : NULL;
    for (Py_ssize_t k = 0; k < K; ++k) {
      for (int i = 0; i < f->n_in; ++i) wk.arg[i] = base[i] + k * stride[i];
      for (int j = 0; j < f->n_out; ++j) wk.res[j] = is_transposed(f, j) ? wk.scratch + j * f->out_matrix : obase[j] + k * osize[j];
      if (f->fn(wk.arg, wk.res, wk.iw, wk.w, 0) != 0) {
        failed = k;
        break;
      }
      for (int j = 0; j < f->n_out; ++j)
        if (is_transposed(f, j)) transpose_into(obase[j] + k * osize[j], wk.res[j], f->out_rows[j], f->out_cols[j]);
    }
    if (ts) PyEval_RestoreThread(ts);
    if (failed >= 0) {
      PyErr_Format(PyExc_RuntimeError, "%U failed at state %zd (the generated function returned an error)", f->name,
                   failed);
      goto done;
    }
  }
  result = pack(f, out);
  memset(out, 0, sizeof(out));
done:
  for (int i = 0; i < MAX_IO; ++i) {
    Py_XDECREF(held[i]);
    Py_XDECREF(out[i]);
  }
  work_free(&wk);
  return result;
}

static PyObject *function_vectorcall(PyObject *self, PyObject *const *args, size_t nargsf, PyObject *kwnames) {
  FunctionObject *f = (FunctionObject *)self;
  Py_ssize_t nargs = PyVectorcall_NARGS(nargsf);
  if (kwnames && PyTuple_GET_SIZE(kwnames) > 0) {
    PyErr_Format(PyExc_TypeError, "%U takes no keyword arguments", f->name);
    return NULL;
  }
  if (nargs != f->n_in) {
    PyObject *sep = PyUnicode_FromString(", ");
    PyObject *names = sep ? PyUnicode_Join(sep, f->in_names) : NULL;
    Py_XDECREF(sep);
    if (names) {
      PyErr_Format(PyExc_TypeError, "%U takes %d inputs (%U), got %zd", f->name, f->n_in, names, nargs);
      Py_DECREF(names);
    }
    return NULL;
  }
  return f->batched ? call_batch(f, args) : call_point(f, args);
}

static int read_sizes(PyObject *seq, Py_ssize_t *dst, int count, const char *what) {
  for (int i = 0; i < count; ++i) {
    Py_ssize_t v = PyLong_AsSsize_t(PyTuple_GET_ITEM(seq, i));
    if (v < 0) {
      if (!PyErr_Occurred()) PyErr_Format(PyExc_ValueError, "%s: negative size", what);
      return -1;
    }
    dst[i] = v;
  }
  return 0;
}

/* Function(address, name, in_names, in_sizes, out_rows, out_cols, work, keepalive, reduce, batched) */
static PyObject *function_new(PyTypeObject *type, PyObject *args, PyObject *kwds) {
  unsigned long long address;
  PyObject *name, *in_names, *in_sizes, *out_rows, *out_cols, *work, *keepalive, *reduce;
  int batched;
  if (!PyArg_ParseTuple(args, "KUO!O!O!O!O!OOp", &address, &name, &PyTuple_Type, &in_names, &PyTuple_Type, &in_sizes,
                        &PyTuple_Type, &out_rows, &PyTuple_Type, &out_cols, &PyTuple_Type, &work, &keepalive, &reduce,
                        &batched))
    return NULL;
  Py_ssize_t n_in = PyTuple_GET_SIZE(in_sizes), n_out = PyTuple_GET_SIZE(out_rows);
  if (address == 0 || n_in > MAX_IO || n_out < 1 || n_out > MAX_IO || PyTuple_GET_SIZE(in_names) != n_in ||
      PyTuple_GET_SIZE(out_cols) != n_out || PyTuple_GET_SIZE(work) != 4) {
    PyErr_SetString(PyExc_ValueError, "Function: inconsistent description");
    return NULL;
  }
  FunctionObject *f = (FunctionObject *)type->tp_alloc(type, 0);
  if (!f) return NULL;
  f->fn = (casadi_fn)(uintptr_t)address;
  f->vectorcall = function_vectorcall;
  f->n_in = (int)n_in;
  f->n_out = (int)n_out;
  f->batched = batched;
  Py_INCREF(name);
  f->name = name;
  Py_INCREF(in_names);
  f->in_names = in_names;
  Py_INCREF(keepalive);
  f->keepalive = keepalive;
  Py_INCREF(reduce);
  f->reduce = reduce;
  Py_ssize_t w[4];
  if (read_sizes(in_sizes, f->in_size, f->n_in, "in_sizes") < 0 || read_sizes(out_rows, f->out_rows, f->n_out, "out_rows") < 0 ||
      read_sizes(out_cols, f->out_cols, f->n_out, "out_cols") < 0 || read_sizes(work, w, 4, "work") < 0) {
    Py_DECREF(f);
    return NULL;
  }
  f->sz_arg = w[0] > n_in ? w[0] : n_in;
  f->sz_res = w[1] > n_out ? w[1] : n_out;
  f->sz_iw = w[2];
  f->sz_w = w[3];
  f->in_total = 0;
  for (int i = 0; i < f->n_in; ++i) f->in_total += f->in_size[i];
  f->out_matrix = 0;
  for (int j = 0; j < f->n_out; ++j)
    if (is_transposed(f, j) && f->out_rows[j] * f->out_cols[j] > f->out_matrix) f->out_matrix = f->out_rows[j] * f->out_cols[j];
  return (PyObject *)f;
}

static int function_traverse(FunctionObject *f, visitproc visit, void *arg) {
  Py_VISIT(f->keepalive);
  Py_VISIT(f->reduce);
  return 0;
}

static int function_clear(FunctionObject *f) {
  Py_CLEAR(f->keepalive);
  Py_CLEAR(f->reduce);
  return 0;
}

static void function_dealloc(FunctionObject *f) {
  PyObject_GC_UnTrack(f);
  function_clear(f);
  Py_XDECREF(f->name);
  Py_XDECREF(f->in_names);
  Py_TYPE(f)->tp_free((PyObject *)f);
}

static PyObject *function_repr(FunctionObject *f) {
  return PyUnicode_FromFormat("<dyngen %s function %U (compiled, extension call path)>",
                              f->batched ? "batched" : "native", f->name);
}

static PyObject *function_reduce(FunctionObject *f, PyObject *unused) {
  if (f->reduce == Py_None) {
    PyErr_Format(PyExc_TypeError, "cannot pickle %U (a handle into a loaded library)", f->name);
    return NULL;
  }
  Py_INCREF(f->reduce);
  return f->reduce;
}

static PyObject *get_name(FunctionObject *f, void *c) { Py_INCREF(f->name); return f->name; }
static PyObject *get_n_in(FunctionObject *f, void *c) { return PyLong_FromLong(f->n_in); }
static PyObject *get_n_out(FunctionObject *f, void *c) { return PyLong_FromLong(f->n_out); }
static PyObject *get_batched(FunctionObject *f, void *c) { return PyBool_FromLong(f->batched); }
static PyObject *get_call_path(FunctionObject *f, void *c) { return PyUnicode_FromString("extension"); }

static PyGetSetDef function_getset[] = {
    {"name", (getter)get_name, NULL, "name of the generated function", NULL},
    {"n_in", (getter)get_n_in, NULL, "number of inputs", NULL},
    {"n_out", (getter)get_n_out, NULL, "number of outputs", NULL},
    {"batched", (getter)get_batched, NULL, "True for a batched function", NULL},
    {"call_path", (getter)get_call_path, NULL, "'extension'", NULL},
    {NULL},
};

static PyMethodDef function_methods[] = {
    {"__reduce__", (PyCFunction)function_reduce, METH_NOARGS, NULL},
    {NULL},
};

static PyTypeObject FunctionType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "_dyngen_fastcall.Function",
    .tp_basicsize = sizeof(FunctionObject),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_doc = "A compiled CasADi function called through its address (see dyngen.native).",
    .tp_new = function_new,
    .tp_dealloc = (destructor)function_dealloc,
    .tp_traverse = (traverseproc)function_traverse,
    .tp_clear = (inquiry)function_clear,
    .tp_repr = (reprfunc)function_repr,
    .tp_call = PyVectorcall_Call,
    .tp_vectorcall_offset = offsetof(FunctionObject, vectorcall),
    .tp_getset = function_getset,
    .tp_methods = function_methods,
};

static struct PyModuleDef fastcall_module = {
    PyModuleDef_HEAD_INIT, "_dyngen_fastcall",
    "Vectorcall wrappers of CasADi-generated C functions (built and loaded by dyngen.native).", -1, NULL,
};

PyMODINIT_FUNC PyInit__dyngen_fastcall(void) {
  import_array();
  if (PyType_Ready(&FunctionType) < 0) return NULL;
  PyObject *m = PyModule_Create(&fastcall_module);
  if (!m) return NULL;
  Py_INCREF(&FunctionType);
  if (PyModule_AddObject(m, "Function", (PyObject *)&FunctionType) < 0) {
    Py_DECREF(&FunctionType);
    Py_DECREF(m);
    return NULL;
  }
  return m;
}
