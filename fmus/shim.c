/* ldevsim FMU shim: the binaries/linux64/<id>.so of every ldevsim FMU built with a C compiler.
 *
 * pythonfmu 0.7.0's binary (renamed <id>.pythonfmu.so beside this one) has two defects and a cost
 * that this thin FMI 2.0 layer works around; every fmi2* call is otherwise forwarded unchanged:
 *
 * 1. It does not link libpython, so it loads only into a process that already has Python.  On the
 *    first fmi2Instantiate, if the process has no Python, the shim opens the libpython named in
 *    <resources>/ldevsim_python.txt (line 1; or $LDEVSIM_FMU_LIBPYTHON) with RTLD_GLOBAL and
 *    initialises it with the program name of line 2 (the interpreter the FMU was built with, or
 *    $LDEVSIM_FMU_PYTHON), so that the standard library is found; then it releases the GIL.
 * 2. It reports errors only as fmi2Fatal after destroying its Python object (any later call,
 *    fmi2FreeInstance included, crashes or corrupts the interpreter), and it drops every log
 *    message unless logging is on.  The Python slave (fmus/runtime.py) therefore never raises: it
 *    logs an error message with status fmi2Error and returns.  The shim turns logging on inside,
 *    watches the messages of each call and returns fmi2Error for a call that logged an error; it
 *    forwards to the host's logger every message with a status other than OK (OK ones only when
 *    the host enabled logging).  Should the inner binary still return fmi2Fatal, the instance is
 *    marked dead: later calls return fmi2Error without reaching it and fmi2FreeInstance leaks it.
 *
 * 3. Its wrapper is slow for the calls of every step: fmi2GetReal/fmi2SetReal/fmi2DoStep cost
 *    about 0.8 us each in it (a std::function per call, a Python list built with Py_BuildValue per
 *    element, the method called by name, four strings built to drain the log queue), more than
 *    the unit's own get/set.  The shim serves these calls itself when it can (the fast path):
 *    after the inner fmi2Instantiate (and fmi2Reset, which constructs a new slave) it picks up the
 *    slave just constructed on this thread from sys.modules['_ldevsim_fmu_bridge'].pending (the
 *    protocol is in fmus/runtime.py's docstring) with strong references to the unit's values
 *    list, the unit and the slave's do_step and log queue, and per value reference whether it is
 *    a Real / a Real input.  No bridge or no slave there (another slave, an older runtime): no
 *    fast path, every call forwarded as before.  With the GIL taken per call:
 *    - fmi2GetReal: unit stepping, every value reference a Real -> the floats of the values list;
 *    - fmi2SetReal: unit stepping or initialising, every value reference a Real input -> Python
 *      floats into the values list (what runtime.py's inline fast paths do);
 *      anything else (a wrong or non-Real value reference, an output, init mode, a value that is
 *      no number, a log message still queued) forwards the whole call, which gives the message;
 *    - fmi2DoStep: always the slave's do_step(t, h), True -> fmi2OK, False -> fmi2Discard, and the
 *      messages it logged drained and handled exactly as pythonfmu's wrapper does after a call (so
 *      point 2 applies unchanged: a logged error makes it fmi2Error); an exception leaving
 *      do_step (it catches every one) is fmi2Fatal, as with pythonfmu.  The shim then keeps
 *      fmi2LastSuccessfulTime and fmi2Terminated (GetRealStatus/GetBooleanStatus) itself, as
 *      pythonfmu's fmi2DoStep would have set them.
 *    The Python C API is looked up with dlsym once Python is there (no libpython or Python.h at
 *    build time); the references are released in fmi2FreeInstance.
 *
 * The inner binary is loaded with the first instance and unloaded with the last one, as a host
 * would load and unload pythonfmu's binary itself.  Errors of the shim itself (no Python, no inner
 * binary) go to the host's logger; fmi2Instantiate then returns NULL.
 * Build: gcc -O2 -fPIC -shared -fvisibility=hidden -o <id>.so shim.c -ldl -lpthread
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <wchar.h>

/* ------------------------------------------------------------- FMI 2.0 types (fmi2TypesPlatform.h) */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);
typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))

/* ------------------------------------------------------------------------------ the inner binary */
#define FMI2_FUNCTIONS(X) \
    X(fmi2SetDebugLogging) X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment) \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset) \
    X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) \
    X(fmi2SetReal) X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2SetString) \
    X(fmi2GetFMUstate) X(fmi2SetFMUstate) X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) \
    X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate) X(fmi2GetDirectionalDerivative) \
    X(fmi2SetRealInputDerivatives) X(fmi2GetRealOutputDerivatives) X(fmi2DoStep) X(fmi2CancelStep) \
    X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) X(fmi2GetBooleanStatus) \
    X(fmi2GetStringStatus)

