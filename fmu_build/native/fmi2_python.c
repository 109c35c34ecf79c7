/* RodFMU's Python face: the FMI 2.0 co-simulation functions on top of the Python slave.
 *
 * Loaded by fmi2_loader.c once a CPython with global symbols is in the process; compiled
 * against that Python's headers and not linked to libpython (its symbols come from the
 * process). It
 *   - starts the interpreter if the host has none (isolated: no PYTHON* variables read, no
 *     signal handlers installed; the build machine's site-packages added), and releases the
 *     GIL between calls; a host Python is used as it is;
 *   - owns the FMI state machine (calls out of order are refused with fmi2Error and a
 *     message) and the FMU states;
 *   - calls the slave's pythonfmu methods (constructor, setup_experiment, ..., do_step,
 *     get_real/..., set_real/..., _get_fmu_state, _set_fmu_state, _fmu_state_to_bytes,
 *     _fmu_state_from_bytes) and drains its log queue to the host's logger;
 *   - turns a Python exception into the status of its attribute fmi2_status ("warning",
 *     "discard", "error", "fatal"; default fmi2Error) and logs its text, whether or not
 *     logging is on, always with a category. Debug messages (status OK) follow loggingOn
 *     and fmi2SetDebugLogging. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2_face.h"
#include "rodfmu_build.h"   /* generated: paths, versions, GUID, the face module's source */

enum fsm {
    S_INSTANTIATED, S_INITIALIZATION, S_STEP_COMPLETE, S_STEP_FAILED, S_TERMINATED, S_ERROR,
    S_FATAL, S_COUNT
};
static const char *const FSM_NAME[S_COUNT] = {
    "instantiated", "initialization mode", "step complete", "step failed (after a Discard)",
    "terminated", "error", "fatal"};

#define ANY_BUT_FATAL ((1u << S_FATAL) - 1u)
#define BIT(s) (1u << (s))
#define MAX_CATEGORIES 32
#define STATE_MAGIC 0x52464d55u         /* a live FMU state of this face ("RFMU") */
#define BLOB_HEADER "RodFMU-face-state-2"   /* the header is checksummed (CRC-32) */
#define BLOB_HEADER_1 "RodFMU-face-state-1"  /* before: no checksum; still read */

typedef struct state_box {
    uint32_t magic;
    struct state_box *next, *prev;
    struct component *owner;
    PyObject *py;           /* the slave's state object */
    int fsm;                /* the FMI state it was taken in */
    double last_time;       /* LastSuccessfulTime then */
    int terminated;         /* fmi2Terminated then */
} state_box;

typedef struct component {
    struct component *next;
    char *name;
    fmi2CallbackFunctions cb;
    int fsm;
    int debug;                          /* loggingOn / fmi2SetDebugLogging */
    uint32_t enabled;                   /* enabled categories (bit i = categories[i]) */
    int n_categories;
    char *categories[MAX_CATEGORIES];
    PyObject *slave, *queue;
    char *resources;                    /* fmuResourceLocation, kept for fmi2Reset */
    int visible;
    double start_time, last_time;
    int terminated;                     /* fmi2Terminated status: the slave cannot go on */
    char **strings;                     /* the last fmi2GetString's values */
    size_t n_strings;
    state_box *states;                  /* FMU states taken from this instance */
} component;

static component *live;                 /* instances of this face, for a harmless double free */
static pthread_mutex_t live_lock = PTHREAD_MUTEX_INITIALIZER;
static PyObject *face;                  /* the face module (fmu_build/native/face.py) */
static PyObject *s_do_step, *s_get_real, *s_set_real, *s_describe, *s_drain;

/* --- Python is usable from this thread ------------------------------------------------------- */
static int python_alive(void) {
#if PY_VERSION_HEX >= 0x030D0000
    return Py_IsInitialized() && !Py_IsFinalizing();
#else
    return Py_IsInitialized() && !_Py_IsFinalizing();
#endif
}

