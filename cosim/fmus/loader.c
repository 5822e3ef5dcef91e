/* The native loader of the project's FMUs: binaries/linux64/<id>.so.
 *
 * pythonfmu's library (moved beside this one as <id>_pythonfmu.so) has undefined CPython
 * symbols and no dependency on libpython: it loads only into a process that already has a
 * CPython, so a native FMI host (one with no Python in it, loading the FMU with
 * dlopen(RTLD_LOCAL)) fails with "undefined symbol: _Py_NoneStruct". This library exports
 * every FMI 2.0 function and forwards it to pythonfmu's, which it loads at the first
 * fmi2Instantiate, once a CPython is there:
 *
 * - if the process has an initialised CPython (FMPy, libcosimpy, any Python host), nothing
 *   more is loaded, once its version is checked. The process's CPython is found in the
 *   global scope (where FMPy's python executable, libcosimpy's, and a libpython LD_PRELOADed
 *   put it) or, if the host loaded a libpython3* with dlopen(RTLD_LOCAL), that one is made
 *   global: never a second interpreter beside one the process has;
 * - else the libpython named by $AERO2_FMU_LIBPYTHON, or the one of the CPython that built
 *   the FMU (resources/python_runtime.txt, written at build time), is loaded RTLD_GLOBAL
 *   (extension modules such as math and numpy resolve CPython's symbols from the global
 *   scope), checked to be CPython 3.<REQUIRED_MINOR> or newer, and initialised. A libpython
 *   that the process has but nobody initialised (LD_PRELOAD) is initialised the same way.
 *   Every FMU has its own copy of this library: an flock on the libpython's file makes one
 *   copy at a time look and initialise (see ensure_python).
 *
 * The interpreter this library initialises is never finalised (pythonfmu finalises only an
 * interpreter it initialised itself, which it never does here): it lives to the end of the
 * process, and CPython's own exit work (atexit functions) does not run.
 *
 * In a process whose CPython a loader initialised (a native host), pythonfmu's library is
 * loaded once and stays. At exit() it would free a block twice: exit's handlers run its
 * static destructors first, destroying its global interpreter guard (a std::shared_ptr),
 * and the library's fini hook then releases that same shared_ptr again (valgrind: an
 * invalid read in pythonfmu's finalizePythonInterpreter). With scipy loaded, libgfortran's
 * exit code then aborted the host ("free(): corrupted unsorted chunks"), in 10 of 10 runs
 * of LQR.fmu. So at exit this library runs pythonfmu's fini functions first, in the order
 * dlclose would (the hook, which empties the shared_ptr, then the destructors): what exit
 * runs of them afterwards finds nothing left to free (checked on pythonfmu 0.7's library,
 * which the project pins: its hook and crtstuff's destructor runner both tolerate a second
 * call). In a Python host nothing is pinned: pythonfmu's library is unloaded with this one,
 * as it was when it was the FMU's binary (FMPy unloads each FMU's copy it frees).
 *
 * A failure is one line through the host's logger (fmi2Error, category logStatusError; on
 * stderr when the host gave no logger, which is refused as pythonfmu would crash on it) and
 * fmi2Instantiate returns NULL; what pythonfmu's library crashes on (a NULL instance or
 * argument, no slavemodule.txt in the resources) is refused before it; no call here ever
 * crashes the host for want of a library or a symbol. fmi2Instantiate also refuses
 * (pythonfmu 0.7 reads neither) an fmuType other than fmi2CoSimulation and an fmuGUID other
 * than the model description's, which the build copies to resources/guid.txt. Linux (glibc)
 * only: dladdr finds this library's own path.
 *
 * A host that breaks FMI 2.0's rules gets fmi2Error and one line where pythonfmu's library
 * crashed, aborted or hung it, as far as that is cheap to check (see "hosts that break FMI's
 * rules" and "FMU states"): a pointer that is not a live instance of this library's, a call
 * of an instance while another call of it is in progress (refused, not made to wait), NULL
 * arrays, strings that are not UTF-8, FMU states the instance did not hand out, and a
 * communication step that is not finite, is negative or is longer than MAX_STEP, 1000 s
 * (the slaves take fixed internal steps: fmi2DoStep(t, 1e6) took about an hour).
 *
 * fmi2SetReal and fmi2GetReal call the project's slaves' set_real and get_real directly,
 * not through pythonfmu's wrapper, once a slave has offered itself (see "the step loop's
 * calls" below); every other call is pythonfmu's.
 *
 * The FMI types are declared here from the FMI 2.0 standard (fmi2TypesPlatform.h,
 * fmi2FunctionTypes.h); CPython is reached only through dlsym, so no Python headers are
 * needed and any CPython >= 3.<REQUIRED_MINOR> can be loaded.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <link.h>
#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <unistd.h>

#ifndef REQUIRED_MINOR
#error "compile with -DREQUIRED_MINOR=<the oldest CPython 3 minor version the FMUs run on>"
#endif

#define EXPORT __attribute__((visibility("default")))
#define LIBPYTHON_VARIABLE "AERO2_FMU_LIBPYTHON"
#define RECORD_NAME "python_runtime.txt"
#define GUID_NAME "guid.txt"  /* in the resources: the FMU's GUID */
#define MARK_VARIABLE "AERO2_FMU_LOADER_PYTHON"  /* the pid whose CPython a loader initialised */
#define MESSAGE_SIZE 2048
#define ORIGIN_SIZE (PATH_MAX + 128)
#define STRING(x) #x
#define VALUE(x) STRING(x)
#define REQUIRED "3." VALUE(REQUIRED_MINOR)

/* --- FMI 2.0 types -------------------------------------------------------------------- */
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
typedef enum {
    fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated
} fmi2StatusKind;
typedef struct {
    void (*logger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

/* Every FMI 2.0 call that takes an instance and returns a status: (name, parameters,
 * arguments, refused), `refused` being what checks the arguments before pythonfmu sees them
 * (see "hosts that break FMI's rules"). fmi2Instantiate, fmi2FreeInstance,
 * fmi2SetDebugLogging, fmi2GetTypesPlatform and fmi2GetVersion are written out below, and so
 * are the calls of FORWARDED_OWN (see "the step loop's calls" and "FMU states"). */
#define FORWARDED(X) FORWARDED_PLAIN(X) FORWARDED_OWN(X)
#define FORWARDED_OWN(X) \
    X(fmi2Reset, (fmi2Component c), (c), 0) \
    X(fmi2GetReal, \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), \
      (c, vr, n, v), 0) \
    X(fmi2SetReal, \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), \
      (c, vr, n, v), 0) \
    X(fmi2DoStep, \
      (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean discard_before), \
      (c, t, h, discard_before), 0) \
    X(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s), 0) \
    X(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s), 0) \
    X(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s), 0) \
    X(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *size), \
      (c, s, size), 0) \
    X(fmi2SerializeFMUstate, \
      (fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size), \
      (c, s, bytes, size), 0) \
    X(fmi2DeSerializeFMUstate, \
      (fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s), \
      (c, bytes, size, s), 0)
#define FORWARDED_PLAIN(X) \
    X(fmi2SetupExperiment, \
      (fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real t0, \
       fmi2Boolean stop_defined, fmi2Real stop), \
      (c, tol_defined, tol, t0, stop_defined, stop), 0) \
    X(fmi2EnterInitializationMode, (fmi2Component c), (c), 0) \
    X(fmi2ExitInitializationMode, (fmi2Component c), (c), 0) \
    X(fmi2Terminate, (fmi2Component c), (c), 0) \
    X(fmi2GetInteger, \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), \
      (c, vr, n, v), no_values(inst, "fmi2GetInteger", vr, n, v)) \
    X(fmi2GetBoolean, \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), \
      (c, vr, n, v), no_values(inst, "fmi2GetBoolean", vr, n, v)) \
    X(fmi2GetString, \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), \
      (c, vr, n, v), no_values(inst, "fmi2GetString", vr, n, v)) \
    X(fmi2SetInteger, \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]), \
      (c, vr, n, v), no_values(inst, "fmi2SetInteger", vr, n, v)) \
    X(fmi2SetBoolean, \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]), \
      (c, vr, n, v), no_values(inst, "fmi2SetBoolean", vr, n, v)) \
    X(fmi2SetString, \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]), \
      (c, vr, n, v), no_values(inst, "fmi2SetString", vr, n, v) || not_text(inst, vr, n, v)) \
    X(fmi2GetDirectionalDerivative, \
      (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[], \
       size_t nz, const fmi2Real du[], fmi2Real dz[]), \
      (c, u, nu, z, nz, du, dz), 0) \
    X(fmi2SetRealInputDerivatives, \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], \
       const fmi2Real v[]), \
      (c, vr, n, order, v), 0) \
    X(fmi2GetRealOutputDerivatives, \
      (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], \
       fmi2Real v[]), \
      (c, vr, n, order, v), 0) \
    X(fmi2CancelStep, (fmi2Component c), (c), 0) \
    X(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (c, k, v), \
      no_pointer(inst, "fmi2GetStatus", v)) \
    X(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (c, k, v), \
      no_pointer(inst, "fmi2GetRealStatus", v)) \
    X(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), \
      (c, k, v), no_pointer(inst, "fmi2GetIntegerStatus", v)) \
    X(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), \
      (c, k, v), no_pointer(inst, "fmi2GetBooleanStatus", v)) \
    X(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), \
      (c, k, v), no_pointer(inst, "fmi2GetStringStatus", v))

