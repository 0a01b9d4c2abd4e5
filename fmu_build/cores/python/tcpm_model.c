/* tcp-muscle Python core: tcpm_model.h over an embedded CPython. See tcpm_model.h.
 *
 * The interpreter is started once per process (or the host's is used when the host is a
 * Python process); every call takes the GIL with PyGILState_Ensure, so instances may live in
 * different threads. Before an interpreter is started here, the Python environment is found
 * as follows, and a failure names what was looked for:
 *   1. TCP_MUSCLE_PYTHONHOME: a venv or installation; its bin/python3 is the program name;
 *   2. else the interpreter recorded at build time (resources/tcp_muscle_python.json,
 *      "executable"), if it exists on this machine;
 *   3. else libpython's default prefix (with a warning).
 * TCP_MUSCLE_PYTHONPATH and the recorded site-packages are added to sys.path by the core
 * module (resources/<TCPM_PY_MODULE>.py) before it imports the bundled model. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "tcpm_model.h"

#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "tcpm_core.h"

#define ENV_FILE "tcp_muscle_python.json"
#define HOME_VAR "TCP_MUSCLE_PYTHONHOME"
#define PATH_VAR "TCP_MUSCLE_PYTHONPATH"

static pthread_mutex_t start_lock = PTHREAD_MUTEX_INITIALIZER;
static int embedded = 0;         /* 1: this core started the interpreter */
static PyObject *core_module;    /* the core module (a new reference, kept for the process) */

/* ------------------------------------------------------------------ small helpers */

static int is_file(const char *p) {
    struct stat st;
    return p && stat(p, &st) == 0 && S_ISREG(st.st_mode);
}

/* the resources folder as a path: FMI 3.0 passes a path, FMI 2.0 a file URI */
static void resource_path(const char *loc, char *out, size_t n) {
    const char *s = loc ? loc : "";
    if (!strncmp(s, "file://", 7)) {
        s += 7;
        if (!strncmp(s, "localhost/", 10)) s += 9;
    } else if (!strncmp(s, "file:", 5)) {
        s += 5;
    }
    size_t k = 0;
    for (; *s && k + 1 < n; s++) {
        unsigned hi, lo;
        if (*s == '%' && sscanf(s + 1, "%1x%1x", &hi, &lo) == 2) {
            out[k++] = (char)(hi * 16 + lo);
            s += 2;
        } else {
            out[k++] = *s;
        }
    }
    while (k > 1 && out[k - 1] == '/') k--;
    out[k] = '\0';
}

/* the value of the top-level string key of the flat JSON file written by the builder (escapes
 * \" \\ \/ only: the file holds paths) into out; 0 if found */