/* --- logging ------------------------------------------------------------------------------------- */
static const char *category_of(fmi2Status s) {
    switch (s) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

static int category_index(const component *c, const char *category) {
    for (int i = 0; i < c->n_categories; i++)
        if (strcmp(c->categories[i], category) == 0) return i;
    return -1;
}

/* Warnings and worse always reach the logger; debug messages only when enabled. */
static int wanted(const component *c, fmi2Status s, const char *category) {
    if (s >= fmi2Warning) return 1;
    if (!c->debug) return 0;
    int i = category_index(c, category);
    return i < 0 || (c->enabled >> i) & 1u;
}

static void emit(const fmi2CallbackFunctions *cb, const char *instance, fmi2Status s,
                 const char *category, const char *text) {
    if (cb == NULL || cb->logger == NULL) {
        if (s >= fmi2Error) fprintf(stderr, "RodFMU [%s]: %s\n", instance, text);
        return;
    }
    size_t n = strlen(text);
    char *escaped = malloc(2 * n + 1);       /* the message is a printf format: '%' -> "%%" */
    if (escaped == NULL) return;
    char *q = escaped;
    for (const char *p = text; *p; p++) {
        *q++ = *p;
        if (*p == '%') *q++ = '%';
    }
    *q = '\0';
    cb->logger(cb->componentEnvironment, instance, s,
               category && *category ? category : category_of(s), escaped);
    free(escaped);
}

static void logf_(component *c, fmi2Status s, const char *fmt, ...) {
    char text[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    if (wanted(c, s, category_of(s))) emit(&c->cb, c->name, s, category_of(s), text);
}

/* Forward the slave's queued messages (GIL held). */
static void drain(component *c) {
    if (c->queue == NULL || !PyList_Check(c->queue) || PyList_GET_SIZE(c->queue) == 0) return;
    PyObject *entries = PyObject_CallMethodObjArgs(face, s_drain, c->queue, NULL);
    if (entries == NULL) {
        PyErr_Clear();
        PySequence_DelSlice(c->queue, 0, PY_SSIZE_T_MAX);
        PyErr_Clear();
        return;
    }
    for (Py_ssize_t i = 0; i < PyList_GET_SIZE(entries); i++) {
        int status;
        const char *category, *text;
        if (!PyArg_ParseTuple(PyList_GET_ITEM(entries, i), "iss", &status, &category, &text)) {
            PyErr_Clear();
            continue;
        }
        if (status < fmi2OK || status > fmi2Fatal) status = fmi2Error;
        if (wanted(c, (fmi2Status)status, category))
            emit(&c->cb, c->name, (fmi2Status)status, category, text);
    }
    Py_DECREF(entries);
}

/* The pending Python exception as an FMI status, its message logged (GIL held). */
static fmi2Status python_failure(component *c, const fmi2CallbackFunctions *cb,
                                 const char *instance, const char *where) {
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    PyErr_NormalizeException(&type, &value, &tb);
    fmi2Status status = fmi2Error;
    const char *text = NULL;
    PyObject *described = NULL, *py_where = PyUnicode_FromString(where);
    if (face != NULL && py_where != NULL)
        described = PyObject_CallMethodObjArgs(face, s_describe, type ? type : Py_None,
                                               value ? value : Py_None, tb ? tb : Py_None,
                                               py_where, NULL);
    Py_XDECREF(py_where);
    int st;
    if (described != NULL && PyArg_ParseTuple(described, "is", &st, &text)) {
        status = st >= fmi2Warning && st <= fmi2Fatal ? (fmi2Status)st : fmi2Error;
    } else {
        PyErr_Clear();
        text = NULL;
    }
    if (c != NULL) drain(c);
    char fallback[512];
    if (text == NULL) {
        snprintf(fallback, sizeof fallback, "RodFMU: %s failed with a Python exception that "
                 "could not be described", where);
        text = fallback;
    }
    emit(cb, instance, status, category_of(status), text);
    Py_XDECREF(described);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    return status;
}

/* --- the registry of live instances ---------------------------------------------------------- */
static component *find_live(fmi2Component p) {
    component *found = NULL;
    pthread_mutex_lock(&live_lock);
    for (component *c = live; c; c = c->next)
        if ((void *)c == p) { found = c; break; }
    pthread_mutex_unlock(&live_lock);
    return found;
}

RODFMU_EXPORT int face_live_instances(void) {
    int n = 0;
    pthread_mutex_lock(&live_lock);
    for (component *c = live; c; c = c->next) n++;
    pthread_mutex_unlock(&live_lock);
    return n;
}

static state_box *find_state(fmi2FMUstate p) {
    state_box *found = NULL;
    pthread_mutex_lock(&live_lock);
    for (component *c = live; c && !found; c = c->next)
        for (state_box *b = c->states; b; b = b->next)
            if ((void *)b == p) { found = b; break; }
    pthread_mutex_unlock(&live_lock);
    return found;
}

/* --- starting Python ---------------------------------------------------------------------------- */
static int start_interpreter(char *msg, size_t size) {
    PyConfig config;
    PyConfig_InitIsolatedConfig(&config);      /* no PYTHON* variables, no user site */
    config.install_signal_handlers = 0;        /* the host's signals stay the host's */
    config.site_import = 1;
    config.parse_argv = 0;
    PyStatus st = PyConfig_SetBytesString(&config, &config.program_name, RODFMU_PY_PROGRAM);
    if (!PyStatus_Exception(st) && RODFMU_PY_HOME[0])
        st = PyConfig_SetBytesString(&config, &config.home, RODFMU_PY_HOME);
    if (!PyStatus_Exception(st)) st = Py_InitializeFromConfig(&config);
    PyConfig_Clear(&config);
    if (PyStatus_Exception(st)) {
        snprintf(msg, size, "RodFMU: CPython %s could not initialize (%s%s%s): its standard "
                 "library was expected under %s; reinstall that Python or rebuild the FMU "
                 "on this machine (make fmu)", RODFMU_PY_VERSION,
                 st.func ? st.func : "", st.func ? ": " : "", st.err_msg ? st.err_msg : "?",
                 RODFMU_PY_HOME);
        return 2;
    }
    /* the build machine's site-packages (numpy, numba, scipy, h5py), .pth files included */
    PyObject *site = PyImport_ImportModule("site");
    int failed = site == NULL;
    if (!failed) {
        const char *dirs = RODFMU_SITE_DIRS;
        while (*dirs && !failed) {
            const char *end = strchr(dirs, '\n');
            size_t n = end ? (size_t)(end - dirs) : strlen(dirs);
            PyObject *r = PyObject_CallMethod(site, "addsitedir", "s#", dirs, (Py_ssize_t)n);
            failed = r == NULL;
            Py_XDECREF(r);
            dirs += n + (end != NULL);
        }
        Py_DECREF(site);
    }
    if (failed) {
        PyErr_Clear();
        snprintf(msg, size, "RodFMU: the embedded CPython %s cannot add its site-packages",
                 RODFMU_PY_VERSION);
        PyEval_SaveThread();
        return 1;
    }
    PyEval_SaveThread();                       /* release the GIL between FMI calls */
    return 0;
}

static int start_face_module(int embedded, char *msg, size_t size) {
    PyObject *modules = PyImport_GetModuleDict();
    PyObject *module = PyDict_GetItemString(modules, RODFMU_FACE_MODULE);   /* borrowed */
    if (module != NULL) {
        Py_INCREF(module);
    } else {
        module = PyModule_New(RODFMU_FACE_MODULE);
        PyObject *code = module ? Py_CompileString(RODFMU_FACE_SOURCE, "rodfmu/face.py",
                                                   Py_file_input) : NULL;
        PyObject *globals = module ? PyModule_GetDict(module) : NULL;   /* borrowed */
        PyObject *r = NULL;
        if (code != NULL && PyDict_SetItemString(globals, "__builtins__",
                                                 PyEval_GetBuiltins()) == 0)
            r = PyEval_EvalCode(code, globals, globals);
        Py_XDECREF(code);
        int ok = r != NULL;
        Py_XDECREF(r);
        if (ok) {
            PyObject *python = PyUnicode_FromString(RODFMU_PY_EXECUTABLE);
            ok = python && PyDict_SetItemString(globals, "BUILD_PYTHON", python) == 0 &&
                 PyDict_SetItemString(globals, "EMBEDDED", embedded ? Py_True : Py_False) == 0
                 && PyDict_SetItemString(modules, RODFMU_FACE_MODULE, module) == 0;
            Py_XDECREF(python);
        }
        if (!ok) {
            PyObject *type, *value, *tb;
            PyErr_Fetch(&type, &value, &tb);
            PyObject *s = value ? PyObject_Str(value) : NULL;
            snprintf(msg, size, "RodFMU: its Python face does not run here: %s",
                     s && PyUnicode_Check(s) ? PyUnicode_AsUTF8(s) : "?");
            Py_XDECREF(s);
            Py_XDECREF(type);
            Py_XDECREF(value);
            Py_XDECREF(tb);
            PyErr_Clear();
            Py_XDECREF(module);
            return 1;
        }
    }
    face = module;
    s_do_step = PyUnicode_InternFromString("do_step");
    s_get_real = PyUnicode_InternFromString("get_real");
    s_set_real = PyUnicode_InternFromString("set_real");
    s_describe = PyUnicode_InternFromString("describe");
    s_drain = PyUnicode_InternFromString("drain");
    return 0;
}

RODFMU_EXPORT int face_start(const rodfmu_face_start_info *info, char *msg, size_t size) {
    (void)info;
    int embedded = 0;
    if (!Py_IsInitialized()) {
        int r = start_interpreter(msg, size);
        if (r != 0) return r;
        embedded = 1;
    } else if (!python_alive()) {
        snprintf(msg, size, "RodFMU: the host's Python is shutting down; no new instance");
        return 1;
    }
    PyGILState_STATE g = PyGILState_Ensure();
    int r = start_face_module(embedded, msg, size);
    PyGILState_Release(g);
    return r;
}

/* --- instances ------------------------------------------------------------------------------------ */
static void free_strings(component *c) {
    for (size_t i = 0; i < c->n_strings; i++) free(c->strings[i]);
    free(c->strings);
    c->strings = NULL;
    c->n_strings = 0;
}

/* A new slave for c (GIL held); 0 = fine, else the status (logged). */
static fmi2Status make_slave(component *c) {
    PyObject *r = PyObject_CallMethod(face, "new_instance", "ssin", c->resources, c->name,
                                      c->visible, (Py_ssize_t)(intptr_t)c);
    PyObject *slave = NULL, *queue = NULL, *categories = NULL;
    if (r == NULL || !PyArg_ParseTuple(r, "OOO", &slave, &queue, &categories)) {
        Py_XDECREF(r);
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_TypeError, "new_instance gave no triple");
        return python_failure(c, &c->cb, c->name, "fmi2Instantiate");
    }
    Py_INCREF(slave);
    Py_INCREF(queue);
    c->slave = slave;
    c->queue = queue;
    for (int i = 0; i < c->n_categories; i++) free(c->categories[i]);
    c->n_categories = 0;
    for (Py_ssize_t i = 0; i < PyTuple_Size(categories) && i < MAX_CATEGORIES; i++) {
        const char *name = PyUnicode_AsUTF8(PyTuple_GET_ITEM(categories, i));
        if (name == NULL) { PyErr_Clear(); continue; }
        c->categories[c->n_categories++] = strdup(name);
    }
    Py_DECREF(r);
    drain(c);
    return fmi2OK;
}

static void drop_slave(component *c) {     /* GIL held */
    Py_CLEAR(c->slave);
    Py_CLEAR(c->queue);
}

RODFMU_EXPORT fmi2Component face_fmi2Instantiate(fmi2String name, fmi2Type type,
                                                 fmi2String guid, fmi2String resources,
                                                 const fmi2CallbackFunctions *cb,
                                                 fmi2Boolean visible, fmi2Boolean loggingOn) {
    const char *instance = name ? name : "RodFMU";
    char text[1024];
    if (type != fmi2CoSimulation) {
        emit(cb, instance, fmi2Error, "logStatusError",
             "RodFMU: fmi2Instantiate: RodFMU is a co-simulation FMU (fmuType fmi2CoSimulation); "
             "it has no model exchange interface");
        return NULL;
    }
    if (guid == NULL || strcmp(guid, RODFMU_GUID) != 0) {
        snprintf(text, sizeof text, "RodFMU: fmi2Instantiate: GUID %s is not this binary's %s: "
                 "the modelDescription.xml and the binary come from different builds",
                 guid ? guid : "(null)", RODFMU_GUID);
        emit(cb, instance, fmi2Error, "logStatusError", text);
        return NULL;
    }
    if (resources == NULL || !*resources) {
        emit(cb, instance, fmi2Error, "logStatusError",
             "RodFMU: fmi2Instantiate: fmuResourceLocation is empty; RodFMU needs its "
             "resources folder (the bundled Python code)");
        return NULL;
    }
    if (!python_alive()) {
        emit(cb, instance, fmi2Error, "logStatusError",
             "RodFMU: fmi2Instantiate: Python is shutting down in this process");
        return NULL;
    }
    component *c = calloc(1, sizeof *c);
    if (c == NULL) return NULL;
    c->name = strdup(instance);
    c->resources = strdup(resources);
    if (cb) c->cb = *cb;
    c->debug = loggingOn != fmi2False;
    c->enabled = 0xffffffffu;
    c->visible = visible != fmi2False;
    c->fsm = S_INSTANTIATED;
    PyGILState_STATE g = PyGILState_Ensure();
    fmi2Status s = make_slave(c);
    PyGILState_Release(g);
    if (s > fmi2Warning) {
        free(c->name);
        free(c->resources);
        for (int i = 0; i < c->n_categories; i++) free(c->categories[i]);
        free(c);
        return NULL;
    }
    pthread_mutex_lock(&live_lock);
    c->next = live;
    live = c;
    pthread_mutex_unlock(&live_lock);
    return c;
}

RODFMU_EXPORT void face_fmi2FreeInstance(fmi2Component p) {
    pthread_mutex_lock(&live_lock);
    component **link = &live;
    while (*link && (void *)*link != p) link = &(*link)->next;
    component *c = *link;
    if (c != NULL) *link = c->next;
    pthread_mutex_unlock(&live_lock);
    if (c == NULL) return;          /* not ours, or freed already: harmless */
    int py = python_alive();        /* after the host's Python has shut down: C memory only */
    PyGILState_STATE g;
    if (py) g = PyGILState_Ensure();
    for (state_box *b = c->states, *next; b; b = next) {
        next = b->next;
        if (py) Py_XDECREF(b->py);
        b->magic = 0;
        free(b);
    }
    if (py) {
        drain(c);
        drop_slave(c);
        PyGILState_Release(g);
    }
    free_strings(c);
    for (int i = 0; i < c->n_categories; i++) free(c->categories[i]);
    free(c->name);
    free(c->resources);
    free(c);
}

/* --- the state machine ------------------------------------------------------------------------- */
/* Look up c, check the call is allowed in its state; on refusal log why. */
static component *enter(fmi2Component p, const char *function, unsigned allowed,
                        fmi2Status *refusal) {
    component *c = find_live(p);
    *refusal = fmi2Error;
    if (c == NULL) {
        fprintf(stderr, "RodFMU: %s called with an instance that does not exist (freed?)\n",
                function);
        return NULL;
    }
    if (!(allowed & BIT(c->fsm))) {
        if (c->fsm == S_FATAL) *refusal = fmi2Fatal;
        logf_(c, fmi2Error, "RodFMU: %s is not allowed in state \"%s\"%s", function,
              FSM_NAME[c->fsm],
              c->fsm == S_TERMINATED ? " (after fmi2Terminate; use fmi2Reset to start again)"
              : c->fsm == S_STEP_FAILED ? " (the last fmi2DoStep was discarded: roll back with "
                                          "fmi2SetFMUstate, or fmi2Terminate)"
              : c->fsm == S_ERROR ? " (after an error: fmi2SetFMUstate, fmi2Reset or "
                                    "fmi2FreeInstance)" : "");
        return NULL;
    }
    if (!python_alive()) {
        if (strcmp(function, "fmi2Terminate") == 0) {
            /* hosts that end their runs from exit handlers (libcosim) come here after the
             * interpreter is gone: the process is ending, there is nothing left to do */
            c->fsm = S_TERMINATED;
            *refusal = fmi2OK;
            return NULL;
        }
        logf_(c, fmi2Error, "RodFMU: %s: Python has shut down in this process", function);
        return NULL;
    }
    if (c->slave == NULL && strcmp(function, "fmi2Reset") != 0 &&
        strcmp(function, "fmi2SetDebugLogging") != 0 && strcmp(function, "fmi2FreeFMUstate")) {
        logf_(c, fmi2Error, "RodFMU: %s: this instance has no slave (its fmi2Reset failed); "
              "call fmi2Reset again or fmi2FreeInstance", function);
        return NULL;
    }
    return c;
}

/* After a Python call: which status; an error in a state-changing call leaves the instance
 * in state error, a fatal one in fatal. */
static fmi2Status settle(component *c, fmi2Status s, int changes_state) {
    if (s == fmi2Fatal) c->fsm = S_FATAL;
    else if (s == fmi2Error && changes_state) c->fsm = S_ERROR;
    return s;
}

/* Call a slave method with no arguments (GIL taken here). */
static fmi2Status call0(component *c, const char *method, const char *where, int changes) {
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *r = PyObject_CallMethod(c->slave, method, NULL);
    fmi2Status s = fmi2OK;
    if (r == NULL) s = python_failure(c, &c->cb, c->name, where);
    else drain(c);
    Py_XDECREF(r);
    PyGILState_Release(g);
    return settle(c, s, changes);
}

#define BEGIN(fn, allowed)                                              \
    fmi2Status refusal_;                                                \
    component *c = enter(p, fn, allowed, &refusal_);                    \
    if (c == NULL) return refusal_

RODFMU_EXPORT fmi2Status face_fmi2SetDebugLogging(fmi2Component p, fmi2Boolean on, size_t n,
                                                  const fmi2String categories[]) {
    BEGIN("fmi2SetDebugLogging", ~0u);
    c->debug = on != fmi2False;
    if (n == 0) {
        c->enabled = 0xffffffffu;
        return fmi2OK;
    }
    if (categories == NULL) {
        logf_(c, fmi2Error, "RodFMU: fmi2SetDebugLogging: %zu categories but no array", n);
        return fmi2Error;
    }
    uint32_t enabled = 0;
    fmi2Status s = fmi2OK;
    for (size_t i = 0; i < n; i++) {
        int k = categories[i] ? category_index(c, categories[i]) : -1;
        if (k < 0) {
            char known[512] = "";
            for (int j = 0; j < c->n_categories; j++) {
                strncat(known, j ? ", " : "", sizeof known - strlen(known) - 1);
                strncat(known, c->categories[j], sizeof known - strlen(known) - 1);
            }
            logf_(c, fmi2Error, "RodFMU: fmi2SetDebugLogging: unknown log category \"%s\" "
                  "(RodFMU has: %s)", categories[i] ? categories[i] : "(null)", known);
            s = fmi2Error;
        } else if (strcmp(categories[i], "logAll") == 0) {
            enabled = 0xffffffffu;
        } else {
            enabled |= 1u << k;
        }
    }
    c->enabled = enabled;
    return s;
}

RODFMU_EXPORT fmi2Status face_fmi2SetupExperiment(fmi2Component p, fmi2Boolean tolDefined,
                                                  fmi2Real tol, fmi2Real start,
                                                  fmi2Boolean stopDefined, fmi2Real stop) {
    BEGIN("fmi2SetupExperiment", BIT(S_INSTANTIATED));
    if (!isfinite(start) || (stopDefined && !(stop >= start)) || (tolDefined && !(tol > 0))) {
        logf_(c, fmi2Error, "RodFMU: fmi2SetupExperiment: needs a finite startTime, stopTime >= "
              "startTime and tolerance > 0; got startTime = %g, stopTime = %g%s, tolerance = "
              "%g%s", start, stop, stopDefined ? "" : " (undefined)", tol,
              tolDefined ? "" : " (undefined)");
        return fmi2Error;
    }
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *py_stop = stopDefined ? PyFloat_FromDouble(stop) : (Py_INCREF(Py_None), Py_None);
    PyObject *py_tol = tolDefined ? PyFloat_FromDouble(tol) : (Py_INCREF(Py_None), Py_None);
    PyObject *r = PyObject_CallMethod(c->slave, "setup_experiment", "dOO", start, py_stop,
                                      py_tol);
    fmi2Status s = fmi2OK;
    if (r == NULL) s = python_failure(c, &c->cb, c->name, "fmi2SetupExperiment");
    else drain(c);
    Py_XDECREF(r);
    Py_DECREF(py_stop);
    Py_DECREF(py_tol);
    PyGILState_Release(g);
    if (s <= fmi2Warning) c->start_time = c->last_time = start;
    return settle(c, s, 0);
}

RODFMU_EXPORT fmi2Status face_fmi2EnterInitializationMode(fmi2Component p) {
    BEGIN("fmi2EnterInitializationMode", BIT(S_INSTANTIATED));
    fmi2Status s = call0(c, "enter_initialization_mode", "fmi2EnterInitializationMode", 1);
    if (s <= fmi2Warning) c->fsm = S_INITIALIZATION;
    return s;
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

RODFMU_EXPORT fmi2Status face_fmi2ExitInitializationMode(fmi2Component p) {
    BEGIN("fmi2ExitInitializationMode", BIT(S_INITIALIZATION));
    /* The first initialization in a process loads (or, on a cold cache, compiles) numba's
     * kernels: say so before, and how long it took after. */
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *flag = PyObject_GetAttrString(face, "first_initialization_done");
    int first = flag != NULL && !PyObject_IsTrue(flag);
    Py_XDECREF(flag);
    PyErr_Clear();
    if (first) PyObject_SetAttrString(face, "first_initialization_done", Py_True);
    PyErr_Clear();
    PyGILState_Release(g);
    if (first)
        logf_(c, fmi2OK, "RodFMU: first initialization in this process: loading the numba "
              "kernels from the cache (about 1 s), or compiling them once if the cache is cold "
              "(half a minute to a minute and a half, then cached for later processes)");
    double t0 = now();
    fmi2Status s = call0(c, "exit_initialization_mode", "fmi2ExitInitializationMode", 1);
    double elapsed = now() - t0;
    if (first && s <= fmi2Warning)
        logf_(c, fmi2OK, "RodFMU: the first initialization in this process took %.1f s%s",
              elapsed, elapsed > 10 ? " (the numba kernels were compiled; later processes "
                                      "load them from the cache)" : "");
    if (s <= fmi2Warning) {
        c->fsm = S_STEP_COMPLETE;
        c->last_time = c->start_time;
        c->terminated = 0;
    }
    return s;
}

RODFMU_EXPORT fmi2Status face_fmi2Terminate(fmi2Component p) {
    /* also after an error (hosts end a failed run with it; the standard only needs
     * fmi2Reset or fmi2FreeInstance there): accepted, nothing more to report */
    BEGIN("fmi2Terminate", BIT(S_STEP_COMPLETE) | BIT(S_STEP_FAILED) | BIT(S_ERROR));
    if (c->fsm == S_ERROR) {
        c->fsm = S_TERMINATED;
        return fmi2OK;
    }
    fmi2Status s = call0(c, "terminate", "fmi2Terminate", 1);
    if (s <= fmi2Warning) c->fsm = S_TERMINATED;
    return s;
}

RODFMU_EXPORT fmi2Status face_fmi2Reset(fmi2Component p) {
    BEGIN("fmi2Reset", ANY_BUT_FATAL);
    /* as pythonfmu does: a new slave (parameters back to their start values) */
    PyGILState_STATE g = PyGILState_Ensure();
    drain(c);
    drop_slave(c);
    fmi2Status s = make_slave(c);
    PyGILState_Release(g);
    if (s > fmi2Warning) {
        c->fsm = S_ERROR;       /* no slave: only fmi2FreeInstance / fmi2Reset make sense */
        return s;
    }
    c->fsm = S_INSTANTIATED;
    c->start_time = c->last_time = 0.0;
    c->terminated = 0;
    return fmi2OK;
}

/* --- values ---------------------------------------------------------------------------------------- */
#define GETTABLE (BIT(S_INSTANTIATED) | BIT(S_INITIALIZATION) | BIT(S_STEP_COMPLETE) | \
                  BIT(S_STEP_FAILED) | BIT(S_TERMINATED) | BIT(S_ERROR))
#define SETTABLE (BIT(S_INSTANTIATED) | BIT(S_INITIALIZATION) | BIT(S_STEP_COMPLETE))

static PyObject *vr_list(const fmi2ValueReference vr[], size_t n) {
    PyObject *list = PyList_New((Py_ssize_t)n);
    for (size_t i = 0; list && i < n; i++) {
        PyObject *v = PyLong_FromUnsignedLong(vr[i]);
        if (v == NULL) { Py_CLEAR(list); break; }
        PyList_SET_ITEM(list, (Py_ssize_t)i, v);
    }
    return list;
}

typedef enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING } value_type;
static const char *const GETTER[] = {"get_real", "get_integer", "get_boolean", "get_string"};
static const char *const SETTER[] = {"set_real", "set_integer", "set_boolean", "set_string"};
static const char *const GET_FN[] = {"fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean",
                                     "fmi2GetString"};