static struct {
#define X(name) void *name;
    FMI2_FUNCTIONS(X)
#undef X
} inner;

/* The inner binary is loaded at the first fmi2Instantiate and unloaded when its last instance is
 * freed, exactly the lifetime it has when a host loads and unloads pythonfmu's binary itself
 * (keeping it loaded until process exit was seen to corrupt the heap at exit, intermittently). */
static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;
static void *inner_handle;
static int live_instances;
static char load_error[8192];
static char resources_dir[4096];   /* of the first instantiation: where ldevsim_python.txt is */
static int python_ready;

typedef struct {
    fmi2Component c;               /* the inner instance */
    fmi2CallbackFunctions host;    /* the host's callbacks */
    fmi2CallbackFunctions mine;    /* given to the inner binary: our logger */
    char *name;                    /* the instance name (as the inner binary has it) */
    int host_logging;
    int dead;                      /* the inner binary returned fmi2Fatal */
    fmi2Status logged;             /* worst status logged during the current call */
    /* the fast path (all NULL without one); Python objects, strong references */
    void *slave;                   /* the Python slave (fmus/runtime.py) */
    void *values;                  /* its unit's values list, indexed by value reference */
    void *unit;                    /* the unit: its 'state' */
    void *state_name;              /* the interned string "state" */
    void *do_step;                 /* the slave's bound do_step */
    void *queue;                   /* the slave's log queue (pythonfmu's _get_log_queue()) */
    unsigned char *flags;          /* per value reference: FAST_REAL | FAST_REAL_INPUT */
    size_t n_flags;
    double last_time;              /* fmi2LastSuccessfulTime, kept here while the shim steps */
    int step_discarded;            /* fmi2Terminated: a step returned fmi2Discard */
} Shim;

/* ------------------------------------------------------------------ the Python C API (by dlsym)
 * The shim is not linked against libpython and is built without its headers: the few functions
 * of the fast path are looked up in the process once Python is known to be there, with the
 * prototypes of the C API (PyObject * as void *, Py_ssize_t as ssize_t, PyGILState_STATE as int).
 * A missing one means no fast path: every call is then forwarded. */
#define PY_FUNCTIONS(X) \
    X(int, PyGILState_Ensure, (void)) \
    X(void, PyGILState_Release, (int)) \
    X(void *, PyImport_GetModuleDict, (void)) \
    X(void *, PyDict_GetItemString, (void *, const char *)) \
    X(void *, PyDict_GetItem, (void *, void *)) \
    X(int, PyDict_DelItem, (void *, void *)) \
    X(unsigned long, PyThread_get_thread_ident, (void)) \
    X(void *, PyLong_FromUnsignedLong, (unsigned long)) \
    X(long, PyLong_AsLong, (void *)) \
    X(void *, PyObject_GetAttrString, (void *, const char *)) \
    X(void *, PyObject_GetAttr, (void *, void *)) \
    X(void *, PyObject_CallObject, (void *, void *)) \
    X(void *, PyObject_CallMethod, (void *, const char *, const char *, ...)) \
    X(void *, PyObject_CallFunction, (void *, const char *, ...)) \
    X(int, PyObject_IsTrue, (void *)) \
    X(void *, PyObject_Repr, (void *)) \
    X(ssize_t, PyTuple_Size, (void *)) \
    X(void *, PyTuple_GetItem, (void *, ssize_t)) \
    X(ssize_t, PyList_Size, (void *)) \
    X(void *, PyList_GetItem, (void *, ssize_t)) \
    X(int, PyList_SetItem, (void *, ssize_t, void *)) \
    X(int, PyList_SetSlice, (void *, ssize_t, ssize_t, void *)) \
    X(int, PyBytes_AsStringAndSize, (void *, char **, ssize_t *)) \
    X(char *, PyBytes_AsString, (void *)) \
    X(double, PyFloat_AsDouble, (void *)) \
    X(void *, PyFloat_FromDouble, (double)) \
    X(void *, PyUnicode_AsEncodedString, (void *, const char *, const char *)) \
    X(void *, PyUnicode_InternFromString, (const char *)) \
    X(void *, PyErr_Occurred, (void)) \
    X(void, PyErr_Clear, (void)) \
    X(void, PyErr_Fetch, (void **, void **, void **)) \
    X(void, Py_IncRef, (void *)) \
    X(void, Py_DecRef, (void *))

static struct {
#define X(ret, name, args) ret (*name) args;
    PY_FUNCTIONS(X)
#undef X
    void *(*PyObject_Vectorcall)(void *, void *const *, size_t, void *);   /* optional (3.9+) */
    void *None;                                                            /* &_Py_NoneStruct */
} py;
static int py_api;                 /* 1: resolved, -1: incomplete (no fast path), 0: not yet */