static int json_string(const char *text, const char *key, char *out, size_t n) {
    char pat[64];
    snprintf(pat, sizeof pat, "\"%s\"", key);
    const char *p = strstr(text, pat);
    if (!p) return 1;
    p += strlen(pat);
    while (*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r') p++;
    if (*p++ != ':') return 1;
    while (*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r') p++;
    if (*p++ != '"') return 1;
    size_t k = 0;
    for (; *p && *p != '"' && k + 1 < n; p++) {
        if (*p == '\\' && p[1]) p++;
        out[k++] = *p;
    }
    out[k] = '\0';
    return *p == '"' ? 0 : 1;
}

static void append(char *buf, size_t n, const char *text) {
    size_t k = strlen(buf);
    if (k && k + 2 < n) {
        buf[k++] = ';';
        buf[k++] = ' ';
        buf[k] = '\0';
    }
    snprintf(buf + k, n - k, "%s", text);
}

/* the pending Python exception as "Type: message" (cleared); under the GIL */
static void exception_text(char *msg, size_t n) {
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    PyErr_NormalizeException(&type, &value, &tb);
    PyObject *s = value ? PyObject_Str(value) : NULL;
    const char *text = s ? PyUnicode_AsUTF8(s) : NULL;
    const char *name = type ? ((PyTypeObject *)type)->tp_name : "exception";
    snprintf(msg, n, "%s: %s", name, text ? text : "(no message)");
    PyErr_Clear();
    Py_XDECREF(s);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
}

/* ------------------------------------------------------------------ the interpreter */

/* start the interpreter once per process; warnings go to warn */
static int start_python(const char *res, char *msg, size_t n, char *warn, size_t wn) {
    pthread_mutex_lock(&start_lock);
    if (Py_IsInitialized()) {
        pthread_mutex_unlock(&start_lock);
        return 0;
    }
    /* extension modules (numpy) are not linked against libpython and need its symbols in the
     * global namespace, but hosts load an FMU with RTLD_LOCAL: promote libpython */
    Dl_info info;
    if (dladdr((void *)&Py_InitializeFromConfig, &info) && info.dli_fname
        && !dlopen(info.dli_fname, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD)) {
        char w[1024];
        snprintf(w, sizeof w, "tcp-muscle FMU: could not make %s global (%s)", info.dli_fname,
                 dlerror());
        append(warn, wn, w);
    }
    char exe[4096] = "", looked[8192] = "", w[8192];
    const char *home = getenv(HOME_VAR);
    if (home && *home) {
        const char *rel[] = {"/bin/python3", "/bin/python"};
        for (int i = 0; i < 2 && !exe[0]; i++) {
            snprintf(w, sizeof w, "%s%s", home, rel[i]);
            if (is_file(w)) snprintf(exe, sizeof exe, "%s", w);
        }
        snprintf(looked, sizeof looked, "%s=%s (%s)", HOME_VAR, home,
                 exe[0] ? exe : "holds no bin/python3");
        if (!exe[0]) {
            snprintf(w, sizeof w, "tcp-muscle FMU: %s=%s holds no bin/python3; the embedded "
                     "Python falls back to the default prefix of libpython", HOME_VAR, home);
            append(warn, wn, w);
        }
    } else {
        char path[4200];
        snprintf(path, sizeof path, "%s/%s", res, ENV_FILE);
        FILE *f = fopen(path, "rb");
        if (!f) {
            snprintf(looked, sizeof looked, "%s unset, no %s", HOME_VAR, path);
            snprintf(w, sizeof w, "tcp-muscle FMU: no %s and %s unset; the embedded Python uses "
                     "the default prefix of libpython and may miss the packages this FMU needs",
                     path, HOME_VAR);
            append(warn, wn, w);
        } else {
            char text[16384];
            size_t k = fread(text, 1, sizeof text - 1, f);
            text[k] = '\0';
            fclose(f);
            if (json_string(text, "executable", exe, sizeof exe)) exe[0] = '\0';
            snprintf(looked, sizeof looked, "%s unset, the interpreter recorded in %s: %s",
                     HOME_VAR, path, exe[0] ? exe : "(none)");
            if (exe[0] && !is_file(exe)) {
                snprintf(w, sizeof w, "tcp-muscle FMU: the Python environment recorded in %s "
                         "(%s) does not exist on this machine; set %s (and/or %s)", path, exe,
                         HOME_VAR, PATH_VAR);
                append(warn, wn, w);
                exe[0] = '\0';
            }
        }
    }
    PyConfig config;
    PyConfig_InitPythonConfig(&config);
    config.install_signal_handlers = 0;   /* the host's signals stay the host's */
    config.parse_argv = 0;
    PyStatus st = exe[0] ? PyConfig_SetBytesString(&config, &config.program_name, exe)
                         : PyStatus_Ok();
    if (!PyStatus_Exception(st)) st = Py_InitializeFromConfig(&config);
    PyConfig_Clear(&config);
    if (PyStatus_Exception(st)) {
        snprintf(msg, n, "tcp-muscle FMU: the embedded Python did not start (%s%s%s); looked "
                 "for: %s. Set %s to a Python %d.%d environment (venv or installation) that has "
                 "the packages in resources/requirements.txt, or add directories with %s",
                 st.func ? st.func : "", st.func ? ": " : "", st.err_msg ? st.err_msg : "?",
                 looked, HOME_VAR, PY_MAJOR_VERSION, PY_MINOR_VERSION, PATH_VAR);
        pthread_mutex_unlock(&start_lock);
        return TCPM_ERROR;
    }
    embedded = 1;
    PyEval_SaveThread();   /* release the GIL: every call takes it with PyGILState_Ensure */
    pthread_mutex_unlock(&start_lock);
    return 0;
}

static const char LOADER[] =
    "def load(name, path):\n"
    "    import importlib.util, sys\n"
    "    mod = sys.modules.get(name)\n"
    "    if mod is None:\n"
    "        spec = importlib.util.spec_from_file_location(name, path)\n"
    "        mod = importlib.util.module_from_spec(spec)\n"
    "        sys.modules[name] = mod\n"
    "        try:\n"
    "            spec.loader.exec_module(mod)\n"
    "        except BaseException:\n"
    "            sys.modules.pop(name, None)\n"
    "            raise\n"
    "    return mod\n";

/* the core module from resources/ (once per process); under the GIL */
static PyObject *load_core_module(const char *res) {
    if (core_module) return core_module;
    PyObject *g = PyDict_New(), *r = NULL, *mod = NULL;
    if (g && !PyDict_SetItemString(g, "__builtins__", PyEval_GetBuiltins()))
        r = PyRun_String(LOADER, Py_file_input, g, g);
    PyObject *load = r ? PyDict_GetItemString(g, "load") : NULL;
    if (load) {
        char path[4200];
        snprintf(path, sizeof path, "%s/%s.py", res, TCPM_PY_MODULE);
        mod = PyObject_CallFunction(load, "ss", TCPM_PY_MODULE, path);
    }
    Py_XDECREF(r);
    Py_XDECREF(g);
    core_module = mod;
    return mod;
}

/* ------------------------------------------------------------------ calls into Python */

/* map the pending exception to a TCPM_* code and its message (core.classify); under the GIL */
static int failure(char *msg, size_t n) {
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    PyErr_NormalizeException(&type, &value, &tb);
    int code = TCPM_ERROR;
    PyObject *r = value && core_module
                      ? PyObject_CallMethod(core_module, "classify", "(O)", value) : NULL;
    if (r && PyTuple_Check(r) && PyTuple_GET_SIZE(r) == 2) {
        code = (int)PyLong_AsLong(PyTuple_GET_ITEM(r, 0));
        const char *text = PyUnicode_AsUTF8(PyTuple_GET_ITEM(r, 1));
        snprintf(msg, n, "%s", text ? text : "(no message)");
    } else {
        PyErr_Restore(type, value, tb);
        type = value = tb = NULL;
        exception_text(msg, n);
    }
    PyErr_Clear();
    Py_XDECREF(r);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    return code ? code : TCPM_ERROR;
}

static PyObject *param_value(const tcpm_model *m, int i) {
    for (int k = 0; k < TCPM_NVARS; k++) {
        const tcpm_var *v = &TCPM_VARS[k];
        if ((v->kind != K_PARAM && v->kind != K_FIXED) || v->idx != i) continue;
        switch (v->type) {
        case V_I32: return PyLong_FromLong((long)m->pv[i]);
        case V_BOOL: return PyBool_FromLong(m->pv[i] != 0.0);
        case V_STR: return PyUnicode_FromString(m->ps[i]);
        default: return PyFloat_FromDouble(m->pv[i]);
        }
    }
    return PyFloat_FromDouble(m->pv[i]);
}

static PyObject *param_tuple(const tcpm_model *m) {
    PyObject *t = PyTuple_New(TCPM_NPARAMS);
    for (int i = 0; t && i < TCPM_NPARAMS; i++) {
        PyObject *x = param_value(m, i);
        if (!x) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, i, x);
    }
    return t;
}

/* hand the parameter set to the Python instance if it changed; under the GIL */
static int hand_params(tcpm_model *m, char *msg, size_t n) {
    if (m->synced) return 0;
    PyObject *t = param_tuple(m);
    PyObject *r = t ? PyObject_CallMethod((PyObject *)m->py, "set_params", "(O)", t) : NULL;
    Py_XDECREF(t);
    if (!r) return failure(msg, n);
    Py_DECREF(r);
    m->synced = 1;
    return 0;
}

/* doubles of a Python sequence into out[0..k) (k = its length, at most n_max); -1 on error */
static int doubles(PyObject *seq, double *out, int n_max) {
    PyObject *f = PySequence_Fast(seq, "expected a sequence of numbers");
    if (!f) return -1;
    Py_ssize_t k = PySequence_Fast_GET_SIZE(f);
    if (k > n_max) k = n_max;
    for (Py_ssize_t i = 0; i < k; i++) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(f, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(f);
            return -1;
        }
    }
    Py_DECREF(f);
    return (int)k;
}