static const char *const SET_FN[] = {"fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean",
                                     "fmi2SetString"};

static fmi2Status get_values(fmi2Component p, value_type t, const fmi2ValueReference vr[],
                             size_t n, void *out) {
    BEGIN(GET_FN[t], GETTABLE);
    if (n == 0) return fmi2OK;
    if (vr == NULL || out == NULL) {
        logf_(c, fmi2Error, "RodFMU: %s: %zu values but a NULL array", GET_FN[t], n);
        return fmi2Error;
    }
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *list = vr_list(vr, n);
    PyObject *r = list ? (t == T_REAL ? PyObject_CallMethodObjArgs(c->slave, s_get_real, list,
                                                                   NULL)
                                      : PyObject_CallMethod(c->slave, GETTER[t], "(O)", list))
                       : NULL;
    Py_XDECREF(list);
    fmi2Status s = fmi2OK;
    if (r != NULL && (!PyList_Check(r) || PyList_GET_SIZE(r) != (Py_ssize_t)n)) {
        PyErr_Format(PyExc_TypeError, "%s returned %R, not a list of %zd values", GETTER[t], r,
                     (Py_ssize_t)n);
        Py_CLEAR(r);
    }
    if (r != NULL && t == T_STRING) free_strings(c);
    if (r != NULL && t == T_STRING) {
        c->strings = calloc(n, sizeof *c->strings);
        c->n_strings = c->strings ? n : 0;
    }
    for (size_t i = 0; r != NULL && i < n; i++) {
        PyObject *v = PyList_GET_ITEM(r, (Py_ssize_t)i);
        switch (t) {
        case T_REAL: ((fmi2Real *)out)[i] = PyFloat_AsDouble(v); break;
        case T_INTEGER: ((fmi2Integer *)out)[i] = (fmi2Integer)PyLong_AsLong(v); break;
        case T_BOOLEAN: {
            int b = PyObject_IsTrue(v);
            ((fmi2Boolean *)out)[i] = b > 0 ? fmi2True : fmi2False;
            break;
        }
        case T_STRING: {
            const char *u = PyUnicode_AsUTF8(v);
            if (u != NULL && c->strings) c->strings[i] = strdup(u);
            ((fmi2String *)out)[i] = c->strings ? c->strings[i] : NULL;
            break;
        }
        }
        if (PyErr_Occurred()) Py_CLEAR(r);
    }
    if (r == NULL) s = python_failure(c, &c->cb, c->name, GET_FN[t]);
    else drain(c);
    Py_XDECREF(r);
    PyGILState_Release(g);
    return settle(c, s, 0);
}