typedef fmi2Component (*instantiate_fn)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                        const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);

/* pythonfmu's library and its functions, set once by load_pythonfmu (under `lock`) before
 * the first instance exists; a call with no instance behind it gets fmi2Error. */
static void *pythonfmu_library;
static struct {
    instantiate_fn fmi2Instantiate;
    void (*fmi2FreeInstance)(fmi2Component);
#define POINTER(name, params, args, refused) fmi2Status (*name) params;
    FORWARDED(POINTER)
#undef POINTER
} real;

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static int python_ready;
static char init_failure[MESSAGE_SIZE];  /* a failed initialisation is not tried again */

/* --- CPython, through dlsym ----------------------------------------------------------- */

/* PyStatus as CPython 3.8 and later lay it out (cpython/initconfig.h). */
typedef struct {
    int type;
    const char *func;
    const char *err_msg;
    int exitcode;
} py_status;

/* Storage for a PyConfig, whose size and layout change between CPython versions (424 bytes
 * in 3.11, 448 in 3.13): it is only ever passed by address to CPython's own functions,
 * which fill and read it, so a buffer much larger than any version's struct will do. */
static union {
    max_align_t align;
    unsigned char bytes[16384];
} py_config;

struct python_api {
    int (*is_initialized)(void);
    void (*init_isolated_config)(void *);
    py_status (*set_bytes_argv)(void *, ptrdiff_t, char *const *);
    py_status (*initialize_from_config)(const void *);
    void (*clear_config)(void *);
    int (*status_exception)(py_status);
    void *(*import_module)(const char *);
    void (*decref)(void *);
    void (*clear_error)(void);
    void *(*save_thread)(void);
};

/* What the build recorded in resources/python_runtime.txt (empty strings if absent). */
struct record {
    char libpython[PATH_MAX];
    char executable[PATH_MAX];
    char version[64];
};

/* --- messages ------------------------------------------------------------------------- */

/* A message to the host's logger as its format with no arguments, as pythonfmu passes
 * them; hosts format it (C hosts, and FMPy's logger proxy), so each '%' is doubled. */
static void log_text(const fmi2CallbackFunctions *functions, fmi2String instance,
                     fmi2Status status, fmi2String category, const char *text)
{
    char escaped[2 * MESSAGE_SIZE];
    size_t n = 0;
    for (const char *p = text; *p != '\0' && n + 2 < sizeof escaped; p++) {
        if (*p == '%')
            escaped[n++] = '%';
        escaped[n++] = *p;
    }
    escaped[n] = '\0';
    functions->logger(functions->componentEnvironment, instance ? instance : "", status,
                      category, escaped);
}

static void report(const fmi2CallbackFunctions *functions, fmi2String instance, const char *message)
{
    if (functions != NULL && functions->logger != NULL)
        log_text(functions, instance, fmi2Error, "logStatusError", message);
    else
        fprintf(stderr, "%s: %s\n", instance ? instance : "", message);
}

/* The model identifier (this library's file name without ".so") and pythonfmu's library
 * beside it, from this library's own path. */
static int own_names(char *model, size_t model_size, char *pythonfmu, size_t pythonfmu_size,
                     char *problem)
{
    Dl_info info;
    if (dladdr((void *)&own_names, &info) == 0 || info.dli_fname == NULL) {
        snprintf(problem, MESSAGE_SIZE, "the FMU's loader cannot find its own file (dladdr)");
        return 0;
    }
    const char *base = strrchr(info.dli_fname, '/');
    base = base ? base + 1 : info.dli_fname;
    size_t dir_length = (size_t)(base - info.dli_fname);
    size_t stem_length = strlen(base);
    if (stem_length > 3 && strcmp(base + stem_length - 3, ".so") == 0)
        stem_length -= 3;
    if (stem_length >= model_size || dir_length + stem_length + 14 >= pythonfmu_size) {
        snprintf(problem, MESSAGE_SIZE, "%s: path too long", info.dli_fname);
        return 0;
    }
    snprintf(model, model_size, "%.*s", (int)stem_length, base);
    snprintf(pythonfmu, pythonfmu_size, "%.*s%s_pythonfmu.so", (int)dir_length, info.dli_fname,
             model);
    return 1;
}