/* call method name of the instance with args (a new tuple, stolen) and read up to n_out
 * doubles of the result; 0 or a TCPM_* code with msg */
static int call(tcpm_model *m, const char *name, PyObject *args, double *out, int n_out,
                int *got, char *msg, size_t n) {
    int e = hand_params(m, msg, n);
    if (e) {
        Py_XDECREF(args);
        return e;
    }
    PyObject *fn = args ? PyObject_GetAttrString((PyObject *)m->py, name) : NULL;
    PyObject *r = fn ? PyObject_CallObject(fn, args) : NULL;
    Py_XDECREF(fn);
    Py_XDECREF(args);
    if (!r) return failure(msg, n);
    int k = doubles(r, out, n_out);
    Py_DECREF(r);
    if (k < 0) return failure(msg, n);
    if (got) *got = k;
    return 0;
}

/* ------------------------------------------------------------------ the core interface */

void tcpm_init(tcpm_model *m) {
    void *py = m->py;
    memset(m, 0, sizeof *m);
    m->py = py;
    m->T = TCPM_START_T;
    m->Tamb = TCPM_START_TAMB;
    m->P = TCPM_START_P;
    m->F = TCPM_START_F;
    m->Ts = TCPM_START_TS;
    for (int k = 0; k < TCPM_NVARS; k++) {
        const tcpm_var *v = &TCPM_VARS[k];
        if (v->kind != K_PARAM && v->kind != K_FIXED) continue;
        if (v->type == V_STR) snprintf(m->ps[v->idx], TCPM_PSTR, "%s", v->str ? v->str : "");
        else m->pv[v->idx] = v->type == V_F64 ? v->f64 : (double)v->i32;
    }
}