static fmi2Status set_values(fmi2Component p, value_type t, const fmi2ValueReference vr[],
                             size_t n, const void *in) {
    BEGIN(SET_FN[t], SETTABLE);
    if (n == 0) return fmi2OK;
    if (vr == NULL || in == NULL) {
        logf_(c, fmi2Error, "RodFMU: %s: %zu values but a NULL array", SET_FN[t], n);
        return fmi2Error;
    }
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *list = vr_list(vr, n);
    PyObject *values = list ? PyList_New((Py_ssize_t)n) : NULL;
    for (size_t i = 0; values && i < n; i++) {
        PyObject *v = NULL;
        switch (t) {
        case T_REAL: v = PyFloat_FromDouble(((const fmi2Real *)in)[i]); break;
        case T_INTEGER: v = PyLong_FromLong(((const fmi2Integer *)in)[i]); break;
        case T_BOOLEAN: v = PyBool_FromLong(((const fmi2Boolean *)in)[i] != fmi2False); break;
        case T_STRING: {
            const char *u = ((const fmi2String *)in)[i];
            if (u == NULL)
                PyErr_Format(PyExc_ValueError, "RodFMU: fmi2SetString: value %zu (value "
                             "reference %u) is a NULL pointer", i, vr[i]);
            else
                v = PyUnicode_DecodeUTF8(u, (Py_ssize_t)strlen(u), "strict");
            break;
        }
        }
        if (v == NULL) { Py_CLEAR(values); break; }
        PyList_SET_ITEM(values, (Py_ssize_t)i, v);
    }
    PyObject *r = values ? (t == T_REAL ? PyObject_CallMethodObjArgs(c->slave, s_set_real, list,
                                                                     values, NULL)
                                        : PyObject_CallMethod(c->slave, SETTER[t], "OO", list,
                                                              values))
                         : NULL;
    Py_XDECREF(list);
    Py_XDECREF(values);
    fmi2Status s = fmi2OK;
    if (r == NULL) s = python_failure(c, &c->cb, c->name, SET_FN[t]);
    else drain(c);
    Py_XDECREF(r);
    PyGILState_Release(g);
    return settle(c, s, 0);     /* a refused value changes nothing: the instance goes on */
}