/* --- the build's record --------------------------------------------------------------- */

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* fmuResourceLocation (file:///dir, file://localhost/dir or file:/dir, percent-encoded)
 * as a path; 0 if it is not a local file URI. */
static int uri_to_path(const char *uri, char *path, size_t size)
{
    if (uri == NULL || strncmp(uri, "file:", 5) != 0)
        return 0;
    uri += 5;
    if (strncmp(uri, "//localhost/", 12) == 0)
        uri += 11;
    else if (strncmp(uri, "///", 3) == 0)
        uri += 2;
    else if (uri[0] != '/' || uri[1] == '/')
        return 0;  /* file://host/...: not this machine's */
    size_t n = 0;
    for (; *uri != '\0'; uri++) {
        char c = *uri;
        if (c == '%' && hex_value(uri[1]) >= 0 && hex_value(uri[2]) >= 0) {
            c = (char)(hex_value(uri[1]) * 16 + hex_value(uri[2]));
            uri += 2;
        }
        if (n + 1 >= size)
            return 0;
        path[n++] = c;
    }
    path[n] = '\0';
    return 1;
}

static void copy_field(char *field, size_t size, const char *value)
{
    snprintf(field, size, "%.*s", (int)strcspn(value, "\r\n"), value);
}

/* Read resources/python_runtime.txt (lines "key=value"); on failure say why in `problem`.
 * Its buffers, as ensure_python's, are static (used under `lock`): off the host's stack. */
static int read_record(const char *resource_uri, struct record *rec, char *problem)
{
    static char dir[PATH_MAX], file[PATH_MAX + sizeof(RECORD_NAME) + 1], line[PATH_MAX + 32];
    if (!uri_to_path(resource_uri, dir, sizeof dir)) {
        snprintf(problem, MESSAGE_SIZE, "fmuResourceLocation %s is not a local file URI",
                 resource_uri ? resource_uri : "(null)");
        return 0;
    }
    size_t length = strlen(dir);
    snprintf(file, sizeof file, "%s%s" RECORD_NAME, dir,
             length && dir[length - 1] == '/' ? "" : "/");
    FILE *f = fopen(file, "r");
    if (f == NULL) {
        snprintf(problem, MESSAGE_SIZE, "%s cannot be read (%s)", file, strerror(errno));
        return 0;
    }
    while (fgets(line, sizeof line, f) != NULL) {
        if (strncmp(line, "libpython=", 10) == 0)
            copy_field(rec->libpython, sizeof rec->libpython, line + 10);
        else if (strncmp(line, "executable=", 11) == 0)
            copy_field(rec->executable, sizeof rec->executable, line + 11);
        else if (strncmp(line, "version=", 8) == 0)
            copy_field(rec->version, sizeof rec->version, line + 8);
    }
    fclose(f);
    if (rec->libpython[0] == '\0') {
        snprintf(problem, MESSAGE_SIZE, "the CPython %s that built the FMU (%s) has no shared "
                 "libpython", rec->version, rec->executable);
        return 0;
    }
    return 1;
}

/* --- finding and initialising CPython -------------------------------------------------- */

/* Take CPython's functions (besides Py_GetVersion) from `lib`; the name of the first one
 * missing, or NULL. */
static const char *resolve_python(void *lib, struct python_api *api)
{
    struct {
        const char *name;
        void **slot;
    } symbols[] = {
        {"Py_IsInitialized", (void **)&api->is_initialized},
        {"PyConfig_InitIsolatedConfig", (void **)&api->init_isolated_config},
        {"PyConfig_SetBytesArgv", (void **)&api->set_bytes_argv},
        {"Py_InitializeFromConfig", (void **)&api->initialize_from_config},
        {"PyConfig_Clear", (void **)&api->clear_config},
        {"PyStatus_Exception", (void **)&api->status_exception},
        {"PyImport_ImportModule", (void **)&api->import_module},
        {"Py_DecRef", (void **)&api->decref},
        {"PyErr_Clear", (void **)&api->clear_error},
        {"PyEval_SaveThread", (void **)&api->save_thread},
    };
    for (size_t i = 0; i < sizeof symbols / sizeof *symbols; i++)
        if ((*symbols[i].slot = dlsym(lib, symbols[i].name)) == NULL)
            return symbols[i].name;
    return NULL;
}

static void status_text(py_status status, char *text, size_t size)
{
    snprintf(text, size, "%s%s%s", status.func ? status.func : "", status.func ? ": " : "",
             status.err_msg ? status.err_msg : "no message");
}

/* Initialise CPython isolated (no PYTHON* variables, no user site, no signal handlers: the
 * host owns its signals; see below for SIGINT). With the executable of the interpreter that
 * built the FMU as argv[0], CPython finds its standard library and, through a venv's
 * pyvenv.cfg, the build environment's site-packages (numpy, scipy for LQR) as that
 * interpreter would; without one, it finds its library from where it was installed. */
static int initialise(struct python_api *api, const char *executable, char *problem)
{
    char status_message[MESSAGE_SIZE / 2];
    py_status status;
    struct sigaction host_sigint;
    sigaction(SIGINT, NULL, &host_sigint);
    api->init_isolated_config(&py_config);
    if (executable != NULL && executable[0] != '\0') {
        char *argv[] = {(char *)executable, NULL};
        status = api->set_bytes_argv(&py_config, 1, argv);
        if (api->status_exception(status)) {
            status_text(status, status_message, sizeof status_message);
            snprintf(problem, MESSAGE_SIZE, "configuring CPython failed: %s", status_message);
            api->clear_config(&py_config);
            return 0;
        }
    }
    status = api->initialize_from_config(&py_config);
    api->clear_config(&py_config);
    if (api->status_exception(status) || !api->is_initialized()) {
        status_text(status, status_message, sizeof status_message);
        snprintf(problem, MESSAGE_SIZE, "initialising CPython failed: %s", status_message);
        return 0;
    }
    /* CPython's signal module takes SIGINT when it is first imported (numpy and scipy import
     * it), if the host left SIGINT at its default: Ctrl-C then became an FMU error and the
     * host ran on. Import it now and give SIGINT back to the host; it is imported once. */
    void *module = api->import_module("_signal");
    if (module != NULL)
        api->decref(module);
    else
        api->clear_error();
    sigaction(SIGINT, &host_sigint, NULL);
    /* Release the GIL: pythonfmu takes it with PyGILState_Ensure around each call. The
     * main thread state is never restored, since the interpreter is never finalised. */
    (void)api->save_thread();
    return 1;
}

/* The libpython to use: the process's own if it has one (`present`, its Py_IsInitialized,
 * is not NULL), else $AERO2_FMU_LIBPYTHON, else the build's. Sets `path`, `origin` (where
 * the choice came from) and `advice` (what the user can do about a failure); on failure
 * says why in `problem`. */
static int choose_libpython(const char *model, int (*present)(void), const struct record *rec,
                            int recorded, const char *record_problem, char *path, char *origin,
                            const char **advice, char *problem)
{
    const char *chosen = getenv(LIBPYTHON_VARIABLE);
    *advice = "set " LIBPYTHON_VARIABLE " to the path of the libpython3.X.so of a CPython >= "
              REQUIRED;
    if (present != NULL) {
        Dl_info info;
        snprintf(path, PATH_MAX, "%s", dladdr(*(void **)&present, &info) && info.dli_fname
                 ? info.dli_fname : "libpython");
        snprintf(origin, ORIGIN_SIZE, "already in the process");
        *advice = "the host process loaded it: let it load a CPython >= " REQUIRED " or none";
    } else if (chosen != NULL && chosen[0] != '\0') {
        snprintf(path, PATH_MAX, "%s", chosen);
        snprintf(origin, ORIGIN_SIZE, "from " LIBPYTHON_VARIABLE);
    } else if (recorded) {
        snprintf(path, PATH_MAX, "%s", rec->libpython);
        snprintf(origin, ORIGIN_SIZE, "the CPython %s that built the FMU, %s", rec->version,
                 rec->executable);
    } else {
        snprintf(problem, MESSAGE_SIZE, "%s needs CPython >= " REQUIRED ": %s, and "
                 LIBPYTHON_VARIABLE " is not set: %s", model, record_problem, *advice);
        return 0;
    }
    return 1;
}

/* A libpython the host loaded RTLD_LOCAL (some embedders do) is invisible to dlsym's global
 * scope, and a second CPython would be loaded beside it: make the first libpython3* the
 * process has global instead (the process keeps it loaded; this reference is never
 * dropped). */
static int find_libpython(struct dl_phdr_info *info, size_t size, void *found)
{
    (void)size;
    const char *base = strrchr(info->dlpi_name, '/');
    base = base ? base + 1 : info->dlpi_name;
    if (strncmp(base, "libpython3", 10) != 0)
        return 0;
    snprintf(found, PATH_MAX, "%s", info->dlpi_name);
    return 1;
}

static void *global_python(const char *name)
{
    static char found[PATH_MAX];  /* under `lock` */
    void *symbol = dlsym(RTLD_DEFAULT, name);
    found[0] = '\0';
    if (symbol == NULL && dl_iterate_phdr(find_libpython, found) && found[0] != '\0'
        && dlopen(found, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL) != NULL)
        symbol = dlsym(RTLD_DEFAULT, name);
    return symbol;
}

/* `version` (Py_GetVersion's, "3.11.7 (main, ...)") is 3.REQUIRED_MINOR or newer. */
static int recent_enough(const char *version)
{
    int major = 0, minor = 0;
    return version != NULL && sscanf(version, "%d.%d", &major, &minor) == 2 && major == 3
        && minor >= REQUIRED_MINOR;
}

/* Whether a loader (this copy or another FMU's) initialised this process's CPython: a
 * native host, where pythonfmu's library must be finished at exit (see the top). */
static int python_by_a_loader(void)
{
    const char *mark = getenv(MARK_VARIABLE);
    return mark != NULL && atol(mark) == (long)getpid();  /* a child inherits a stale one */
}

/* ensure_python's work, under the process-wide lock (see there). */
static int ensure_python_locked(const char *model, const char *path, const char *origin,
                                const char *advice, const struct record *rec, int recorded,
                                char *problem)
{
    int (*present)(void);
    *(void **)&present = global_python("Py_IsInitialized");  /* again: under the lock now */
    const char *(*get_version)(void);
    const char *version;
    if (present != NULL && present()) {  /* a Python host, or another FMU's loader did it */
        *(void **)&get_version = dlsym(RTLD_DEFAULT, "Py_GetVersion");
        version = get_version != NULL ? get_version() : NULL;
        if (!recent_enough(version)) {
            snprintf(problem, MESSAGE_SIZE, "%s needs CPython >= " REQUIRED "; the host process's "
                     "CPython is %.*s: run the FMU in a CPython >= " REQUIRED, model,
                     version ? (int)strcspn(version, " ") : 7, version ? version : "unknown");
            return 0;
        }
        python_ready = 1;
        return 1;
    }
    void *lib = RTLD_DEFAULT;  /* a null pointer: not a failure */
    if (present == NULL && (lib = dlopen(path, RTLD_NOW | RTLD_GLOBAL)) == NULL) {
        snprintf(problem, MESSAGE_SIZE, "%s needs CPython >= " REQUIRED ": cannot load %s (%s): "
                 "%s; %s", model, path, origin, dlerror(), advice);
        return 0;
    }
    *(void **)&get_version = dlsym(lib, "Py_GetVersion");
    version = get_version != NULL ? get_version() : NULL;
    int version_length = version ? (int)strcspn(version, " ") : 0;
    struct python_api api;
    const char *missing;
    if (version == NULL) {
        snprintf(problem, MESSAGE_SIZE, "%s needs CPython >= " REQUIRED ": %s (%s) is not a "
                 "CPython library (no Py_GetVersion): %s", model, path, origin, advice);
    } else if (!recent_enough(version)) {
        snprintf(problem, MESSAGE_SIZE, "%s needs CPython >= " REQUIRED "; %s (%s) is %.*s: %s",
                 model, path, origin, version_length, version, advice);
    } else if ((missing = resolve_python(lib, &api)) != NULL) {
        snprintf(problem, MESSAGE_SIZE, "%s: %s (%s), CPython %.*s, has no %s: %s", model, path,
                 origin, version_length, version, missing, advice);
    } else if (api.is_initialized()) {  /* dlopen found the process's own, initialised copy */
        python_ready = 1;
        return 1;
    } else {
        /* The recorded executable belongs to the recorded libpython only (a symbolic link
         * to it is the same one). */
        static char real_path[PATH_MAX], real_recorded[PATH_MAX];
        int own = recorded && realpath(path, real_path) != NULL
            && realpath(rec->libpython, real_recorded) != NULL
            && strcmp(real_path, real_recorded) == 0;
        char cause[MESSAGE_SIZE], mark[32];
        if (initialise(&api, own ? rec->executable : NULL, cause)) {
            snprintf(mark, sizeof mark, "%ld", (long)getpid());
            setenv(MARK_VARIABLE, mark, 1);
            python_ready = 1;
            return 1;
        }
        snprintf(init_failure, sizeof init_failure, "%s: CPython %.*s, %s (%s): %s", model,
                 version_length, version, path, origin, cause);
        snprintf(problem, MESSAGE_SIZE, "%s", init_failure);
        return 0;  /* a half-initialised CPython stays loaded */
    }
    if (lib != RTLD_DEFAULT)
        dlclose(lib);  /* never initialised: the next fmi2Instantiate may try another */
    return 0;
}

/* Make sure the process has an initialised CPython >= 3.REQUIRED_MINOR (see the top).
 * Every FMU has its own copy of this library (dlopen(RTLD_LOCAL)), so `lock` is one FMU's:
 * two FMUs instantiated at once from two threads both initialised CPython and crashed the
 * host. An flock on the chosen libpython's file, taken through a descriptor of this copy's
 * own, excludes the other copies' threads too (and, for as long as an initialisation
 * takes, other processes initialising the same file, which is harmless). */
static int ensure_python(const char *model, const char *resource_uri, char *problem)
{
    if (python_ready)
        return 1;
    if (init_failure[0] != '\0') {
        snprintf(problem, MESSAGE_SIZE, "%s", init_failure);
        return 0;
    }
    int (*present)(void);
    *(void **)&present = global_python("Py_IsInitialized");
    static struct record rec;
    static char record_problem[MESSAGE_SIZE], path[PATH_MAX], origin[ORIGIN_SIZE];
    memset(&rec, 0, sizeof rec);
    const char *advice;
    int recorded = present == NULL && read_record(resource_uri, &rec, record_problem);
    if (!choose_libpython(model, present, &rec, recorded, record_problem, path, origin, &advice,
                          problem))
        return 0;
    int fd = open(path, O_RDONLY | O_CLOEXEC);  /* if it cannot, dlopen says why below */
    if (fd >= 0)
        while (flock(fd, LOCK_EX) != 0 && errno == EINTR) {}
    int ready = ensure_python_locked(model, path, origin, advice, &rec, recorded, problem);
    if (fd >= 0)
        close(fd);  /* and the lock with it */
    return ready;
}

/* At exit, before exit's handlers reach pythonfmu's static destructors (this one is
 * registered after that library was loaded, and exit runs the last registered first): run
 * the library's fini functions as dlclose would (see the top). Only in a process whose
 * CPython a loader initialised (a native host): this library is then pinned (RTLD_NODELETE)
 * when it registers this, so that it runs at exit only, never at a dlclose by the host
 * while the process goes on with pythonfmu's library still loaded. */
static void finish_pythonfmu(void)
{
    struct link_map *map;
    if (pythonfmu_library == NULL || dlinfo(pythonfmu_library, RTLD_DI_LINKMAP, &map) != 0)
        return;
    ElfW(Addr) array = 0;
    size_t size = 0;
    for (const ElfW(Dyn) *d = map->l_ld; d->d_tag != DT_NULL; d++) {
        if (d->d_tag == DT_FINI_ARRAY)
            array = d->d_un.d_ptr;
        else if (d->d_tag == DT_FINI_ARRAYSZ)
            size = d->d_un.d_val;
    }
    if (array == 0)
        return;
    void (*const *fini)(void) = (void (*const *)(void))(map->l_addr + array);
    for (size_t i = size / sizeof *fini; i-- > 0;)  /* last first, as glibc does */
        fini[i]();
}

/* Load pythonfmu's library and take every FMI function from it; `pin` it and this library to
 * the end of the process, to finish it at exit (a native host), or let it go with this one. */
static int pinned;

static int load_pythonfmu(const char *path, int pin, char *problem)
{
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        snprintf(problem, MESSAGE_SIZE, "cannot load %s: %s", path, dlerror());
        return 0;
    }
    const char *missing = NULL;
    if ((*(void **)&real.fmi2Instantiate = dlsym(lib, "fmi2Instantiate")) == NULL)
        missing = "fmi2Instantiate";
    if ((*(void **)&real.fmi2FreeInstance = dlsym(lib, "fmi2FreeInstance")) == NULL)
        missing = "fmi2FreeInstance";
#define RESOLVE(name, params, args, refused) \
    if ((*(void **)&real.name = dlsym(lib, #name)) == NULL) missing = #name;
    FORWARDED(RESOLVE)
#undef RESOLVE
    if (missing != NULL) {
        memset(&real, 0, sizeof real);
        snprintf(problem, MESSAGE_SIZE, "%s has no %s", path, missing);
        return 0;
    }
    Dl_info self;
    if (pin && (dladdr((void *)&finish_pythonfmu, &self) == 0
        || dlopen(self.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE) == NULL
        || atexit(finish_pythonfmu) != 0)) {
        memset(&real, 0, sizeof real);
        snprintf(problem, MESSAGE_SIZE, "cannot arrange the clean-up of %s at exit", path);
        return 0;
    }
    pythonfmu_library = lib;
    pinned = pin;
    return 1;
}

/* In a Python host the host's dlclose of this library (FMPy's, when an instance is freed)
 * takes pythonfmu's with it, as it did when pythonfmu's was the FMU's binary: its
 * destructor there only drops its interpreter guard, which finalises nothing it did not
 * initialise. At exit, glibc keeps every library loaded while destructors run, so this
 * dlclose does nothing then. */
__attribute__((destructor)) static void unload_pythonfmu(void)
{
    if (pythonfmu_library != NULL && !pinned)
        dlclose(pythonfmu_library);
}

/* --- the FMI functions ---------------------------------------------------------------- */

EXPORT const char *fmi2GetTypesPlatform(void)
{
    return "default";
}

EXPORT const char *fmi2GetVersion(void)
{
    return "2.0";
}

/* What pythonfmu's fmi2Instantiate would crash on (it dereferences them, and reads the
 * module's name from the resources folder), or would take though it is not this FMU's to
 * take (pythonfmu 0.7 reads neither fmuType nor fmuGUID), said in `problem`; 1 if none. */
static int acceptable(fmi2String instance_name, fmi2Type type, fmi2String guid,
                      fmi2String resource_uri, const fmi2CallbackFunctions *functions,
                      char *problem)
{
    static char dir[PATH_MAX], file[PATH_MAX + 32], expected[256];  /* under `lock` */
    const char *missing = functions == NULL ? "functions" : functions->logger == NULL
        ? "functions->logger" : instance_name == NULL ? "instanceName"
        : resource_uri == NULL ? "fmuResourceLocation" : NULL;
    if (missing != NULL) {
        snprintf(problem, MESSAGE_SIZE, "fmi2Instantiate: %s is NULL", missing);
        return 0;
    }
    if (type != fmi2CoSimulation) {
        snprintf(problem, MESSAGE_SIZE, "fmi2Instantiate: the FMU supports co-simulation only, "
                 "and fmuType is %s", type == fmi2ModelExchange ? "fmi2ModelExchange" : "unknown");
        return 0;
    }
    if (!uri_to_path(resource_uri, dir, sizeof dir)) {
        snprintf(problem, MESSAGE_SIZE, "fmuResourceLocation %s is not a local file URI",
                 resource_uri);
        return 0;
    }
    snprintf(file, sizeof file, "%s/slavemodule.txt", dir);
    if (access(file, R_OK) != 0) {
        snprintf(problem, MESSAGE_SIZE, "fmuResourceLocation %s is not the FMU's resources "
                 "folder: its slavemodule.txt cannot be read (%s)", resource_uri, strerror(errno));
        return 0;
    }
    /* The build copies modelDescription.xml's guid into the resources (cosim/fmus/native.py),
     * which is all of the FMU that a host is sure to give the path of. */
    snprintf(file, sizeof file, "%s/" GUID_NAME, dir);
    errno = 0;
    FILE *f = fopen(file, "r");
    int read = f != NULL && fgets(expected, sizeof expected, f) != NULL;
    if (f != NULL)
        fclose(f);
    if (!read) {
        snprintf(problem, MESSAGE_SIZE, "fmi2Instantiate: %s cannot be read (%s)", file,
                 errno ? strerror(errno) : "empty");
        return 0;
    }
    expected[strcspn(expected, "\r\n")] = '\0';
    if (guid == NULL || strcmp(guid, expected) != 0) {
        snprintf(problem, MESSAGE_SIZE, "fmi2Instantiate: fmuGUID %s%s%s is not this FMU's, %s "
                 "(its modelDescription.xml's guid)", guid ? "\"" : "", guid ? guid : "NULL",
                 guid ? "\"" : "", expected);
        return 0;
    }
    return 1;
}

/* A list of value references as C and as a Python list (a new reference), kept from one
 * call to the next: a master sets and gets the same ones at every step. */
struct vr_list {
    fmi2ValueReference *refs;
    size_t n;
    void *list;
};

/* --- honest statuses -------------------------------------------------------------------
 * pythonfmu answers fmi2OK for a call whose slave rejected a value or the call sequence:
 * the slave logs the error (fmi2Error, its message naming the variable and the rule) and
 * pythonfmu passes the message on but not the status. So the instance the host gets is this
 * library's: pythonfmu's instance, the host's callbacks, and the worst status the slave
 * logged during the call in progress, which that call returns when it is worse than
 * pythonfmu's own answer. pythonfmu passes messages on only with debug logging on, so it stays
 * on underneath; the host gets a message when it asked for debug logging or the message is a
 * warning or worse. After fmi2Fatal the instance takes no more calls (pythonfmu's crashed
 * the host then) and fmi2FreeInstance frees only this library's part of it. */
typedef struct instance {
    fmi2Component real;
    fmi2CallbackFunctions host, own;  /* own: the host's, with the logger relay() */
    fmi2Status logged;                /* the worst the slave logged in the call in progress */
    fmi2Boolean host_logging;         /* loggingOn, then fmi2SetDebugLogging's */
    int fatal;
    char name[256];                   /* for the loader's own messages about the instance */
    void *slave, *log_queue;          /* the Python slave and its log queue, or NULL */
    struct vr_list set_vrs, get_vrs;  /* the value references last set and got directly */
    struct instance *next;            /* in `live` */
    const char *busy;                 /* the call in progress, or NULL (under `registry`) */
    fmi2FMUstate *states;             /* pythonfmu's states handed out and not freed */
    size_t n_states, states_size;
} instance;

/* pythonfmu's logger calls, passed on with their status remembered for the call's answer.
 * pythonfmu 0.7 passes every message, a slave's or its own, as the format with no
 * arguments: the text as it is (a '%' in it is not a conversion), and its own messages with
 * no category, for which the status's is given (a C host may not take NULL). */
static void relay(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                  fmi2String category, fmi2String message, ...)
{
    static const char *const by_status[] = {"logAll", "logStatusWarning", "logStatusDiscard",
                                            "logStatusError", "logStatusFatal", "logAll"};
    instance *inst = env;
    if (status > inst->logged && status <= fmi2Fatal)
        inst->logged = status;
    if (category == NULL)
        category = status >= fmi2OK && status <= fmi2Pending ? by_status[status] : "logAll";
    if (inst->host_logging || status >= fmi2Warning)
        log_text(&inst->host, name, status, category, message != NULL ? message : "");
}

/* What a call that pythonfmu answered `status` returns: a slave's message is worse only up
 * to fmi2Error (fmi2Fatal is pythonfmu's own: its instance is gone, see after_fatal). */
static fmi2Status answer(instance *inst, fmi2Status status)
{
    if (status == fmi2Fatal)
        inst->fatal = 1;
    else if (inst->logged > status)
        status = inst->logged < fmi2Fatal ? inst->logged : fmi2Error;
    return status;
}

static fmi2Status after_fatal(instance *inst, const char *call)
{
    char message[MESSAGE_SIZE];
    snprintf(message, sizeof message, "%s refused: the instance returned fmi2Fatal before", call);
    log_text(&inst->host, inst->name, fmi2Error, "logStatusError", message);
    return fmi2Error;
}

/* --- hosts that break FMI's rules ------------------------------------------------------
 * Calls that break FMI 2.0's rules, and crashed or hung the host in pythonfmu's library, are
 * refused with fmi2Error and one line where that is cheap to check:
 * - only an instance this library returned and has not freed is taken (`live`): any other
 *   pointer (another FMU's instance, a freed one) is refused with a line on stderr, as it
 *   has no logger to say it through, and fmi2FreeInstance of one is ignored the same way;
 * - one call of an instance at a time, as FMI 2.0 requires of hosts: a call that arrives
 *   while another call of the same instance is in progress (from another thread, or from the
 *   host's logger within that call) is refused. It is not made to wait: a waiting thread
 *   may hold the GIL (the project's step loop calls through ctypes.PyDLL, with the GIL held)
 *   while the call in progress waits for the GIL inside pythonfmu, and both would wait for
 *   ever; a logger's call would wait for its own thread. A refusal waits for nothing;
 * - arrays that are NULL for nvr >= 1, a NULL status pointer, a string that is not UTF-8
 *   (pythonfmu's decoding of it ended the instance with fmi2Fatal), a step that is not finite,
 *   negative or longer than MAX_STEP, and FMU states this instance did not hand out (see
 *   "FMU states"). */

static pthread_mutex_t registry = PTHREAD_MUTEX_INITIALIZER;  /* `live` and every `busy` */
static instance *live;
static char model[NAME_MAX + 1];  /* the model identifier, set at the first fmi2Instantiate */

static void unknown(fmi2Component c, const char *call, const char *what)
{
    fprintf(stderr, "%s: %p is not an instance of %s (never returned by its fmi2Instantiate, or "
            "freed): %s\n", call, c, model[0] != '\0' ? model : "this FMU", what);
}

/* `c` as the live instance it is, taken by `call` until give_back; NULL, said why, if it
 * is none or another call has it. */
static instance *take(fmi2Component c, const char *call)
{
    if (c == NULL)
        return NULL;  /* fmi2Error with no message, as always */
    fmi2CallbackFunctions host;
    char name[sizeof ((instance *)NULL)->name];
    pthread_mutex_lock(&registry);
    instance *inst = live;
    while (inst != NULL && inst != c)
        inst = inst->next;
    const char *other = inst != NULL ? inst->busy : NULL;
    if (inst != NULL && other == NULL) {
        inst->busy = call;
    } else if (inst != NULL) {  /* copied: the instance may be freed once `registry` is let go */
        host = inst->host;
        memcpy(name, inst->name, sizeof name);
    }
    pthread_mutex_unlock(&registry);
    if (inst == NULL) {
        unknown(c, call, "refused");
        return NULL;
    }
    if (other != NULL) {
        char message[MESSAGE_SIZE];
        snprintf(message, sizeof message, "%s refused: %s of the same instance is in progress "
                 "(FMI 2.0 takes one call of an instance at a time)", call, other);
        log_text(&host, name, fmi2Error, "logStatusError", message);
        return NULL;
    }
    return inst;
}

static void give_back(instance *inst)
{
    pthread_mutex_lock(&registry);
    inst->busy = NULL;
    pthread_mutex_unlock(&registry);
}

static fmi2Status refuse(instance *inst, const char *format, ...)
{
    char message[MESSAGE_SIZE];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    log_text(&inst->host, inst->name, fmi2Error, "logStatusError", message);
    return fmi2Error;
}

/* The checks of FORWARDED: 1 (said why) to refuse the call. */
static int no_values(instance *inst, const char *call, const void *vr, size_t n, const void *v)
{
    if (n == 0 || (vr != NULL && v != NULL))
        return 0;
    refuse(inst, "%s refused: %s is NULL and nvr is %zu", call, vr == NULL ? "vr" : "value", n);
    return 1;
}

static int no_pointer(instance *inst, const char *call, const void *v)
{
    if (v != NULL)
        return 0;
    refuse(inst, "%s refused: value is NULL", call);
    return 1;
}

/* The offset of the first byte of `s` that CPython's strict UTF-8 decoder rejects (no
 * overlong forms, no surrogates, nothing beyond U+10FFFF), or SIZE_MAX if there is none. */
static size_t utf8_error(const unsigned char *s)
{
    size_t i = 0;
    while (s[i] != '\0') {
        unsigned char b = s[i], low = 0x80, high = 0xBF;
        size_t more;
        if (b < 0x80) {
            i++;
            continue;
        }
        if (b >= 0xC2 && b <= 0xDF)
            more = 1;
        else if (b == 0xE0)
            more = 2, low = 0xA0;
        else if (b == 0xED)
            more = 2, high = 0x9F;
        else if (b >= 0xE1 && b <= 0xEF)
            more = 2;
        else if (b == 0xF0)
            more = 3, low = 0x90;
        else if (b >= 0xF1 && b <= 0xF3)
            more = 3;
        else if (b == 0xF4)
            more = 3, high = 0x8F;
        else
            return i;
        if (s[i + 1] < low || s[i + 1] > high)  /* the terminator fails it too */
            return i;
        for (size_t k = 2; k <= more; k++)
            if ((s[i + k] & 0xC0) != 0x80)
                return i;
        i += more + 1;
    }
    return SIZE_MAX;
}

static int not_text(instance *inst, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
{
    for (size_t i = 0; i < n; i++) {
        if (v[i] == NULL) {
            refuse(inst, "fmi2SetString refused: the value of value reference %u is NULL", vr[i]);
            return 1;
        }
        size_t bad = utf8_error((const unsigned char *)v[i]);
        if (bad != SIZE_MAX) {
            refuse(inst, "fmi2SetString refused: the value of value reference %u is not UTF-8 "
                   "(byte %zu is 0x%02x)", vr[i], bad, (unsigned char)v[i][bad]);
            return 1;
        }
    }
    return 0;
}

/* --- the step loop's calls -------------------------------------------------------------
 * pythonfmu's fmi2SetReal and fmi2GetReal build each call's lists with one Py_BuildValue
 * per value reference and per value, call the slave's method by name, and build three new
 * strings for their log check (docs/performance.md, "Where a step goes"). For the project's
 * slaves this library calls set_real and get_real itself: a GuardedSlave offers itself
 * (aero2_loader_offer, through ctypes: fmu_slave/loader_link.py) while pythonfmu's
 * fmi2Instantiate or fmi2Reset constructs it, in the thread that constructs it, and the call
 * takes the offer. The value-reference list is kept as a Python list from one call to the
 * next. The slave's messages still reach the host through pythonfmu (an fmi2SetInteger of
 * no values passes its log queue on), so the statuses stay as above. Without an offer (the
 * CPython functions are not found), for a call of no values, or when CPython cannot build
 * the lists (out of memory), the call goes to pythonfmu. An exception out of the slave's
 * method (GuardedSlave raises none) ends the instance with fmi2Fatal, as pythonfmu's wrapper
 * did. fmi2DoStep stays pythonfmu's: it keeps the instance's last successful time and its
 * wish to terminate. */

static struct {
    int (*gil_ensure)(void);
    void (*gil_release)(int);
    void *(*list_new)(ptrdiff_t);
    int (*list_set_item)(void *, ptrdiff_t, void *);
    ptrdiff_t (*list_size)(void *);
    void *(*list_get_item)(void *, ptrdiff_t);
    void *(*float_from_double)(double);
    double (*float_as_double)(void *);
    void *(*long_from_unsigned_long)(unsigned long);
    void *(*call_method)(void *, void *, ...);
    void *(*intern)(const char *);
    void *(*get_attr)(void *, const char *);
    void *(*err_occurred)(void);
    void (*err_fetch)(void **, void **, void **);
    void *(*repr)(void *);
    const char *(*as_utf8)(void *);
    void (*err_clear)(void);
    void (*incref)(void *);
    void (*decref)(void *);
    void *set_real, *get_real;  /* the method names, interned */
} py;
static pthread_once_t py_once = PTHREAD_ONCE_INIT;
static int py_usable;
static __thread void *offered;  /* the slave offered in this thread: a new reference */

/* The process's CPython functions (global scope: see ensure_python), with the GIL held. */
static void resolve_direct(void)
{
    struct {
        const char *name;
        void **slot;
    } symbols[] = {
        {"PyGILState_Ensure", (void **)&py.gil_ensure},
        {"PyGILState_Release", (void **)&py.gil_release},
        {"PyList_New", (void **)&py.list_new},
        {"PyList_SetItem", (void **)&py.list_set_item},
        {"PyList_Size", (void **)&py.list_size},
        {"PyList_GetItem", (void **)&py.list_get_item},
        {"PyFloat_FromDouble", (void **)&py.float_from_double},
        {"PyFloat_AsDouble", (void **)&py.float_as_double},
        {"PyLong_FromUnsignedLong", (void **)&py.long_from_unsigned_long},
        {"PyObject_CallMethodObjArgs", (void **)&py.call_method},
        {"PyUnicode_InternFromString", (void **)&py.intern},
        {"PyObject_GetAttrString", (void **)&py.get_attr},
        {"PyErr_Occurred", (void **)&py.err_occurred},
        {"PyErr_Fetch", (void **)&py.err_fetch},
        {"PyObject_Repr", (void **)&py.repr},
        {"PyUnicode_AsUTF8", (void **)&py.as_utf8},
        {"PyErr_Clear", (void **)&py.err_clear},
        {"Py_IncRef", (void **)&py.incref},
        {"Py_DecRef", (void **)&py.decref},
    };
    for (size_t i = 0; i < sizeof symbols / sizeof *symbols; i++)
        if ((*symbols[i].slot = dlsym(RTLD_DEFAULT, symbols[i].name)) == NULL)
            return;
    py.set_real = py.intern("set_real");
    py.get_real = py.intern("get_real");
    if (py.set_real == NULL || py.get_real == NULL)
        py.err_clear();
    else
        py_usable = 1;
}

/* Called by a GuardedSlave's constructor, with the GIL held. */
EXPORT void aero2_loader_offer(void *slave)
{
    pthread_once(&py_once, resolve_direct);
    if (!py_usable)
        return;
    if (offered != NULL)
        py.decref(offered);
    py.incref(slave);
    offered = slave;
}

/* Forget an offer that no construction of this thread's took (none is pending normally). */
static void drop_offer(void)
{
    if (offered == NULL)
        return;
    int gil = py.gil_ensure();
    py.decref(offered);
    offered = NULL;
    py.gil_release(gil);
}

static void take_offer(instance *inst)
{
    if (offered == NULL)
        return;
    int gil = py.gil_ensure();
    inst->slave = offered;
    offered = NULL;
    if ((inst->log_queue = py.get_attr(inst->slave, "log_queue")) == NULL) {
        py.err_clear();
        py.decref(inst->slave);
        inst->slave = NULL;
    }
    py.gil_release(gil);
}

static void forget_list(struct vr_list *cache)
{
    if (cache->list != NULL)
        py.decref(cache->list);
    free(cache->refs);
    memset(cache, 0, sizeof *cache);
}

static void release_slave(instance *inst)
{
    if (inst->slave == NULL)
        return;
    int gil = py.gil_ensure();
    forget_list(&inst->set_vrs);
    forget_list(&inst->get_vrs);
    py.decref(inst->log_queue);
    py.decref(inst->slave);
    inst->slave = inst->log_queue = NULL;
    py.gil_release(gil);
}

/* The Python list of `vr` (borrowed from `cache`), or NULL (a Python error may be set). */
static void *list_of_refs(struct vr_list *cache, const fmi2ValueReference vr[], size_t n)
{
    if (cache->list != NULL && cache->n == n && memcmp(cache->refs, vr, n * sizeof *vr) == 0)
        return cache->list;
    void *list = py.list_new((ptrdiff_t)n);
    fmi2ValueReference *refs = list != NULL ? malloc(n * sizeof *vr) : NULL;
    for (size_t i = 0; refs != NULL && i < n; i++) {
        void *item = py.long_from_unsigned_long(vr[i]);
        if (item == NULL || py.list_set_item(list, (ptrdiff_t)i, item) != 0) {
            free(refs);
            refs = NULL;
        }
    }
    if (refs == NULL) {
        if (list != NULL)
            py.decref(list);
        return NULL;
    }
    memcpy(refs, vr, n * sizeof *vr);
    forget_list(cache);
    cache->refs = refs;
    cache->n = n;
    cache->list = list;
    return list;
}

/* The pending Python exception's repr in `text` (or what went wrong without one), cleared. */
static void describe_exception(char *text, size_t size)
{
    void *type = NULL, *value = NULL, *traceback = NULL;
    py.err_fetch(&type, &value, &traceback);
    void *repr = value != NULL ? py.repr(value) : NULL;
    const char *utf8 = repr != NULL ? py.as_utf8(repr) : NULL;
    snprintf(text, size, "%s", utf8 != NULL ? utf8
             : value != NULL ? "an exception" : "no list of the values asked for");
    py.decref(repr);  /* Py_DecRef takes NULL */
    py.decref(type);
    py.decref(value);
    py.decref(traceback);
    py.err_clear();
}

/* After a direct call, the call's status: fmi2Fatal if the slave raised or pythonfmu failed
 * to pass the slave's messages on, else fmi2OK (answer() adds what the slave logged). */
static fmi2Status finish_direct(instance *inst, const char *call, const char *method, int failed)
{
    fmi2Status status = fmi2OK;
    if (failed) {
        char what[MESSAGE_SIZE / 2], message[MESSAGE_SIZE];
        describe_exception(what, sizeof what);
        snprintf(message, sizeof message, "%s: the slave's %s raised %s: the instance takes "
                 "no more calls", call, method, what);
        log_text(&inst->host, inst->name, fmi2Fatal, "logStatusFatal", message);
        status = fmi2Fatal;
    }
    ptrdiff_t queued = py.list_size(inst->log_queue);
    if (queued < 0)
        py.err_clear();
    else if (queued > 0 && real.fmi2SetInteger(inst->real, NULL, 0, NULL) == fmi2Fatal)
        status = fmi2Fatal;
    return status;
}

/* What a direct call returns when it did not call the slave (nothing happened). */
#define NOT_CALLED (-1)

/* set_real(vrs, values) on the slave: the call's status, or NOT_CALLED. */
static int direct_set_real(instance *inst, const fmi2ValueReference vr[], size_t n,
                           const fmi2Real v[])
{
    int gil = py.gil_ensure(), status = NOT_CALLED;
    void *vrs = list_of_refs(&inst->set_vrs, vr, n);
    void *values = vrs != NULL ? py.list_new((ptrdiff_t)n) : NULL;
    size_t filled = 0;
    while (values != NULL && filled < n) {
        void *value = py.float_from_double(v[filled]);
        if (value == NULL || py.list_set_item(values, (ptrdiff_t)filled, value) != 0)
            break;
        filled++;
    }
    if (values != NULL && filled == n) {
        void *result = py.call_method(inst->slave, py.set_real, vrs, values, NULL);
        if (result != NULL)
            py.decref(result);
        status = finish_direct(inst, "fmi2SetReal", "set_real", result == NULL);
    } else {
        py.err_clear();
    }
    if (values != NULL)
        py.decref(values);
    py.gil_release(gil);
    return status;
}

/* get_real(vrs) on the slave into `v`: the call's status, or NOT_CALLED. */
static int direct_get_real(instance *inst, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    int gil = py.gil_ensure();
    void *vrs = list_of_refs(&inst->get_vrs, vr, n);
    if (vrs == NULL) {
        py.err_clear();
        py.gil_release(gil);
        return NOT_CALLED;
    }
    void *result = py.call_method(inst->slave, py.get_real, vrs, NULL);
    int failed = result == NULL || py.list_size(result) != (ptrdiff_t)n;
    for (size_t i = 0; !failed && i < n; i++) {
        v[i] = py.float_as_double(py.list_get_item(result, (ptrdiff_t)i));
        failed = v[i] == -1.0 && py.err_occurred() != NULL;  /* not a float */
    }
    if (result != NULL)
        py.decref(result);
    int status = finish_direct(inst, "fmi2GetReal", "get_real", failed);
    py.gil_release(gil);
    return status;
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              const fmi2Real v[])
{
    instance *inst = take(c, "fmi2SetReal");
    if (inst == NULL)
        return fmi2Error;
    fmi2Status status = fmi2Error;
    if (inst->fatal) {
        status = after_fatal(inst, "fmi2SetReal");
    } else if (!no_values(inst, "fmi2SetReal", vr, n, v)) {
        inst->logged = fmi2OK;
        int direct = inst->slave != NULL && n > 0 ? direct_set_real(inst, vr, n, v) : NOT_CALLED;
        status = answer(inst, direct != NOT_CALLED ? (fmi2Status)direct
                                                   : real.fmi2SetReal(inst->real, vr, n, v));
    }
    give_back(inst);
    return status;
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              fmi2Real v[])
{
    instance *inst = take(c, "fmi2GetReal");
    if (inst == NULL)
        return fmi2Error;
    fmi2Status status = fmi2Error;
    if (inst->fatal) {
        status = after_fatal(inst, "fmi2GetReal");
    } else if (!no_values(inst, "fmi2GetReal", vr, n, v)) {
        inst->logged = fmi2OK;
        int direct = inst->slave != NULL && n > 0 ? direct_get_real(inst, vr, n, v) : NOT_CALLED;
        status = answer(inst, direct != NOT_CALLED ? (fmi2Status)direct
                                                   : real.fmi2GetReal(inst->real, vr, n, v));
    }
    give_back(inst);
    return status;
}

/* For tests and tools: 1 when the instance's fmi2SetReal and fmi2GetReal call its slave
 * directly, 0 when they go through pythonfmu (or it is no live instance). */
EXPORT int aero2_loader_calls_slave(fmi2Component c)
{
    pthread_mutex_lock(&registry);
    const instance *inst = live;
    while (inst != NULL && inst != c)
        inst = inst->next;
    int direct = inst != NULL && inst->slave != NULL;
    pthread_mutex_unlock(&registry);
    return direct;
}

/* pythonfmu's reset constructs a new slave, which offers itself. */
EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    instance *inst = take(c, "fmi2Reset");
    if (inst == NULL)
        return fmi2Error;
    if (inst->fatal) {
        fmi2Status status = after_fatal(inst, "fmi2Reset");
        give_back(inst);
        return status;
    }
    inst->logged = fmi2OK;
    release_slave(inst);
    drop_offer();
    fmi2Status status = answer(inst, real.fmi2Reset(inst->real));
    if (inst->fatal)
        drop_offer();  /* a slave of a failed reset is not used */
    else
        take_offer(inst);
    give_back(inst);
    return status;
}

/* The longest communication step taken: a step runs the slaves' internal steps of bounded
 * length (the plant's RK4 substeps of at most 2 ms): 1000 s take Aero2Plant about 7 s of CPU,
 * and fmi2DoStep(t, 1e6) kept the host for about an hour. */
#define MAX_STEP 1000.0
#define MAX_STEP_TEXT "1000 s"

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean discard_before)
{
    instance *inst = take(c, "fmi2DoStep");
    if (inst == NULL)
        return fmi2Error;
    fmi2Status status;
    if (inst->fatal) {
        status = after_fatal(inst, "fmi2DoStep");
    } else if (!isfinite(t)) {
        status = refuse(inst, "fmi2DoStep refused: the communication point %g is not finite", t);
    } else if (!(h >= 0.0 && h <= MAX_STEP)) {  /* NaN too */
        status = refuse(inst, "fmi2DoStep refused: the communication step size %.17g s is not "
                        "between 0 and the FMU's limit of " MAX_STEP_TEXT, h);
    } else {
        inst->logged = fmi2OK;
        status = answer(inst, real.fmi2DoStep(inst->real, t, h, discard_before));
    }
    give_back(inst);
    return status;
}

/* --- FMU states -------------------------------------------------------------------------
 * pythonfmu's FMU state is a Python object, which it dereferences as such: a pointer that is
 * not one crashed the host, and one freed (a dangling object) hung it. So an instance keeps
 * the states it handed out (fmi2GetFMUstate, fmi2DeSerializeFMUstate) until fmi2FreeFMUstate
 * or fmi2FreeInstance frees them, and a call with any other state is refused. As FMI 2.0
 * says (and pythonfmu does not): a non-NULL *FMUstate given to fmi2GetFMUstate or
 * fmi2DeSerializeFMUstate is overwritten, and fmi2FreeFMUstate sets it to NULL. */

static size_t state_index(const instance *inst, fmi2FMUstate s)
{
    for (size_t i = 0; s != NULL && i < inst->n_states; i++)
        if (inst->states[i] == s)
            return i;
    return SIZE_MAX;
}

static fmi2Status unknown_state(instance *inst, const char *call, const char *argument,
                                fmi2FMUstate s)
{
    return refuse(inst, "%s refused: %s %p is not a state of this instance (not from its "
                  "fmi2GetFMUstate or fmi2DeSerializeFMUstate, or freed)", call, argument, s);
}

/* Before pythonfmu makes a state into `*s`: room to keep it, and *s NULL or this instance's;
 * fmi2OK, or the refusal. */
static fmi2Status before_new_state(instance *inst, const char *call, const fmi2FMUstate *s)
{
    if (s == NULL)
        return refuse(inst, "%s refused: FMUstate is NULL", call);
    if (*s != NULL && state_index(inst, *s) == SIZE_MAX)
        return unknown_state(inst, call, "*FMUstate", *s);
    if (inst->n_states == inst->states_size) {
        size_t size = inst->states_size ? 2 * inst->states_size : 8;
        fmi2FMUstate *grown = realloc(inst->states, size * sizeof *grown);
        if (grown == NULL)
            return refuse(inst, "%s refused: out of memory", call);
        inst->states = grown;
        inst->states_size = size;
    }
    return fmi2OK;
}

/* After pythonfmu made `fresh` for `*s`: kept and in *s (the state *s held freed), or freed
 * if the call failed. */
static fmi2Status after_new_state(instance *inst, fmi2Status status, fmi2FMUstate fresh,
                                  fmi2FMUstate *s)
{
    if (fresh == NULL || inst->fatal)
        return status;
    if (status >= fmi2Error) {
        real.fmi2FreeFMUstate(inst->real, &fresh);
        return status;
    }
    size_t old = state_index(inst, *s);
    if (old != SIZE_MAX) {
        real.fmi2FreeFMUstate(inst->real, &inst->states[old]);
        inst->states[old] = fresh;
    } else {
        inst->states[inst->n_states++] = fresh;
    }
    *s = fresh;
    return status;
}

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    instance *inst = take(c, "fmi2GetFMUstate");
    if (inst == NULL)
        return fmi2Error;
    fmi2FMUstate fresh = NULL;
    fmi2Status status = inst->fatal ? after_fatal(inst, "fmi2GetFMUstate")
        : before_new_state(inst, "fmi2GetFMUstate", s);
    if (status == fmi2OK) {
        inst->logged = fmi2OK;
        status = answer(inst, real.fmi2GetFMUstate(inst->real, &fresh));
        status = after_new_state(inst, status, fresh, s);
    }
    give_back(inst);
    return status;
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                          fmi2FMUstate *s)
{
    instance *inst = take(c, "fmi2DeSerializeFMUstate");
    if (inst == NULL)
        return fmi2Error;
    fmi2FMUstate fresh = NULL;
    fmi2Status status = inst->fatal ? after_fatal(inst, "fmi2DeSerializeFMUstate")
        : bytes == NULL ? refuse(inst, "fmi2DeSerializeFMUstate refused: serializedState is NULL")
        : before_new_state(inst, "fmi2DeSerializeFMUstate", s);
    if (status == fmi2OK) {
        inst->logged = fmi2OK;
        status = answer(inst, real.fmi2DeSerializeFMUstate(inst->real, bytes, size, &fresh));
        status = after_new_state(inst, status, fresh, s);
    }
    give_back(inst);
    return status;
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{
    instance *inst = take(c, "fmi2SetFMUstate");
    if (inst == NULL)
        return fmi2Error;
    fmi2Status status;
    if (inst->fatal) {
        status = after_fatal(inst, "fmi2SetFMUstate");
    } else if (s == NULL) {
        status = refuse(inst, "fmi2SetFMUstate refused: FMUstate is NULL");
    } else if (state_index(inst, s) == SIZE_MAX) {
        status = unknown_state(inst, "fmi2SetFMUstate", "FMUstate", s);
    } else {
        inst->logged = fmi2OK;
        status = answer(inst, real.fmi2SetFMUstate(inst->real, s));
    }
    give_back(inst);
    return status;
}

/* FMI 2.0: a NULL *FMUstate is ignored. */
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    instance *inst = take(c, "fmi2FreeFMUstate");
    if (inst == NULL)
        return fmi2Error;
    fmi2Status status = fmi2OK;
    size_t i = s != NULL ? state_index(inst, *s) : SIZE_MAX;
    if (inst->fatal) {
        status = after_fatal(inst, "fmi2FreeFMUstate");
    } else if (s == NULL) {
        status = refuse(inst, "fmi2FreeFMUstate refused: FMUstate is NULL");
    } else if (*s != NULL && i == SIZE_MAX) {
        status = unknown_state(inst, "fmi2FreeFMUstate", "*FMUstate", *s);
    } else if (*s != NULL) {
        inst->logged = fmi2OK;
        status = answer(inst, real.fmi2FreeFMUstate(inst->real, s));
        inst->states[i] = inst->states[--inst->n_states];  /* pythonfmu's decref cannot fail */
        *s = NULL;
    }
    give_back(inst);
    return status;
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    instance *inst = take(c, "fmi2SerializedFMUstateSize");
    if (inst == NULL)
        return fmi2Error;
    fmi2Status status;
    if (inst->fatal) {
        status = after_fatal(inst, "fmi2SerializedFMUstateSize");
    } else if (state_index(inst, s) == SIZE_MAX) {
        status = unknown_state(inst, "fmi2SerializedFMUstateSize", "FMUstate", s);
    } else if (size == NULL) {
        status = refuse(inst, "fmi2SerializedFMUstateSize refused: size is NULL");
    } else {
        inst->logged = fmi2OK;
        status = answer(inst, real.fmi2SerializedFMUstateSize(inst->real, s, size));
    }
    give_back(inst);
    return status;
}

/* pythonfmu copies `size` bytes whatever the state's length: it is given the state's own
 * length, and a smaller `size` is refused. */
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[],
                                        size_t size)
{
    instance *inst = take(c, "fmi2SerializeFMUstate");
    if (inst == NULL)
        return fmi2Error;
    fmi2Status status;
    size_t needed = 0;
    if (inst->fatal) {
        status = after_fatal(inst, "fmi2SerializeFMUstate");
    } else if (state_index(inst, s) == SIZE_MAX) {
        status = unknown_state(inst, "fmi2SerializeFMUstate", "FMUstate", s);
    } else if (bytes == NULL) {
        status = refuse(inst, "fmi2SerializeFMUstate refused: serializedState is NULL");
    } else {
        inst->logged = fmi2OK;
        status = answer(inst, real.fmi2SerializedFMUstateSize(inst->real, s, &needed));
        if (status < fmi2Error && size < needed) {
            status = refuse(inst, "fmi2SerializeFMUstate refused: size %zu is less than the "
                            "state's %zu bytes (fmi2SerializedFMUstateSize)", size, needed);
        } else if (status < fmi2Error) {
            inst->logged = fmi2OK;
            status = answer(inst, real.fmi2SerializeFMUstate(inst->real, s, bytes, needed));
        }
    }
    give_back(inst);
    return status;
}