int tcpm_open(tcpm_model *m, const char *resources, char *msg, size_t n) {
    char res[4096], warn[TCPM_MSG] = "";
    resource_path(resources, res, sizeof res);
    int e = start_python(res, msg, n, warn, sizeof warn);
    if (e) return e;
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *mod = load_core_module(res);
    PyObject *inst = mod ? PyObject_CallMethod(mod, "Instance", "si", res, embedded) : NULL;
    if (!inst) {
        char why[TCPM_MSG];
        if (mod) failure(why, sizeof why);
        else exception_text(why, sizeof why);
        snprintf(msg, n, "%s%s%s", why, warn[0] ? " | " : "", warn);
        PyGILState_Release(g);
        return TCPM_ERROR;
    }
    PyObject *notes = PyObject_GetAttrString(inst, "warnings");
    const char *text = notes && PyUnicode_Check(notes) ? PyUnicode_AsUTF8(notes) : NULL;
    if (text && *text) append(warn, sizeof warn, text);
    Py_XDECREF(notes);
    PyErr_Clear();
    m->py = inst;
    m->synced = 0;
    PyGILState_Release(g);
    snprintf(msg, n, "%s", warn);
    return 0;
}

void tcpm_close(tcpm_model *m) {
    if (!m->py) return;
    PyGILState_STATE g = PyGILState_Ensure();
    Py_DECREF((PyObject *)m->py);
    PyGILState_Release(g);
    m->py = NULL;
}

void tcpm_restore(tcpm_model *dst, const tcpm_model *src) {
    void *py = dst->py;
    *dst = *src;
    dst->py = py;
    dst->synced = 0;   /* the Python instance may hold another parameter set */
}

int tcpm_check_all(tcpm_model *m, char *msg, size_t n) {
    PyGILState_STATE g = PyGILState_Ensure();
    m->synced = 0;
    int e = hand_params(m, msg, n);
    PyGILState_Release(g);
    return e;
}

double tcpm_param(const tcpm_model *m, int i) { return m->pv[i]; }

const char *tcpm_param_string(const tcpm_model *m, int i) { return m->ps[i]; }

int tcpm_check_param(tcpm_model *m, int i, double v, const char *s, int initialized, char *msg,
                     size_t n) {
    if (s && strlen(s) >= TCPM_PSTR) {
        snprintf(msg, n, "the value of parameter %d is longer than %d characters", i,
                 TCPM_PSTR - 1);
        return TCPM_RANGE;
    }
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *t = param_tuple(m);
    PyObject *x = s ? PyUnicode_FromString(s) : NULL;
    if (!s && t) {   /* the value in the parameter's own type */
        PyObject *y = NULL;
        for (int k = 0; k < TCPM_NVARS; k++) {
            const tcpm_var *var = &TCPM_VARS[k];
            if ((var->kind == K_PARAM || var->kind == K_FIXED) && var->idx == i) {
                y = var->type == V_I32 ? PyLong_FromLong((long)v)
                  : var->type == V_BOOL ? PyBool_FromLong(v != 0.0) : PyFloat_FromDouble(v);
                break;
            }
        }
        x = y;
    }
    PyObject *r = t && x ? PyObject_CallMethod((PyObject *)m->py, "check_param", "OiOi", t, i, x,
                                               initialized)
                         : NULL;
    Py_XDECREF(t);
    Py_XDECREF(x);
    int e = 0;
    if (!r) e = failure(msg, n);
    Py_XDECREF(r);
    PyGILState_Release(g);
    return e;
}