RODFMU_EXPORT fmi2Status face_fmi2GetReal(fmi2Component p, const fmi2ValueReference vr[],
                                          size_t n, fmi2Real v[]) {
    return get_values(p, T_REAL, vr, n, v);
}
RODFMU_EXPORT fmi2Status face_fmi2GetInteger(fmi2Component p, const fmi2ValueReference vr[],
                                             size_t n, fmi2Integer v[]) {
    return get_values(p, T_INTEGER, vr, n, v);
}
RODFMU_EXPORT fmi2Status face_fmi2GetBoolean(fmi2Component p, const fmi2ValueReference vr[],
                                             size_t n, fmi2Boolean v[]) {
    return get_values(p, T_BOOLEAN, vr, n, v);
}
RODFMU_EXPORT fmi2Status face_fmi2GetString(fmi2Component p, const fmi2ValueReference vr[],
                                            size_t n, fmi2String v[]) {
    return get_values(p, T_STRING, vr, n, (void *)v);
}
RODFMU_EXPORT fmi2Status face_fmi2SetReal(fmi2Component p, const fmi2ValueReference vr[],
                                          size_t n, const fmi2Real v[]) {
    return set_values(p, T_REAL, vr, n, v);
}
RODFMU_EXPORT fmi2Status face_fmi2SetInteger(fmi2Component p, const fmi2ValueReference vr[],
                                             size_t n, const fmi2Integer v[]) {
    return set_values(p, T_INTEGER, vr, n, v);
}
RODFMU_EXPORT fmi2Status face_fmi2SetBoolean(fmi2Component p, const fmi2ValueReference vr[],
                                             size_t n, const fmi2Boolean v[]) {
    return set_values(p, T_BOOLEAN, vr, n, v);
}
RODFMU_EXPORT fmi2Status face_fmi2SetString(fmi2Component p, const fmi2ValueReference vr[],
                                            size_t n, const fmi2String v[]) {
    return set_values(p, T_STRING, vr, n, (const void *)v);
}