/* --- instances --------------------------------------------------------------------------- */

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation,
                                     const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                     fmi2Boolean loggingOn)
{
    static char pythonfmu[PATH_MAX];  /* under `lock`, as `model` */
    char problem[MESSAGE_SIZE] = "";
    pthread_mutex_lock(&lock);
    int ready = acceptable(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions,
                           problem)
        && (real.fmi2Instantiate != NULL
            || (own_names(model, sizeof model, pythonfmu, sizeof pythonfmu, problem)
                && ensure_python(model, fmuResourceLocation, problem)
                && load_pythonfmu(pythonfmu, python_by_a_loader(), problem)));
    pthread_mutex_unlock(&lock);
    instance *inst = ready ? calloc(1, sizeof *inst) : NULL;
    if (ready && inst == NULL)
        snprintf(problem, MESSAGE_SIZE, "fmi2Instantiate: out of memory");
    if (inst == NULL) {
        report(functions, instanceName, problem);
        return NULL;
    }
    inst->host = inst->own = *functions;
    inst->own.logger = relay;
    inst->own.componentEnvironment = inst;
    inst->host_logging = loggingOn;
    snprintf(inst->name, sizeof inst->name, "%s", instanceName);
    drop_offer();
    inst->real = real.fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation,
                                      &inst->own, visible, 1);
    if (inst->real == NULL) {
        drop_offer();
        free(inst);
        return NULL;
    }
    take_offer(inst);
    pthread_mutex_lock(&registry);
    inst->next = live;
    live = inst;
    pthread_mutex_unlock(&registry);
    return inst;
}