void tcpm_set_param(tcpm_model *m, int i, double v, const char *s) {
    if (s) {
        if (strcmp(m->ps[i], s) == 0) return;
        snprintf(m->ps[i], TCPM_PSTR, "%s", s);
    } else {
        if (m->pv[i] == v) return;
        m->pv[i] = v;
    }
    m->synced = 0;
    m->eq_valid = m->sens_valid = 0;
}

const char *tcpm_error(const tcpm_model *m) { return m->err[0] ? m->err : NULL; }

int tcpm_solve(tcpm_model *m, char *msg, size_t n) {
    if (m->eq_valid) return TCPM_OK;
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *guess;
    if (m->n_eq > 0) {
        guess = PyTuple_New(m->n_eq);
        for (int i = 0; guess && i < m->n_eq; i++)
            PyTuple_SET_ITEM(guess, i, PyFloat_FromDouble(m->eq[i]));
    } else {
        guess = Py_NewRef(Py_None);
    }
    double out[N_Y + TCPM_NEQ_MAX];
    int got = 0;
    int e = call(m, "solve", guess ? Py_BuildValue("(ddN)", m->T, m->F, guess) : NULL, out,
                 N_Y + TCPM_NEQ_MAX, &got, msg, n);
    PyGILState_Release(g);
    if (e) return e;
    if (got <= N_Y) {
        snprintf(msg, n, "the core module's solve returned %d values, expected more than %d",
                 got, N_Y);
        return TCPM_ERROR;
    }
    memcpy(m->y, out, sizeof m->y);
    m->n_eq = got - N_Y;
    memcpy(m->eq, out + N_Y, (size_t)m->n_eq * sizeof(double));
    m->eq_valid = 1;
    m->sens_valid = 0;
    return TCPM_OK;
}

int tcpm_sensitivities(tcpm_model *m, char *msg, size_t n) {
    int e = tcpm_solve(m, msg, n);
    if (e || m->sens_valid) return e;
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *state = PyTuple_New(m->n_eq);
    for (int i = 0; state && i < m->n_eq; i++)
        PyTuple_SET_ITEM(state, i, PyFloat_FromDouble(m->eq[i]));
    double out[2 * N_Y];
    int got = 0;
    e = call(m, "sensitivities", state ? Py_BuildValue("(ddN)", m->T, m->F, state) : NULL, out,
             2 * N_Y, &got, msg, n);
    PyGILState_Release(g);
    if (e) return e;
    if (got != 2 * N_Y) {
        snprintf(msg, n, "the core module's sensitivities returned %d values, expected %d", got,
                 2 * N_Y);
        return TCPM_ERROR;
    }
    memcpy(m->dy_dT, out, sizeof m->dy_dT);
    memcpy(m->dy_dF, out + N_Y, sizeof m->dy_dF);
    m->sens_valid = 1;
    return TCPM_OK;
}

int tcpm_needs_contraction(const tcpm_model *m) {
    return TCPM_DRIVE != 0 && m->pv[TCPM_PIDX_R_CONTRACTION] != 0.0;
}

/* the values of Instance.thermal in the order of tcpm_heat: der[2], loss, e[N_E], then the
 * partials d_der[2][N_J], d_loss[N_J], d_e[N_E][N_J] */
#define TH_VALUES (3 + N_E)
#define TH_ALL (TH_VALUES + (3 + N_E) * N_J)

static void heat_from(const double *v, tcpm_heat *h) {
    h->der[0] = v[0];
    h->der[1] = v[1];
    h->loss = v[2];
    memcpy(h->e, v + 3, sizeof h->e);
    const double *d = v + TH_VALUES;
    memcpy(h->d_der, d, sizeof h->d_der);
    memcpy(h->d_loss, d + 2 * N_J, sizeof h->d_loss);
    memcpy(h->d_e, d + 3 * N_J, sizeof h->d_e);
}