/* --- stepping -------------------------------------------------------------------------------------- */
/* The time the slave reached in a discarded step, if it says (an optional method
 * last_successful_time() returning seconds or None); else the step's start. GIL held. */
static double reached_time(component *c, double fallback) {
    if (!PyObject_HasAttrString(c->slave, "last_successful_time")) return fallback;
    PyObject *r = PyObject_CallMethod(c->slave, "last_successful_time", NULL);
    double t = fallback;
    if (r != NULL && r != Py_None) {
        double v = PyFloat_AsDouble(r);
        if (!PyErr_Occurred() && isfinite(v)) t = v;
    }
    Py_XDECREF(r);
    PyErr_Clear();
    return t;
}

RODFMU_EXPORT fmi2Status face_fmi2DoStep(fmi2Component p, fmi2Real t, fmi2Real h,
                                         fmi2Boolean noPrior) {
    (void)noPrior;
    BEGIN("fmi2DoStep", BIT(S_STEP_COMPLETE));
    if (!isfinite(t) || !isfinite(h) || !(h > 0)) {
        logf_(c, fmi2Error, "RodFMU: fmi2DoStep: the communication point must be finite and "
              "the step size a finite number > 0 [s]; got currentCommunicationPoint = %.17g s, "
              "communicationStepSize = %.17g s (refused; the rod stays at t = %.17g s)",
              t, h, c->last_time);
        return fmi2Error;
    }
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *py_t = PyFloat_FromDouble(t), *py_h = PyFloat_FromDouble(h);
    PyObject *r = py_t && py_h ? PyObject_CallMethodObjArgs(c->slave, s_do_step, py_t, py_h,
                                                            NULL) : NULL;
    Py_XDECREF(py_t);
    Py_XDECREF(py_h);
    fmi2Status s;
    int done = 0;
    if (r == NULL) {
        s = python_failure(c, &c->cb, c->name, "fmi2DoStep");
    } else {
        int truth = PyObject_IsTrue(r);
        if (truth < 0) {
            s = python_failure(c, &c->cb, c->name, "fmi2DoStep");
        } else {
            drain(c);
            s = truth ? fmi2OK : fmi2Discard;
            done = truth;
        }
    }
    Py_XDECREF(r);
    if (done || s == fmi2Warning) {
        c->last_time = t + h;
    } else if (s == fmi2Discard) {
        c->last_time = reached_time(c, t);
    }
    PyGILState_Release(g);
    if (s <= fmi2Warning) {
        c->fsm = S_STEP_COMPLETE;
    } else if (s == fmi2Discard) {
        c->fsm = S_STEP_FAILED;
        c->terminated = 1;
    }
    return settle(c, s, 1);
}

RODFMU_EXPORT fmi2Status face_fmi2CancelStep(fmi2Component p) {
    BEGIN("fmi2CancelStep", ANY_BUT_FATAL);
    logf_(c, fmi2Error, "RodFMU: fmi2CancelStep: fmi2DoStep never returns fmi2Pending, "
          "there is no step to cancel");
    return fmi2Error;
}

#define STATUS_STATES (BIT(S_STEP_COMPLETE) | BIT(S_STEP_FAILED) | BIT(S_TERMINATED) | \
                       BIT(S_ERROR))

RODFMU_EXPORT fmi2Status face_fmi2GetStatus(fmi2Component p, const fmi2StatusKind k,
                                            fmi2Status *v) {
    BEGIN("fmi2GetStatus", STATUS_STATES);
    (void)v;
    logf_(c, fmi2Discard, "RodFMU: fmi2GetStatus(%d): not provided (fmi2DoStep is never "
          "asynchronous)", (int)k);
    return fmi2Discard;
}

RODFMU_EXPORT fmi2Status face_fmi2GetRealStatus(fmi2Component p, const fmi2StatusKind k,
                                                fmi2Real *v) {
    BEGIN("fmi2GetRealStatus", STATUS_STATES);
    if (k == fmi2LastSuccessfulTime && v != NULL) {
        *v = c->last_time;
        return fmi2OK;
    }
    logf_(c, fmi2Discard, "RodFMU: fmi2GetRealStatus(%d): only fmi2LastSuccessfulTime", (int)k);
    return fmi2Discard;
}

RODFMU_EXPORT fmi2Status face_fmi2GetIntegerStatus(fmi2Component p, const fmi2StatusKind k,
                                                   fmi2Integer *v) {
    BEGIN("fmi2GetIntegerStatus", STATUS_STATES);
    (void)v;
    logf_(c, fmi2Discard, "RodFMU: fmi2GetIntegerStatus(%d): no integer status", (int)k);
    return fmi2Discard;
}

RODFMU_EXPORT fmi2Status face_fmi2GetBooleanStatus(fmi2Component p, const fmi2StatusKind k,
                                                   fmi2Boolean *v) {
    BEGIN("fmi2GetBooleanStatus", STATUS_STATES);
    if (k == fmi2Terminated && v != NULL) {
        *v = c->terminated ? fmi2True : fmi2False;
        return fmi2OK;
    }
    logf_(c, fmi2Discard, "RodFMU: fmi2GetBooleanStatus(%d): only fmi2Terminated", (int)k);
    return fmi2Discard;
}