#define FAST_REAL 1                /* the flag bits of fmus/runtime.py's shim_fast_path */
#define FAST_REAL_INPUT 2
#define FAST_PROTOCOL 1
#define STATE_INITIALIZING 2       /* master.unit's lifecycle states */
#define STATE_STEPPING 3
#define VECTORCALL_ARGUMENTS_OFFSET ((size_t)1 << (8 * sizeof(size_t) - 1))

/* with load_lock held, Python initialised: resolve the C API once */
static void resolve_python_api(void) {
    if (py_api) return;
    py_api = 1;
#define X(ret, name, args) \
    if (!(py.name = (ret (*) args)dlsym(RTLD_DEFAULT, #name))) py_api = -1;
    PY_FUNCTIONS(X)
#undef X
    py.PyObject_Vectorcall = (void *(*)(void *, void *const *, size_t, void *))dlsym(RTLD_DEFAULT, "PyObject_Vectorcall");
    if (!(py.None = dlsym(RTLD_DEFAULT, "_Py_NoneStruct"))) py_api = -1;
}

static void read_line(FILE *f, char *out, size_t n) {
    out[0] = 0;
    if (f && fgets(out, (int)n, f)) out[strcspn(out, "\r\n")] = 0;
}

/* Python present in the process?  If not, open and initialise the recorded libpython. */
static int ensure_python(void) {
    int (*is_init)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    char lib[4096], prog[4096], path[4200];
    if (!is_init) {
        snprintf(path, sizeof path, "%s/ldevsim_python.txt", resources_dir);
        FILE *f = fopen(path, "r");
        read_line(f, lib, sizeof lib);
        read_line(f, prog, sizeof prog);
        if (f) fclose(f);
        if (getenv("LDEVSIM_FMU_LIBPYTHON")) snprintf(lib, sizeof lib, "%s", getenv("LDEVSIM_FMU_LIBPYTHON"));
        if (getenv("LDEVSIM_FMU_PYTHON")) snprintf(prog, sizeof prog, "%s", getenv("LDEVSIM_FMU_PYTHON"));
        if (!lib[0]) {
            snprintf(load_error, sizeof load_error, "no Python in the process and no libpython recorded in %s", path);
            return 0;
        }
        if (!dlopen(lib, RTLD_NOW | RTLD_GLOBAL)) {
            snprintf(load_error, sizeof load_error, "cannot load %s: %s", lib, dlerror());
            return 0;
        }
        is_init = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
        if (!is_init) {
            snprintf(load_error, sizeof load_error, "%s has no Py_IsInitialized", lib);
            return 0;
        }
        if (!is_init()) {
            wchar_t *(*decode)(const char *, size_t *) = (wchar_t *(*)(const char *, size_t *))dlsym(RTLD_DEFAULT, "Py_DecodeLocale");
            void (*set_name)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(RTLD_DEFAULT, "Py_SetProgramName");
            void (*init)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "Py_InitializeEx");
            void *(*save)(void) = (void *(*)(void))dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
            if (!decode || !set_name || !init || !save) {
                snprintf(load_error, sizeof load_error, "%s lacks the embedding API", lib);
                return 0;
            }
            if (prog[0]) {
                wchar_t *w = decode(prog, NULL);   /* kept: Python keeps a pointer to it */
                if (w) set_name(w);
            }
            init(0);                               /* no signal handlers: the host owns them */
            save();                                /* release the GIL: calls take it per call */
        }
    } else if (!is_init()) {
        void (*init)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "Py_InitializeEx");
        void *(*save)(void) = (void *(*)(void))dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
        if (!init || !save) {
            snprintf(load_error, sizeof load_error, "Python in the process lacks the embedding API");
            return 0;
        }
        init(0);
        save();
    }
    return 1;
}

/* with load_lock held: load the inner binary (load_error says why not) */
static void load(void) {
    Dl_info info;
    char path[4096];
    load_error[0] = 0;
    if (!dladdr((void *)&load, &info) || !info.dli_fname) {
        snprintf(load_error, sizeof load_error, "cannot locate the shim library");
        return;
    }
    snprintf(path, sizeof path, "%s", info.dli_fname);
    char *dot = strrchr(path, '.');
    if (!dot || strcmp(dot, ".so") != 0) {
        snprintf(load_error, sizeof load_error, "unexpected shim file name %s", path);
        return;
    }
    snprintf(dot, sizeof path - (size_t)(dot - path), ".pythonfmu.so");
    if (!python_ready) {
        if (!ensure_python()) return;
        python_ready = 1;
    }
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!h) {
        snprintf(load_error, sizeof load_error, "cannot load %s: %s", path, dlerror());
        return;
    }
#define X(name) \
    if (!(inner.name = dlsym(h, #name))) { \
        snprintf(load_error, sizeof load_error, "%s lacks %s", path, #name); \
        dlclose(h); \
        memset(&inner, 0, sizeof inner); \
        return; \
    }
    FMI2_FUNCTIONS(X)
#undef X
    inner_handle = h;
    resolve_python_api();
}

/* with load_lock held: one instance fewer; unload the inner binary after the last one */
static void release(void) {
    if (--live_instances == 0 && inner_handle) {
        dlclose(inner_handle);
        inner_handle = NULL;
        memset(&inner, 0, sizeof inner);
    }
}

/* The logger given to the inner binary: remember errors, forward to the host.  pythonfmu passes
 * its messages (Python text) as the format argument without further arguments; they are forwarded
 * as the format with every '%' doubled, so that a host that formats shows the text as is, and a
 * host that takes the format unformatted still gets the message. */
static void shim_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                        fmi2String message, ...) {
    Shim *s = (Shim *)env;
    char buf[8192];
    size_t n = 0;
    if (!s) return;
    if (status > s->logged && status != fmi2Pending) s->logged = status;
    if (!s->host.logger || (status == fmi2OK && !s->host_logging)) return;
    for (const char *p = message ? message : ""; *p && n + 2 < sizeof buf; p++) {
        if (*p == '%') buf[n++] = '%';
        buf[n++] = *p;
    }
    buf[n] = 0;
    s->host.logger(s->host.componentEnvironment, name ? name : s->name, status, category ? category : "", buf);
}

static void host_log(fmi2String name, const fmi2CallbackFunctions *f, fmi2Status st, const char *msg) {
    char buf[8192];
    size_t n = 0;
    if (!f || !f->logger) return;
    for (const char *p = msg; *p && n + 2 < sizeof buf; p++) {   /* '%' doubled, as in shim_logger */
        if (*p == '%') buf[n++] = '%';
        buf[n++] = *p;
    }
    buf[n] = 0;
    f->logger(f->componentEnvironment, name ? name : "", st, "logStatusError", buf);
}

/* ---------------------------------------------------------------------------------- forwarding */
#define S ((Shim *)c)
#define DEAD_CHECK(fname) \
    if (!c) return fmi2Error; \
    if (S->dead) { \
        host_log(S->name, &S->host, fmi2Error, fname ": the instance is unusable after a fatal error"); \
        return fmi2Error; \
    } \
    S->logged = fmi2OK;

static fmi2Status finish(Shim *s, fmi2Status st) {
    if (st == fmi2Fatal) {
        s->dead = 1;
        return fmi2Fatal;
    }
    if (s->logged >= fmi2Error && st < fmi2Error) return fmi2Error;
    if (s->logged == fmi2Warning && st == fmi2OK) return fmi2Warning;
    return st;
}

#define FORWARD(fname, type, ...) \
    DEAD_CHECK(#fname) \
    return finish(S, ((type)inner.fname)(S->c, ##__VA_ARGS__));

/* ------------------------------------------------------------------------------- the fast path
 * Every function here runs with the GIL held (PyGILState_Ensure/Release around it). */

/* The slave that the Python constructor which just ran on this thread left in
 * sys.modules['_ldevsim_fmu_bridge'].pending (a new reference), or NULL; the entry is removed. */
static void *take_pending(void) {
    void *bridge = py.PyDict_GetItemString(py.PyImport_GetModuleDict(), "_ldevsim_fmu_bridge");
    void *slave = NULL;
    if (bridge) {
        void *pending = py.PyObject_GetAttrString(bridge, "pending");
        void *key = pending ? py.PyLong_FromUnsignedLong(py.PyThread_get_thread_ident()) : NULL;
        void *ref = key ? py.PyDict_GetItem(pending, key) : NULL;        /* borrowed */
        if (ref) {
            py.Py_IncRef(ref);
            if (py.PyDict_DelItem(pending, key) < 0) py.PyErr_Clear();
            slave = py.PyObject_CallObject(ref, NULL);                  /* the weak reference's target */
            py.Py_DecRef(ref);
            if (slave == py.None) {
                py.Py_DecRef(slave);
                slave = NULL;
            }
        }
        if (key) py.Py_DecRef(key);
        if (pending) py.Py_DecRef(pending);
    }
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    return slave;
}

static void drop_fast_path(Shim *s) {
    void **refs[] = {&s->slave, &s->values, &s->unit, &s->state_name, &s->do_step, &s->queue};
    for (size_t i = 0; i < sizeof refs / sizeof refs[0]; i++) {
        if (*refs[i]) py.Py_DecRef(*refs[i]);
        *refs[i] = NULL;
    }
    free(s->flags);
    s->flags = NULL;
    s->n_flags = 0;
}

/* Take the slave (a new reference, or NULL) for the fast path if it offers one (its attribute
 * shim_fast_path = (1, values, unit, flags), see fmus/runtime.py); otherwise drop it. */
static void attach(Shim *s, void *slave) {
    void *t = slave ? py.PyObject_GetAttrString(slave, "shim_fast_path") : NULL;
    char *flags;
    ssize_t n;
    if (t && py.PyTuple_Size(t) == 4 && py.PyLong_AsLong(py.PyTuple_GetItem(t, 0)) == FAST_PROTOCOL
        && py.PyBytes_AsStringAndSize(py.PyTuple_GetItem(t, 3), &flags, &n) == 0
        && py.PyList_Size(py.PyTuple_GetItem(t, 1)) == n && (s->flags = (unsigned char *)malloc(n ? (size_t)n : 1))) {
        memcpy(s->flags, flags, (size_t)n);
        s->n_flags = (size_t)n;
        s->values = py.PyTuple_GetItem(t, 1);
        py.Py_IncRef(s->values);
        s->unit = py.PyTuple_GetItem(t, 2);
        py.Py_IncRef(s->unit);
        s->state_name = py.PyUnicode_InternFromString("state");
        s->queue = py.PyObject_CallMethod(slave, "_get_log_queue", NULL);
        s->do_step = py.PyObject_GetAttrString(slave, "do_step");
        s->slave = slave;
        slave = NULL;
        if (!s->state_name || !s->queue || py.PyList_Size(s->queue) < 0 || !s->do_step) drop_fast_path(s);
    }
    if (t) py.Py_DecRef(t);
    if (slave) py.Py_DecRef(slave);
    if (py.PyErr_Occurred()) py.PyErr_Clear();
}

/* the unit's lifecycle state (-1 if unreadable) */
static long unit_state(Shim *s) {
    void *st = py.PyObject_GetAttr(s->unit, s->state_name);
    long v = -1;
    if (st) {
        v = py.PyLong_AsLong(st);
        py.Py_DecRef(st);
    }
    if (v == -1 && py.PyErr_Occurred()) py.PyErr_Clear();
    return v;
}

/* fmi2GetReal as the inline fast path of UnitSlave.get_real: the unit stepping, every value
 * reference a Real; and the log queue empty (pythonfmu's wrapper would pass its messages on now).
 * Returns 1 when done, 0 when the call is to be forwarded. */
static int fast_get_real(Shim *s, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    for (size_t i = 0; i < n; i++)
        if (vr[i] >= s->n_flags || !(s->flags[vr[i]] & FAST_REAL)) return 0;
    int ok = 0, gil = py.PyGILState_Ensure();
    if (unit_state(s) == STATE_STEPPING && py.PyList_Size(s->queue) == 0) {
        ok = 1;
        for (size_t i = 0; i < n; i++) {
            void *x = py.PyList_GetItem(s->values, (ssize_t)vr[i]);     /* borrowed */
            double d = x ? py.PyFloat_AsDouble(x) : -1.0;
            if (d == -1.0 && py.PyErr_Occurred()) {                     /* not a number: forward */
                py.PyErr_Clear();
                ok = 0;
                break;
            }
            value[i] = d;
        }
    }
    py.PyGILState_Release(gil);
    return ok;
}

/* fmi2SetReal as the inline fast path of UnitSlave.set_real: the unit stepping or initialising,
 * every value reference a Real input; the values go into the list as Python floats. */
static int fast_set_real(Shim *s, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    for (size_t i = 0; i < n; i++)
        if (vr[i] >= s->n_flags || (s->flags[vr[i]] & (FAST_REAL | FAST_REAL_INPUT)) != (FAST_REAL | FAST_REAL_INPUT))
            return 0;
    int ok = 0, gil = py.PyGILState_Ensure();
    long state = unit_state(s);
    if ((state == STATE_STEPPING || state == STATE_INITIALIZING) && py.PyList_Size(s->queue) == 0) {
        ok = 1;
        for (size_t i = 0; i < n; i++) {
            void *x = py.PyFloat_FromDouble(value[i]);
            if (!x || py.PyList_SetItem(s->values, (ssize_t)vr[i], x) < 0) {   /* steals x */
                py.PyErr_Clear();
                ok = 0;                /* forwarded whole: the items set so far are set again */
                break;
            }
        }
    }
    py.PyGILState_Release(gil);
    return ok;
}

/* UTF-8 of a str (a new bytes reference, NULL for None or on failure) */
static void *utf8(void *text) {
    if (!text || text == py.None) return NULL;
    void *b = py.PyUnicode_AsEncodedString(text, "utf-8", NULL);
    if (!b) {
        py.PyErr_Clear();
        b = py.PyUnicode_AsEncodedString(text, "utf-8", "backslashreplace");
        if (!b) py.PyErr_Clear();
    }
    return b;
}

/* The slave's log messages to shim_logger, and the queue emptied: what pythonfmu's
 * clearLogBuffer does after each call it handles (the message's status, its category or NULL
 * when empty, its text in UTF-8, the instance name). */
static void drain_log(Shim *s) {
    ssize_t n = py.PyList_Size(s->queue);
    for (ssize_t i = 0; i < n; i++) {
        void *m = py.PyList_GetItem(s->queue, i);                      /* borrowed */
        void *text = m ? py.PyObject_GetAttrString(m, "msg") : NULL;
        void *category = m ? py.PyObject_GetAttrString(m, "category") : NULL;
        void *status = m ? py.PyObject_GetAttrString(m, "status") : NULL;
        long st = status ? py.PyLong_AsLong(status) : (long)fmi2Error;
        void *tb = utf8(text), *cb = utf8(category);
        const char *ts = tb ? py.PyBytes_AsString(tb) : NULL, *cs = cb ? py.PyBytes_AsString(cb) : NULL;
        if (py.PyErr_Occurred()) py.PyErr_Clear();
        shim_logger(s, s->name, (fmi2Status)st, cs && *cs ? cs : NULL, ts ? ts : "");
        void *refs[] = {text, category, status, tb, cb};
        for (size_t k = 0; k < sizeof refs / sizeof refs[0]; k++)
            if (refs[k]) py.Py_DecRef(refs[k]);
    }
    if (n > 0 && py.PyList_SetSlice(s->queue, 0, n, NULL) < 0) py.PyErr_Clear();
    if (py.PyErr_Occurred()) py.PyErr_Clear();
}

/* fmi2DoStep as pythonfmu's: the slave's do_step(t, h), True -> fmi2OK, False -> fmi2Discard
 * (fmi2Error when it logged an error, see finish), its messages passed on in this call. */
static fmi2Status fast_do_step(Shim *s, fmi2Real t, fmi2Real h) {
    int gil = py.PyGILState_Ensure();
    void *args[3] = {NULL, py.PyFloat_FromDouble(t), py.PyFloat_FromDouble(h)};
    void *r = NULL;
    if (args[1] && args[2])
        r = py.PyObject_Vectorcall ? py.PyObject_Vectorcall(s->do_step, args + 1, 2 | VECTORCALL_ARGUMENTS_OFFSET, NULL)
                                   : py.PyObject_CallFunction(s->do_step, "dd", t, h);
    for (int i = 1; i < 3; i++)
        if (args[i]) py.Py_DecRef(args[i]);
    if (!r) {
        /* an exception left do_step (which catches every one): pythonfmu answers fmi2Fatal */
        void *type = NULL, *value = NULL, *tb = NULL;
        char msg[2048];
        py.PyErr_Fetch(&type, &value, &tb);
        void *repr = value ? py.PyObject_Repr(value) : NULL, *b = utf8(repr);
        snprintf(msg, sizeof msg, "Fatal py exception encountered: %s", b ? py.PyBytes_AsString(b) : "unknown error");
        void *refs[] = {type, value, tb, repr, b};
        for (size_t k = 0; k < sizeof refs / sizeof refs[0]; k++)
            if (refs[k]) py.Py_DecRef(refs[k]);
        if (py.PyErr_Occurred()) py.PyErr_Clear();
        drain_log(s);
        shim_logger(s, s->name, fmi2Fatal, NULL, msg);
        py.PyGILState_Release(gil);
        return finish(s, fmi2Fatal);
    }
    int ok = py.PyObject_IsTrue(r) != 0;      /* as pythonfmu's static_cast<bool> (-1 is true) */
    py.Py_DecRef(r);
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    drain_log(s);
    py.PyGILState_Release(gil);
    if (ok) {
        s->last_time = t + h;
        return finish(s, fmi2OK);
    }
    s->last_time = t;
    s->step_discarded = 1;
    return finish(s, fmi2Discard);
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                                     fmi2String resourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    if (!resources_dir[0] && resourceLocation) {
        const char *p = resourceLocation;
        if (strncmp(p, "file://", 7) == 0) p += 7;
        else if (strncmp(p, "file:", 5) == 0) p += 5;
        size_t n = 0;
        for (; *p && n + 1 < sizeof resources_dir; p++) {     /* percent-decode the URI path */
            unsigned v;
            if (p[0] == '%' && p[1] && p[2] && sscanf(p + 1, "%2x", &v) == 1) {
                resources_dir[n++] = (char)v;
                p += 2;
            } else {
                resources_dir[n++] = *p;
            }
        }
        resources_dir[n] = 0;
        while (n > 1 && resources_dir[n - 1] == '/') resources_dir[--n] = 0;
    }
    if (!functions) return NULL;
    pthread_mutex_lock(&load_lock);
    if (!inner_handle) load();
    if (!inner_handle) {
        host_log(instanceName, functions, fmi2Error, load_error);
        pthread_mutex_unlock(&load_lock);
        return NULL;
    }
    live_instances++;
    pthread_mutex_unlock(&load_lock);
    Shim *s = (Shim *)calloc(1, sizeof(Shim));
    if (s && !(s->name = strdup(instanceName ? instanceName : ""))) {
        free(s);
        s = NULL;
    }
    if (!s) {
        pthread_mutex_lock(&load_lock);
        release();
        pthread_mutex_unlock(&load_lock);
        return NULL;
    }
    s->host = *functions;
    s->mine = *functions;
    s->mine.logger = shim_logger;
    s->mine.componentEnvironment = s;
    s->host_logging = loggingOn;
    s->last_time = NAN;            /* until a step, as pythonfmu's */
    /* pythonfmu 0.7.0 segfaults on the short URI form file:/abs/path: always pass file:///abs/path */
    char uri[4200];
    const char *loc = resourceLocation;
    if (loc && strncmp(loc, "file:/", 6) == 0 && strncmp(loc, "file://", 7) != 0) {
        snprintf(uri, sizeof uri, "file://%s", loc + 5);
        loc = uri;
    }
    typedef fmi2Component (*F)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                               fmi2Boolean, fmi2Boolean);
    int gil;
    if (py_api > 0) {              /* drop what a constructor left on this thread for nobody */
        gil = py.PyGILState_Ensure();
        void *stale = take_pending();
        if (stale) py.Py_DecRef(stale);
        py.PyGILState_Release(gil);
    }
    s->c = ((F)inner.fmi2Instantiate)(instanceName, fmuType, guid, loc, &s->mine, visible, 1);
    if (s->c && py_api > 0) {      /* the slave just constructed, for the fast path */
        gil = py.PyGILState_Ensure();
        attach(s, take_pending());
        py.PyGILState_Release(gil);
    }
    if (!s->c) {
        free(s->name);
        free(s);
        pthread_mutex_lock(&load_lock);
        release();
        pthread_mutex_unlock(&load_lock);
        return NULL;
    }
    return s;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    if (S->dead) return;           /* pythonfmu would free its Python object a second time: leak it
                                      (and keep the inner binary loaded for good) */
    if (S->slave) {
        int gil = py.PyGILState_Ensure();
        drop_fast_path(S);
        py.PyGILState_Release(gil);
    }
    ((void (*)(fmi2Component))inner.fmi2FreeInstance)(S->c);
    free(S->name);
    free(S);
    pthread_mutex_lock(&load_lock);
    release();
    pthread_mutex_unlock(&load_lock);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String cats[]) {
    if (!c) return fmi2Error;
    S->host_logging = loggingOn;   /* the inner binary keeps logging everything to the shim */
    (void)n;
    (void)cats;
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                                      fmi2Boolean stopDef, fmi2Real stop) {
    typedef fmi2Status (*F)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
    FORWARD(fmi2SetupExperiment, F, tolDef, tol, start, stopDef, stop)
}

typedef fmi2Status (*F0)(fmi2Component);
EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { FORWARD(fmi2EnterInitializationMode, F0) }
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) { FORWARD(fmi2ExitInitializationMode, F0) }
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { FORWARD(fmi2Terminate, F0) }
/* pythonfmu's reset constructs a new slave: the fast path moves to it */
EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    DEAD_CHECK("fmi2Reset")
    int gil = 0, fast = py_api > 0;
    if (fast) {
        gil = py.PyGILState_Ensure();
        drop_fast_path(S);
        void *stale = take_pending();
        if (stale) py.Py_DecRef(stale);
        py.PyGILState_Release(gil);
    }
    fmi2Status st = finish(S, ((F0)inner.fmi2Reset)(S->c));
    if (fast && !S->dead) {
        gil = py.PyGILState_Ensure();
        attach(S, take_pending());
        py.PyGILState_Release(gil);
    }
    return st;
}
EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD(fmi2CancelStep, F0) }

#define GETSET(T, suffix) \
    EXPORT fmi2Status fmi2Get##suffix(fmi2Component c, const fmi2ValueReference vr[], size_t n, T value[]) { \
        typedef fmi2Status (*F)(fmi2Component, const fmi2ValueReference *, size_t, T *); \
        FORWARD(fmi2Get##suffix, F, vr, n, value) \
    } \
    EXPORT fmi2Status fmi2Set##suffix(fmi2Component c, const fmi2ValueReference vr[], size_t n, const T value[]) { \
        typedef fmi2Status (*F)(fmi2Component, const fmi2ValueReference *, size_t, const T *); \
        FORWARD(fmi2Set##suffix, F, vr, n, value) \
    }
/* fmi2GetReal, fmi2SetReal: the fast path when it applies, else forwarded */
EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    typedef fmi2Status (*F)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
    DEAD_CHECK("fmi2GetReal")
    if (S->values && fast_get_real(S, vr, n, value)) return fmi2OK;
    return finish(S, ((F)inner.fmi2GetReal)(S->c, vr, n, value));
}
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    typedef fmi2Status (*F)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Real *);
    DEAD_CHECK("fmi2SetReal")
    if (S->values && fast_set_real(S, vr, n, value)) return fmi2OK;
    return finish(S, ((F)inner.fmi2SetReal)(S->c, vr, n, value));
}
GETSET(fmi2Integer, Integer)
GETSET(fmi2Boolean, Boolean)
GETSET(fmi2String, String)

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    typedef fmi2Status (*F)(fmi2Component, fmi2FMUstate *);
    FORWARD(fmi2GetFMUstate, F, state)
}
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    typedef fmi2Status (*F)(fmi2Component, fmi2FMUstate);
    FORWARD(fmi2SetFMUstate, F, state)
}
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    typedef fmi2Status (*F)(fmi2Component, fmi2FMUstate *);
    FORWARD(fmi2FreeFMUstate, F, state)
}
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    typedef fmi2Status (*F)(fmi2Component, fmi2FMUstate, size_t *);
    FORWARD(fmi2SerializedFMUstateSize, F, state, size)
}
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    typedef fmi2Status (*F)(fmi2Component, fmi2FMUstate, fmi2Byte *, size_t);
    FORWARD(fmi2SerializeFMUstate, F, state, bytes, size)
}
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    typedef fmi2Status (*F)(fmi2Component, const fmi2Byte *, size_t, fmi2FMUstate *);
    FORWARD(fmi2DeSerializeFMUstate, F, bytes, size, state)
}
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                               const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                               fmi2Real dz[]) {
    typedef fmi2Status (*F)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2ValueReference *, size_t,
                            const fmi2Real *, fmi2Real *);
    FORWARD(fmi2GetDirectionalDerivative, F, u, nu, z, nz, dv, dz)
}
EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                              const fmi2Integer order[], const fmi2Real value[]) {
    typedef fmi2Status (*F)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Integer *, const fmi2Real *);
    FORWARD(fmi2SetRealInputDerivatives, F, vr, n, order, value)
}
EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                               const fmi2Integer order[], fmi2Real value[]) {
    typedef fmi2Status (*F)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Integer *, fmi2Real *);
    FORWARD(fmi2GetRealOutputDerivatives, F, vr, n, order, value)
}
/* with the fast path the shim steps the slave itself, and so answers fmi2LastSuccessfulTime and
 * fmi2Terminated itself, as pythonfmu's binary would */
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    typedef fmi2Status (*F)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
    DEAD_CHECK("fmi2DoStep")
    if (S->do_step) return fast_do_step(S, t, h);
    return finish(S, ((F)inner.fmi2DoStep)(S->c, t, h, noSetPrior));
}
EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    typedef fmi2Status (*F)(fmi2Component, fmi2StatusKind, fmi2Status *);
    FORWARD(fmi2GetStatus, F, s, value)
}
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    typedef fmi2Status (*F)(fmi2Component, fmi2StatusKind, fmi2Real *);
    DEAD_CHECK("fmi2GetRealStatus")
    if (S->do_step && s == fmi2LastSuccessfulTime && value) {
        *value = S->last_time;
        return fmi2OK;
    }
    return finish(S, ((F)inner.fmi2GetRealStatus)(S->c, s, value));
}
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    typedef fmi2Status (*F)(fmi2Component, fmi2StatusKind, fmi2Integer *);
    FORWARD(fmi2GetIntegerStatus, F, s, value)
}
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    typedef fmi2Status (*F)(fmi2Component, fmi2StatusKind, fmi2Boolean *);
    DEAD_CHECK("fmi2GetBooleanStatus")
    if (S->do_step && s == fmi2Terminated && value) {
        *value = S->step_discarded;
        return fmi2OK;
    }
    return finish(S, ((F)inner.fmi2GetBooleanStatus)(S->c, s, value));
}
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    typedef fmi2Status (*F)(fmi2Component, fmi2StatusKind, fmi2String *);
    FORWARD(fmi2GetStringStatus, F, s, value)
}