/* The FMI layer passes a const model to the thermal calls; the parameter hand-over, the
 * thermal cache and the error message are caches of this instance, written through a cast. */
void tcpm_thermal(const tcpm_model *cm, double c, int partials, tcpm_heat *h) {
    tcpm_model *m = (tcpm_model *)cm;
    if (!(m->th_valid && m->synced && m->th_T == m->T && m->th_Ts == m->Ts && m->th_P == m->P
          && m->th_Tamb == m->Tamb && m->th_c == c && (m->th_partials || !partials))) {
        double out[TH_ALL];
        int got = 0;
        m->err[0] = '\0';
        PyGILState_STATE g = PyGILState_Ensure();
        int e = call(m, "thermal", Py_BuildValue("(dddddi)", m->T, m->Ts, m->P, m->Tamb, c,
                                                 partials), out, TH_ALL, &got, m->err,
                     sizeof m->err);
        PyGILState_Release(g);
        if (!e && got != TH_ALL) {
            snprintf(m->err, sizeof m->err, "the core module's thermal returned %d values, "
                     "expected %d", got, TH_ALL);
            e = TCPM_ERROR;
        }
        m->th_valid = !e;
        m->th_partials = partials;
        m->th_T = m->T;
        m->th_Ts = m->Ts;
        m->th_P = m->P;
        m->th_Tamb = m->Tamb;
        m->th_c = c;
        if (e) {
            for (int i = 0; i < TH_ALL; i++) out[i] = NAN;
            if (!m->err[0]) snprintf(m->err, sizeof m->err, "the thermal model failed");
        }
        heat_from(out, &m->th_out);
    }
    *h = m->th_out;
}

void tcpm_cs_step(const tcpm_model *cm, double c, double dc_dT, double h, double x_next[2]) {
    tcpm_model *m = (tcpm_model *)cm;
    x_next[0] = x_next[1] = NAN;
    m->err[0] = '\0';
    PyGILState_STATE g = PyGILState_Ensure();
    int e = call(m, "cs_step", Py_BuildValue("(ddddddd)", m->T, m->Ts, m->P, m->Tamb, c, dc_dT,
                                             h),
                 x_next, 2, NULL, m->err, sizeof m->err);
    PyGILState_Release(g);
    if (e) x_next[0] = x_next[1] = NAN;
}

static int finite_all(const double *v, int k) {
    for (int i = 0; i < k; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

int tcpm_check_state(tcpm_model *self, const tcpm_model *m, char *msg, size_t n) {
    int flags[5] = {m->synced, m->eq_valid, m->sens_valid, m->th_valid, m->th_partials};
    for (int i = 0; i < 5; i++)
        if (flags[i] != 0 && flags[i] != 1) {
            snprintf(msg, n, "the cache flags are corrupt");
            return TCPM_RANGE;
        }
    if (m->n_eq < 0 || m->n_eq > TCPM_NEQ_MAX) {
        snprintf(msg, n, "the warm start has %d values (0..%d)", m->n_eq, TCPM_NEQ_MAX);
        return TCPM_RANGE;
    }
    if (!finite_all(m->eq, TCPM_NEQ_MAX) || !finite_all(m->y, N_Y)
        || !finite_all(m->dy_dT, N_Y) || !finite_all(m->dy_dF, N_Y)
        || !finite_all(m->pv, TCPM_NPARAMS)
        || !(isfinite(m->th_T) && isfinite(m->th_Ts) && isfinite(m->th_P)
             && isfinite(m->th_Tamb) && isfinite(m->th_c))) {
        snprintf(msg, n, "a cached or parameter value is not finite");
        return TCPM_RANGE;
    }
    for (int i = 0; i < TCPM_NPARAMS; i++)
        if (!memchr(m->ps[i], '\0', TCPM_PSTR)) {
            snprintf(msg, n, "String parameter %d is not terminated", i);
            return TCPM_RANGE;
        }
    if (!memchr(m->err, '\0', TCPM_ERR)) {
        snprintf(msg, n, "the error text is not terminated");
        return TCPM_RANGE;
    }
    /* the parameter set, checked by the library in this instance's Python object */
    tcpm_model tmp = *m;
    tmp.py = self->py;
    tmp.synced = 0;
    self->synced = 0;   /* the Python object now holds the checked set, not self's */
    PyGILState_STATE g = PyGILState_Ensure();
    int e = hand_params(&tmp, msg, n);
    PyGILState_Release(g);
    return e;
}