RODFMU_EXPORT fmi2Status face_fmi2GetStringStatus(fmi2Component p, const fmi2StatusKind k,
                                                  fmi2String *v) {
    BEGIN("fmi2GetStringStatus", STATUS_STATES);
    (void)v;
    logf_(c, fmi2Discard, "RodFMU: fmi2GetStringStatus(%d): no string status", (int)k);
    return fmi2Discard;
}

RODFMU_EXPORT fmi2Status face_fmi2GetDirectionalDerivative(
    fmi2Component p, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[],
    size_t nz, const fmi2Real dz[], fmi2Real du[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dz; (void)du;
    BEGIN("fmi2GetDirectionalDerivative", ANY_BUT_FATAL);
    logf_(c, fmi2Error, "RodFMU: fmi2GetDirectionalDerivative is not provided "
          "(providesDirectionalDerivative is false)");
    return fmi2Error;
}

RODFMU_EXPORT fmi2Status face_fmi2SetRealInputDerivatives(
    fmi2Component p, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
    const fmi2Real v[]) {
    (void)vr; (void)n; (void)order; (void)v;
    BEGIN("fmi2SetRealInputDerivatives", ANY_BUT_FATAL);
    logf_(c, fmi2Error, "RodFMU: fmi2SetRealInputDerivatives: inputs are held constant over a "
          "step (canInterpolateInputs is false)");
    return fmi2Error;
}

RODFMU_EXPORT fmi2Status face_fmi2GetRealOutputDerivatives(
    fmi2Component p, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
    fmi2Real v[]) {
    (void)vr; (void)n; (void)order; (void)v;
    BEGIN("fmi2GetRealOutputDerivatives", ANY_BUT_FATAL);
    logf_(c, fmi2Error, "RodFMU: fmi2GetRealOutputDerivatives: no output derivatives "
          "(maxOutputDerivativeOrder is 0)");
    return fmi2Error;
}

/* --- FMU states ------------------------------------------------------------------------------------ */
static state_box *new_box(component *c, PyObject *py, int fsm, double t, int terminated) {
    state_box *b = calloc(1, sizeof *b);
    if (b == NULL) return NULL;
    b->magic = STATE_MAGIC;
    b->owner = c;
    b->py = py;
    b->fsm = fsm;
    b->last_time = t;
    b->terminated = terminated;
    pthread_mutex_lock(&live_lock);
    b->next = c->states;
    if (c->states) c->states->prev = b;
    c->states = b;
    pthread_mutex_unlock(&live_lock);
    return b;
}

static void unlink_box(state_box *b) {
    pthread_mutex_lock(&live_lock);
    if (b->prev) b->prev->next = b->next;
    else b->owner->states = b->next;
    if (b->next) b->next->prev = b->prev;
    pthread_mutex_unlock(&live_lock);
}

RODFMU_EXPORT fmi2Status face_fmi2GetFMUstate(fmi2Component p, fmi2FMUstate *out) {
    BEGIN("fmi2GetFMUstate", ANY_BUT_FATAL);
    if (out == NULL) {
        logf_(c, fmi2Error, "RodFMU: fmi2GetFMUstate: FMUstate pointer is NULL");
        return fmi2Error;
    }
    state_box *old = *out ? find_state(*out) : NULL;
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *r = PyObject_CallMethod(c->slave, "_get_fmu_state", NULL);
    fmi2Status s = fmi2OK;
    if (r == NULL) {
        s = python_failure(c, &c->cb, c->name, "fmi2GetFMUstate");
    } else if (old != NULL && old->owner == c) {        /* overwrite the given state */
        Py_XSETREF(old->py, r);
        old->fsm = c->fsm;
        old->last_time = c->last_time;
        old->terminated = c->terminated;
        drain(c);
    } else {
        state_box *b = new_box(c, r, c->fsm, c->last_time, c->terminated);
        if (b == NULL) {
            Py_DECREF(r);
            logf_(c, fmi2Error, "RodFMU: fmi2GetFMUstate: out of memory");
            s = fmi2Error;
        } else {
            *out = b;
        }
        drain(c);
    }
    PyGILState_Release(g);
    return settle(c, s, 0);
}

RODFMU_EXPORT fmi2Status face_fmi2SetFMUstate(fmi2Component p, fmi2FMUstate state) {
    BEGIN("fmi2SetFMUstate", ANY_BUT_FATAL);
    state_box *b = state ? find_state(state) : NULL;
    if (b == NULL) {
        logf_(c, fmi2Error, "RodFMU: fmi2SetFMUstate: this is no live FMU state of RodFMU "
              "(freed already, or from another FMU)");
        return fmi2Error;
    }
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *r = PyObject_CallMethod(c->slave, "_set_fmu_state", "(O)", b->py);
    fmi2Status s = fmi2OK;
    if (r == NULL) s = python_failure(c, &c->cb, c->name, "fmi2SetFMUstate");
    else drain(c);
    Py_XDECREF(r);
    PyGILState_Release(g);
    if (s <= fmi2Warning) {
        c->fsm = b->fsm == S_ERROR || b->fsm == S_FATAL ? S_STEP_COMPLETE : b->fsm;
        c->last_time = b->last_time;
        c->terminated = b->terminated;
        return s;
    }
    return settle(c, s, 0);     /* refused: the instance is as it was */
}

RODFMU_EXPORT fmi2Status face_fmi2FreeFMUstate(fmi2Component p, fmi2FMUstate *state) {
    BEGIN("fmi2FreeFMUstate", ~0u);
    if (state == NULL || *state == NULL) return fmi2OK;
    state_box *b = find_state(*state);
    if (b == NULL) {
        logf_(c, fmi2Error, "RodFMU: fmi2FreeFMUstate: this is no live FMU state of RodFMU");
        return fmi2Error;
    }
    unlink_box(b);
    PyGILState_STATE g = PyGILState_Ensure();
    Py_XDECREF(b->py);
    PyGILState_Release(g);
    b->magic = 0;
    free(b);
    *state = NULL;
    return fmi2OK;
}

/* Serialized: BLOB_HEADER '\0', the FMI state byte, the fmi2Terminated byte, the
 * LastSuccessfulTime (8 bytes, native order), the CRC-32 (IEEE 802.3, little-endian) of
 * these first 30 bytes, then the slave's bytes (checksummed by snapshot_io themselves).
 * A CRC-32 detects every error burst of up to 32 bits, so every single-bit flip of the
 * header, its checksum included. Format 1 (BLOB_HEADER_1, written before: the same without
 * the CRC) is still read, its fields range-checked only. */
#define FIELDS_SIZE (sizeof BLOB_HEADER + 2 + sizeof(double))
#define HEADER_SIZE (FIELDS_SIZE + 4)
#define HEADER_1_SIZE (sizeof BLOB_HEADER_1 + 2 + sizeof(double))

static uint32_t crc32_ieee(const unsigned char *p, size_t n) {
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; i++) {
        crc ^= p[i];
        for (int k = 0; k < 8; k++) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return ~crc;
}

static void put_le32(unsigned char *p, uint32_t v) {
    for (int i = 0; i < 4; i++) p[i] = (unsigned char)(v >> (8 * i));
}

static uint32_t get_le32(const unsigned char *p) {
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

static PyObject *state_bytes(component *c, state_box *b) {     /* GIL held */
    PyObject *r = PyObject_CallMethod(c->slave, "_fmu_state_to_bytes", "(O)", b->py);
    if (r != NULL && !PyBytes_Check(r)) {
        PyErr_Format(PyExc_TypeError, "_fmu_state_to_bytes returned %.80s, not bytes",
                     Py_TYPE(r)->tp_name);
        Py_CLEAR(r);
    }
    return r;
}

RODFMU_EXPORT fmi2Status face_fmi2SerializedFMUstateSize(fmi2Component p, fmi2FMUstate state,
                                                         size_t *size) {
    BEGIN("fmi2SerializedFMUstateSize", ANY_BUT_FATAL);
    state_box *b = state ? find_state(state) : NULL;
    if (b == NULL || size == NULL) {
        logf_(c, fmi2Error, "RodFMU: fmi2SerializedFMUstateSize: no live FMU state of RodFMU");
        return fmi2Error;
    }
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *r = state_bytes(c, b);
    fmi2Status s = fmi2OK;
    if (r == NULL) s = python_failure(c, &c->cb, c->name, "fmi2SerializedFMUstateSize");
    else *size = HEADER_SIZE + (size_t)PyBytes_GET_SIZE(r);
    Py_XDECREF(r);
    PyGILState_Release(g);
    return settle(c, s, 0);
}

RODFMU_EXPORT fmi2Status face_fmi2SerializeFMUstate(fmi2Component p, fmi2FMUstate state,
                                                    fmi2Byte bytes[], size_t size) {
    BEGIN("fmi2SerializeFMUstate", ANY_BUT_FATAL);
    state_box *b = state ? find_state(state) : NULL;
    if (b == NULL || bytes == NULL) {
        logf_(c, fmi2Error, "RodFMU: fmi2SerializeFMUstate: no live FMU state of RodFMU, or "
              "no buffer");
        return fmi2Error;
    }
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *r = state_bytes(c, b);
    fmi2Status s = fmi2OK;
    if (r == NULL) {
        s = python_failure(c, &c->cb, c->name, "fmi2SerializeFMUstate");
    } else if (size < HEADER_SIZE + (size_t)PyBytes_GET_SIZE(r)) {
        logf_(c, fmi2Error, "RodFMU: fmi2SerializeFMUstate: buffer of %zu bytes, the state "
              "needs %zu (ask fmi2SerializedFMUstateSize)", size,
              HEADER_SIZE + (size_t)PyBytes_GET_SIZE(r));
        s = fmi2Error;
    } else {
        unsigned char *u = (unsigned char *)bytes;
        memcpy(u, BLOB_HEADER, sizeof BLOB_HEADER);
        u[sizeof BLOB_HEADER] = (unsigned char)b->fsm;
        u[sizeof BLOB_HEADER + 1] = (unsigned char)(b->terminated != 0);
        memcpy(u + sizeof BLOB_HEADER + 2, &b->last_time, sizeof(double));
        put_le32(u + FIELDS_SIZE, crc32_ieee(u, FIELDS_SIZE));
        memcpy(bytes + HEADER_SIZE, PyBytes_AS_STRING(r), (size_t)PyBytes_GET_SIZE(r));
    }
    Py_XDECREF(r);
    PyGILState_Release(g);
    return settle(c, s, 0);
}

RODFMU_EXPORT fmi2Status face_fmi2DeSerializeFMUstate(fmi2Component p, const fmi2Byte bytes[],
                                                      size_t size, fmi2FMUstate *state) {
    BEGIN("fmi2DeSerializeFMUstate", ANY_BUT_FATAL);
    const unsigned char *u = (const unsigned char *)bytes;
    size_t head;                        /* the header's length: 34 (format 2) or 30 (1) */
    if (state == NULL || bytes == NULL) {
        logf_(c, fmi2Error, "RodFMU: fmi2DeSerializeFMUstate: no bytes, or no FMUstate pointer");
        return fmi2Error;
    } else if (size >= HEADER_SIZE && memcmp(u, BLOB_HEADER, sizeof BLOB_HEADER) == 0) {
        uint32_t stored = get_le32(u + FIELDS_SIZE), computed = crc32_ieee(u, FIELDS_SIZE);
        if (stored != computed) {
            logf_(c, fmi2Error, "RodFMU: fmi2DeSerializeFMUstate: the header of this state "
                  "(\"" BLOB_HEADER "\": FMI state, terminated flag, LastSuccessfulTime) is "
                  "damaged: its checksum is %08x, these bytes give %08x; the state is refused",
                  (unsigned)stored, (unsigned)computed);
            return fmi2Error;
        }
        head = HEADER_SIZE;
    } else if (size >= HEADER_1_SIZE && memcmp(u, BLOB_HEADER_1, sizeof BLOB_HEADER_1) == 0) {
        head = HEADER_1_SIZE;
    } else {
        logf_(c, fmi2Error, "RodFMU: fmi2DeSerializeFMUstate: these %zu bytes are not a "
              "serialized RodFMU state (no \"" BLOB_HEADER "\" header)", size);
        return fmi2Error;
    }
    size_t at = head == HEADER_SIZE ? sizeof BLOB_HEADER : sizeof BLOB_HEADER_1;
    int fsm = u[at], terminated = u[at + 1];
    double last_time;
    memcpy(&last_time, u + at + 2, sizeof(double));
    if (fsm > S_TERMINATED || terminated > 1 || !isfinite(last_time)) {
        logf_(c, fmi2Error, "RodFMU: fmi2DeSerializeFMUstate: the header of this state is "
              "damaged (FMI state %d, terminated flag %d, LastSuccessfulTime %g); the state "
              "is refused", fsm, terminated, last_time);
        return fmi2Error;
    }
    PyGILState_STATE g = PyGILState_Ensure();
    PyObject *data = PyBytes_FromStringAndSize(bytes + head, (Py_ssize_t)(size - head));
    PyObject *r = data ? PyObject_CallMethod(c->slave, "_fmu_state_from_bytes", "(O)", data)
                       : NULL;
    Py_XDECREF(data);
    fmi2Status s = fmi2OK;
    if (r == NULL) {
        s = python_failure(c, &c->cb, c->name, "fmi2DeSerializeFMUstate");
    } else {
        state_box *b = new_box(c, r, fsm, last_time, terminated);
        if (b == NULL) {
            Py_DECREF(r);
            s = fmi2Error;
        } else {
            *state = b;
        }
        drain(c);
    }
    PyGILState_Release(g);
    return settle(c, s, 0);
}