/* Out of `live` first, under `registry`: no call can take the instance after that. */
EXPORT void fmi2FreeInstance(fmi2Component c)
{
    if (c == NULL)  /* pythonfmu dereferences NULL */
        return;
    pthread_mutex_lock(&registry);
    instance **link = &live;
    while (*link != NULL && *link != c)
        link = &(*link)->next;
    instance *inst = *link;
    const char *other = inst != NULL ? inst->busy : NULL;
    fmi2CallbackFunctions host;
    char name[sizeof ((instance *)NULL)->name];
    if (inst != NULL && other == NULL) {
        *link = inst->next;
    } else if (inst != NULL) {
        host = inst->host;
        memcpy(name, inst->name, sizeof name);
    }
    pthread_mutex_unlock(&registry);
    if (inst == NULL) {
        unknown(c, "fmi2FreeInstance", "ignored");
        return;
    }
    if (other != NULL) {  /* the call in progress has it: it is left alive, not freed under it */
        char message[MESSAGE_SIZE];
        snprintf(message, sizeof message, "fmi2FreeInstance ignored: %s of the same instance is "
                 "in progress (FMI 2.0 takes one call of an instance at a time)", other);
        log_text(&host, name, fmi2Error, "logStatusError", message);
        return;
    }
    release_slave(inst);
    if (!inst->fatal) {
        for (size_t i = 0; i < inst->n_states; i++)
            real.fmi2FreeFMUstate(inst->real, &inst->states[i]);
        real.fmi2FreeInstance(inst->real);
    }
    free(inst->states);
    free(inst);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                      const fmi2String categories[])
{
    instance *inst = take(c, "fmi2SetDebugLogging");
    if (inst == NULL)
        return fmi2Error;
    fmi2Status status = fmi2OK;
    (void)n, (void)categories;  /* every category: the slaves log few, each with its status */
    if (inst->fatal)
        status = after_fatal(inst, "fmi2SetDebugLogging");
    else
        inst->host_logging = on;
    give_back(inst);
    return status;
}

#define FORWARD(name, params, args, refused) \
    EXPORT fmi2Status name params \
    { \
        instance *inst = take(c, #name); \
        if (inst == NULL) \
            return fmi2Error; \
        fmi2Status status = fmi2Error; \
        if (inst->fatal) { \
            status = after_fatal(inst, #name); \
        } else if (!(refused)) { \
            inst->logged = fmi2OK; \
            c = inst->real; \
            status = answer(inst, real.name args); \
        } \
        give_back(inst); \
        return status; \
    }
FORWARDED_PLAIN(FORWARD)
#undef FORWARD
