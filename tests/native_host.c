/* A native FMI 2.0 co-simulation host for the tests (tests/test_native_host.py): a C
 * program with no Python in it that loads FMUs as native tools do, with
 * dlopen(RTLD_LOCAL), and runs them with a fixed-step Gauss-Seidel master, as the project's
 * master does (cosim/master/algorithms.py, cosim/master/system.py's initialize).
 *
 * Usage: native_host PLAN. PLAN has one directive per line (FMUs are numbered 0, 1, ... in
 * the order of their "fmu" lines, which is the stepping order):
 *
 *   fmu DIR ID GUID          the FMU extracted in DIR: DIR/binaries/linux64/ID.so
 *   real I VR VALUE          start values (also integer, boolean 0|1, string TEXT)
 *   connect I VR J VR        FMU J's input VR takes FMU I's output VR
 *   output I VR              printed after every step
 *   run T0 H STEPS STOP      set up, initialise, step STEPS times at t_k = T0 + k*H
 *   leave                    exit at the end without freeing the instances
 *   threads                  (first) the FMUs are instantiated all at once, one thread each,
 *                            at the first line that is not "fmu"
 *   null-calls I             FMU I's functions called with a NULL instance: prints
 *                            "null calls: N not fmi2Error" (and fmi2FreeInstance(NULL))
 *   instantiate I HOW        a further fmi2Instantiate of FMU I, with HOW: null-resources,
 *                            no-resources (a folder that is not there), null-name,
 *                            wrong-guid, null-guid, model-exchange or ok; prints
 *                            "instantiate HOW: NULL|instance" (an instance is freed)
 *
 * and, for the hosts that break FMI's rules (tests/test_misbehaving_hosts.py), directives
 * that print "WHAT: STATUS" (ok, error, fatal, ...) where a call's status is the answer:
 *
 *   init I                   FMU I set up (t0 0, stop 30), initialised
 *   step I T H               one fmi2DoStep(T, H) of FMU I: "step T H: STATUS"
 *   race I HOW N VR          two threads call FMU I at once, N times each: HOW is step-step
 *                            (both fmi2DoStep, at the next step's time), step-get
 *                            (fmi2DoStep, fmi2GetReal of VR) or reset-step (fmi2Reset,
 *                            fmi2DoStep); their messages are not printed; prints "race HOW:
 *                            K ok, E error, F fatal, R refused as in progress"
 *   reentrant I VR           the next message FMU I logs makes the logger call fmi2GetReal
 *                            of VR on it, inside the call that logs: "reentrant: STATUS"
 *                            (printed last, before the SIGINT line)
 *   reentrant-free I         the same with fmi2FreeInstance ("reentrant: ok" once called)
 *   null-arrays I            fmi2Get/Set Real, Integer, Boolean, String of one value with a
 *                            NULL vr or value array: "null arrays: N not fmi2Error"
 *   states I HOW             FMU states: HOW is round-trip (get, size, serialize,
 *                            deserialize, set and free both), garbage-set, garbage-size,
 *                            garbage-serialize, garbage-free (a pointer no call returned),
 *                            freed-set (a state already freed), null-set (NULL),
 *                            short-serialize (a size one byte short): "states HOW: STATUS"
 *   free-twice I             fmi2FreeInstance of FMU I twice, then an fmi2DoStep of the
 *                            freed pointer: "free twice: STATUS of the step"
 *   bad-string I VR          fmi2SetString of VR to bytes that are not UTF-8:
 *                            "bad string: STATUS"
 *
 * Prints "python in the process before loading: yes|no", then a line "k v..." per step
 * (%.17g, exact), then "SIGINT: unchanged|changed" (whether the FMUs left Ctrl-C alone).
 * Every message an FMU logs goes to stderr as "log STATUS CATEGORY: TEXT".
 * Exit status: 0 done, 2 bad plan, 3 fmi2Instantiate returned NULL, 4 a call returned
 * fmi2Error or worse, 5 an FMU's library or function is missing.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The FMI 2.0 types this host uses (from the standard's headers). */
typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef struct {
    void (*logger)(void *, const char *, fmi2Status, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*instantiate_fn)(const char *, int, const char *, const char *,
                                        const fmi2CallbackFunctions *, int, int);
typedef fmi2Status (*setup_fn)(fmi2Component, int, double, double, int, double);
typedef fmi2Status (*call_fn)(fmi2Component);
typedef fmi2Status (*get_real_fn)(fmi2Component, const fmi2ValueReference *, size_t, double *);
typedef fmi2Status (*set_real_fn)(fmi2Component, const fmi2ValueReference *, size_t,
                                  const double *);
typedef fmi2Status (*set_int_fn)(fmi2Component, const fmi2ValueReference *, size_t, const int *);
typedef fmi2Status (*set_string_fn)(fmi2Component, const fmi2ValueReference *, size_t,
                                    const char *const *);
typedef fmi2Status (*do_step_fn)(fmi2Component, double, double, int);
typedef fmi2Status (*get_int_fn)(fmi2Component, const fmi2ValueReference *, size_t, int *);
typedef fmi2Status (*get_string_fn)(fmi2Component, const fmi2ValueReference *, size_t,
                                    const char **);
typedef fmi2Status (*get_state_fn)(fmi2Component, void **);
typedef fmi2Status (*set_state_fn)(fmi2Component, void *);
typedef fmi2Status (*state_size_fn)(fmi2Component, void *, size_t *);
typedef fmi2Status (*serialize_fn)(fmi2Component, void *, char *, size_t);
typedef fmi2Status (*deserialize_fn)(fmi2Component, const char *, size_t, void **);

#define MAX_FMUS 4
#define MAX_LINKS 64

struct fmu {
    fmi2Component c;
    instantiate_fn instantiate;
    char id[256], guid[256], resources[4200];
    setup_fn setup;
    call_fn enter, exit, terminate;
    get_real_fn get_real;
    set_real_fn set_real;
    set_int_fn set_integer, set_boolean;
    set_string_fn set_string;
    do_step_fn do_step;
    void (*free_instance)(fmi2Component);
    call_fn reset;
    get_int_fn get_integer, get_boolean;
    get_string_fn get_string;
    get_state_fn get_state, free_state;
    set_state_fn set_state;
    state_size_fn state_size;
    serialize_fn serialize;
    deserialize_fn deserialize;
};

struct link {  /* a connection, or (target < 0) an output to print */
    int source, target;
    fmi2ValueReference source_vr, target_vr;
    double value;  /* the source's output as last read */
};

static struct fmu fmus[MAX_FMUS];
static int n_fmus;
static struct link links[MAX_LINKS], outputs[MAX_LINKS];
static int n_links, n_outputs;

static const char *const STATUS[] = {"ok", "warning", "discard", "error", "fatal", "pending"};

static int quiet;          /* a race: messages counted, not printed */
static long in_progress;  /* messages of calls refused as another was in progress */
static struct fmu *reenter;  /* the "reentrant" directive's FMU, until its next message */
static fmi2ValueReference reenter_vr;
static int reenter_free;  /* fmi2FreeInstance instead of fmi2GetReal */
static int reenter_status = -1;

static void logger(void *env, const char *instance, fmi2Status status, const char *category,
                   const char *format, ...)
{
    (void)env;
    (void)instance;
    if (strstr(format, "is in progress") != NULL)
        __atomic_add_fetch(&in_progress, 1, __ATOMIC_RELAXED);
    struct fmu *f = reenter;
    if (f != NULL) {
        double x;
        reenter = NULL;
        if (reenter_free)
            f->free_instance(f->c), reenter_status = fmi2OK;
        else
            reenter_status = f->get_real(f->c, &reenter_vr, 1, &x);
    }
    if (quiet)
        return;
    va_list args;
    va_start(args, format);
    fprintf(stderr, "log %s %s: ", status <= fmi2Pending ? STATUS[status] : "?",
            category ? category : "-");
    vfprintf(stderr, format, args);
    fputc('\n', stderr);
    va_end(args);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void check(fmi2Status status, const char *call)
{
    if (status >= fmi2Error) {
        fprintf(stderr, "%s returned fmi2%s\n", call, STATUS[status]);
        exit(4);
    }
}

static void *symbol(void *lib, const char *name)
{
    void *found = dlsym(lib, name);
    if (found == NULL) {
        fprintf(stderr, "no %s: %s\n", name, dlerror());
        exit(5);
    }
    return found;
}

static int threads;  /* the "threads" directive */
static int n_pending;  /* FMUs loaded but not yet instantiated (threads) */
static pthread_barrier_t barrier;

static void instantiate(struct fmu *f)
{
    f->c = f->instantiate(f->id, 1 /* fmi2CoSimulation */, f->guid, f->resources, &callbacks, 0,
                          1);
    if (f->c == NULL) {
        fprintf(stderr, "fmi2Instantiate of %s returned NULL\n", f->id);
        exit(3);
    }
}

static void *instantiate_at_once(void *f)
{
    pthread_barrier_wait(&barrier);  /* every thread calls fmi2Instantiate at the same time */
    instantiate(f);
    return NULL;
}

/* The FMUs loaded since the "threads" directive, instantiated from one thread each. */
static void instantiate_pending(void)
{
    pthread_t thread[MAX_FMUS];
    if (n_pending == 0)
        return;
    pthread_barrier_init(&barrier, NULL, (unsigned)n_pending);
    for (int i = 0; i < n_pending; i++)
        pthread_create(&thread[i], NULL, instantiate_at_once, &fmus[n_fmus - n_pending + i]);
    for (int i = 0; i < n_pending; i++)
        pthread_join(thread[i], NULL);
    pthread_barrier_destroy(&barrier);
    n_pending = 0;
}

static void load(const char *dir, const char *id, const char *guid)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "cannot load %s: %s\n", path, dlerror());
        exit(5);
    }
    struct fmu *f = &fmus[n_fmus];
    snprintf(f->id, sizeof f->id, "%s", id);
    snprintf(f->guid, sizeof f->guid, "%s", guid);
    snprintf(f->resources, sizeof f->resources, "file://%s/resources", dir);
    f->instantiate = (instantiate_fn)symbol(lib, "fmi2Instantiate");
    f->setup = (setup_fn)symbol(lib, "fmi2SetupExperiment");
    f->enter = (call_fn)symbol(lib, "fmi2EnterInitializationMode");
    f->exit = (call_fn)symbol(lib, "fmi2ExitInitializationMode");
    f->terminate = (call_fn)symbol(lib, "fmi2Terminate");
    f->get_real = (get_real_fn)symbol(lib, "fmi2GetReal");
    f->set_real = (set_real_fn)symbol(lib, "fmi2SetReal");
    f->set_integer = (set_int_fn)symbol(lib, "fmi2SetInteger");
    f->set_boolean = (set_int_fn)symbol(lib, "fmi2SetBoolean");
    f->set_string = (set_string_fn)symbol(lib, "fmi2SetString");
    f->do_step = (do_step_fn)symbol(lib, "fmi2DoStep");
    f->free_instance = (void (*)(fmi2Component))symbol(lib, "fmi2FreeInstance");
    f->reset = (call_fn)symbol(lib, "fmi2Reset");
    f->get_integer = (get_int_fn)symbol(lib, "fmi2GetInteger");
    f->get_boolean = (get_int_fn)symbol(lib, "fmi2GetBoolean");
    f->get_string = (get_string_fn)symbol(lib, "fmi2GetString");
    f->get_state = (get_state_fn)symbol(lib, "fmi2GetFMUstate");
    f->free_state = (get_state_fn)symbol(lib, "fmi2FreeFMUstate");
    f->set_state = (set_state_fn)symbol(lib, "fmi2SetFMUstate");
    f->state_size = (state_size_fn)symbol(lib, "fmi2SerializedFMUstateSize");
    f->serialize = (serialize_fn)symbol(lib, "fmi2SerializeFMUstate");
    f->deserialize = (deserialize_fn)symbol(lib, "fmi2DeSerializeFMUstate");
    n_fmus++;
    if (threads)
        n_pending++;
    else
        instantiate(f);
}

/* Every call with a NULL instance must say fmi2Error, not crash. */
static void null_calls(struct fmu *f)
{
    fmi2ValueReference vr = 0;
    double x = 0.0;
    int n = 0;
    const char *s = "";
    fmi2Status got[] = {
        f->setup(NULL, 0, 0.0, 0.0, 0, 0.0), f->enter(NULL), f->exit(NULL), f->terminate(NULL),
        f->get_real(NULL, &vr, 1, &x), f->set_real(NULL, &vr, 1, &x),
        f->set_integer(NULL, &vr, 1, &n), f->set_boolean(NULL, &vr, 1, &n),
        f->set_string(NULL, &vr, 1, &s), f->do_step(NULL, 0.0, 0.002, 1),
    };
    int wrong = 0;
    for (size_t i = 0; i < sizeof got / sizeof *got; i++)
        wrong += got[i] != fmi2Error;
    f->free_instance(NULL);
    printf("null calls: %d not fmi2Error\n", wrong);
}

static void instantiate_again(struct fmu *f, const char *how)
{
    char missing[4300];
    snprintf(missing, sizeof missing, "%s-not-there", f->resources);
    const char *name = strcmp(how, "null-name") == 0 ? NULL : f->id;
    const char *resources = strcmp(how, "null-resources") == 0 ? NULL
        : strcmp(how, "no-resources") == 0 ? missing : f->resources;
    const char *guid = strcmp(how, "null-guid") == 0 ? NULL
        : strcmp(how, "wrong-guid") == 0 ? "{not-this-fmus-guid}" : f->guid;
    int type = strcmp(how, "model-exchange") == 0 ? 0 /* fmi2ModelExchange */ : 1;
    fmi2Component c = f->instantiate(name, type, guid, resources, &callbacks, 0, 1);
    printf("instantiate %s: %s\n", how, c == NULL ? "NULL" : "instance");
    if (c != NULL)
        f->free_instance(c);
}

/* --- hosts that break FMI's rules ------------------------------------------------------ */

static void say(const char *what, fmi2Status status)
{
    printf("%s: %s\n", what, status <= fmi2Pending ? STATUS[status] : "?");
    fflush(stdout);
}

static void initialise(struct fmu *f)
{
    check(f->setup(f->c, 0, 0.0, 0.0, 1, 30.0), "fmi2SetupExperiment");
    check(f->enter(f->c), "fmi2EnterInitializationMode");
    check(f->exit(f->c), "fmi2ExitInitializationMode");
}

struct racer {
    struct fmu *f;
    int op;  /* 0 fmi2DoStep, 1 fmi2GetReal, 2 fmi2Reset */
    long n;
    fmi2ValueReference vr;
    long counts[3];  /* ok (or warning), error (or discard), worse */
};

static long race_steps;  /* the steps both threads took: the next one's time */

static void *race(void *arg)
{
    struct racer *r = arg;
    double x;
    pthread_barrier_wait(&barrier);
    for (long k = 0; k < r->n; k++) {
        fmi2Status status;
        if (r->op == 0) {
            long step = __atomic_load_n(&race_steps, __ATOMIC_RELAXED);
            status = r->f->do_step(r->f->c, step * 0.002, 0.002, 1);
            if (status == fmi2OK)
                __atomic_add_fetch(&race_steps, 1, __ATOMIC_RELAXED);
        } else if (r->op == 1) {
            status = r->f->get_real(r->f->c, &r->vr, 1, &x);
        } else {
            status = r->f->reset(r->f->c);
        }
        r->counts[status <= fmi2Warning ? 0 : status <= fmi2Error ? 1 : 2]++;
    }
    return NULL;
}

static void race_on(struct fmu *f, const char *how, long n, fmi2ValueReference vr)
{
    int ops[2] = {0, 0};
    if (strcmp(how, "step-get") == 0)
        ops[1] = 1;
    else if (strcmp(how, "reset-step") == 0)
        ops[0] = 2;
    struct racer racers[2] = {{f, ops[0], n, vr, {0, 0, 0}}, {f, ops[1], n, vr, {0, 0, 0}}};
    pthread_t thread[2];
    quiet = 1;
    pthread_barrier_init(&barrier, NULL, 2);
    for (int i = 0; i < 2; i++)
        pthread_create(&thread[i], NULL, race, &racers[i]);
    for (int i = 0; i < 2; i++)
        pthread_join(thread[i], NULL);
    pthread_barrier_destroy(&barrier);
    quiet = 0;
    printf("race %s: %ld ok, %ld error, %ld fatal, %ld refused as in progress\n", how,
           racers[0].counts[0] + racers[1].counts[0], racers[0].counts[1] + racers[1].counts[1],
           racers[0].counts[2] + racers[1].counts[2], in_progress);
    fflush(stdout);
}

static void null_arrays(struct fmu *f)
{
    fmi2ValueReference vr = 0;
    double x = 0.0;
    int n = 0;
    const char *s = "";
    fmi2Status got[] = {
        f->get_real(f->c, NULL, 1, &x), f->get_real(f->c, &vr, 1, NULL),
        f->set_real(f->c, NULL, 1, &x), f->set_real(f->c, &vr, 1, NULL),
        f->get_integer(f->c, NULL, 1, &n), f->get_integer(f->c, &vr, 1, NULL),
        f->set_integer(f->c, NULL, 1, &n), f->set_integer(f->c, &vr, 1, NULL),
        f->get_boolean(f->c, NULL, 1, &n), f->get_boolean(f->c, &vr, 1, NULL),
        f->set_boolean(f->c, NULL, 1, &n), f->set_boolean(f->c, &vr, 1, NULL),
        f->get_string(f->c, NULL, 1, &s), f->get_string(f->c, &vr, 1, NULL),
        f->set_string(f->c, NULL, 1, &s), f->set_string(f->c, &vr, 1, NULL),
    };
    int wrong = 0;
    for (size_t i = 0; i < sizeof got / sizeof *got; i++)
        wrong += got[i] != fmi2Error;
    printf("null arrays: %d not fmi2Error\n", wrong);
    fflush(stdout);
}

/* The worst of a round trip of a state through every state call, or of one call given a
 * state that is not the instance's. */
static fmi2Status states(struct fmu *f, const char *how)
{
    static char garbage[256];  /* what a pointer no call returned points to */
    memset(garbage, 0x5a, sizeof garbage);
    void *state = NULL, *again = NULL;
    size_t size = 0;
    char bytes[65536];
    fmi2Status worst = f->get_state(f->c, &state), s;
#define WORST(call) (s = (call), worst = s > worst ? s : worst)
    if (strcmp(how, "round-trip") == 0) {
        WORST(f->state_size(f->c, state, &size));
        if (worst == fmi2OK && size <= sizeof bytes)
            WORST(f->serialize(f->c, state, bytes, size));
        if (worst == fmi2OK && size <= sizeof bytes)
            WORST(f->deserialize(f->c, bytes, size, &again));
        WORST(f->set_state(f->c, again));
        WORST(f->free_state(f->c, &again));
        WORST(f->free_state(f->c, &state));
        return state == NULL && again == NULL ? worst : fmi2Fatal;  /* freeing sets NULL */
    }
    if (strcmp(how, "short-serialize") == 0) {
        f->state_size(f->c, state, &size);
        return f->serialize(f->c, state, bytes, size - 1);
    }
    if (strcmp(how, "null-set") == 0)
        return f->set_state(f->c, NULL);
    if (strcmp(how, "freed-set") == 0) {
        void *freed = state;
        f->free_state(f->c, &state);
        return f->set_state(f->c, freed);
    }
    void *bad = garbage;
    if (strcmp(how, "garbage-set") == 0)
        return f->set_state(f->c, bad);
    if (strcmp(how, "garbage-size") == 0)
        return f->state_size(f->c, bad, &size);
    if (strcmp(how, "garbage-serialize") == 0)
        return f->serialize(f->c, bad, bytes, 16);
    if (strcmp(how, "garbage-free") == 0)
        return f->free_state(f->c, &bad);
#undef WORST
    return fmi2Pending;  /* no such HOW */
}

static void free_twice(struct fmu *f)
{
    fmi2Component freed = f->c;
    f->free_instance(freed);
    f->free_instance(freed);
    f->c = NULL;
    say("free twice", f->do_step(freed, 0.0, 0.002, 1));
}

static void bad_string(struct fmu *f, fmi2ValueReference vr)
{
    const char *value = "caf\xe9";  /* Latin-1 */
    say("bad string", f->set_string(f->c, &vr, 1, &value));
}

static void read_sources(int fmu)
{
    struct fmu *f = &fmus[fmu];
    for (int i = 0; i < n_links; i++)
        if (links[i].source == fmu)
            check(f->get_real(f->c, &links[i].source_vr, 1, &links[i].value), "fmi2GetReal");
}

static void set_inputs(int fmu)
{
    struct fmu *f = &fmus[fmu];
    for (int i = 0; i < n_links; i++)
        if (links[i].target == fmu)
            check(f->set_real(f->c, &links[i].target_vr, 1, &links[i].value), "fmi2SetReal");
}

static void print_row(long k)
{
    printf("%ld", k);
    for (int i = 0; i < n_outputs; i++) {
        struct fmu *f = &fmus[outputs[i].source];
        double v;
        check(f->get_real(f->c, &outputs[i].source_vr, 1, &v), "fmi2GetReal");
        printf(" %.17g", v);
    }
    putchar('\n');
}

static void run(double t0, double h, long steps, double stop)
{
    for (int i = 0; i < n_fmus; i++) {
        check(fmus[i].setup(fmus[i].c, 0, 0.0, t0, 1, stop), "fmi2SetupExperiment");
        check(fmus[i].enter(fmus[i].c), "fmi2EnterInitializationMode");
    }
    for (int i = 0; i < n_fmus; i++)
        read_sources(i);
    for (int i = 0; i < n_fmus; i++) {
        set_inputs(i);
        check(fmus[i].exit(fmus[i].c), "fmi2ExitInitializationMode");
        read_sources(i);
    }
    for (long k = 0; k < steps; k++) {
        double t = t0 + k * h;  /* never accumulated, as the master's t_k */
        for (int i = 0; i < n_fmus; i++) {
            set_inputs(i);
            check(fmus[i].do_step(fmus[i].c, t, h, 1), "fmi2DoStep");
            read_sources(i);
        }
        print_row(k);
    }
    for (int i = 0; i < n_fmus; i++)
        check(fmus[i].terminate(fmus[i].c), "fmi2Terminate");
}

static int valid(int fmu)
{
    return fmu >= 0 && fmu < n_fmus;
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: native_host PLAN\n");
        return 2;
    }
    FILE *plan = fopen(argv[1], "r");
    if (plan == NULL) {
        perror(argv[1]);
        return 2;
    }
    struct sigaction sigint_before, sigint_after;
    sigaction(SIGINT, NULL, &sigint_before);
    printf("python in the process before loading: %s\n",
           dlsym(RTLD_DEFAULT, "Py_IsInitialized") ? "yes" : "no");
    fflush(stdout);
    char line[8192], a[4096], b[256], text[4096];
    int i, j, n;
    unsigned int vr, vr2;
    double x, y, z;
    long steps;
    int leave = 0;
    while (fgets(line, sizeof line, plan) != NULL) {
        line[strcspn(line, "\n")] = '\0';
        if (strncmp(line, "fmu ", 4) != 0)
            instantiate_pending();
        if (strcmp(line, "threads") == 0 && n_fmus == 0) {
            threads = 1;
        } else if (sscanf(line, "fmu %4095s %255s %4095s", a, b, text) == 3 && n_fmus < MAX_FMUS) {
            load(a, b, text);
        } else if (sscanf(line, "real %d %u %lf", &i, &vr, &x) == 3 && valid(i)) {
            check(fmus[i].set_real(fmus[i].c, &vr, 1, &x), "fmi2SetReal");
        } else if (sscanf(line, "integer %d %u %d", &i, &vr, &j) == 3 && valid(i)) {
            check(fmus[i].set_integer(fmus[i].c, &vr, 1, &j), "fmi2SetInteger");
        } else if (sscanf(line, "boolean %d %u %d", &i, &vr, &j) == 3 && valid(i)) {
            check(fmus[i].set_boolean(fmus[i].c, &vr, 1, &j), "fmi2SetBoolean");
        } else if (sscanf(line, "string %d %u %n", &i, &vr, &n) == 2 && valid(i)) {
            const char *value = line + n;
            check(fmus[i].set_string(fmus[i].c, &vr, 1, &value), "fmi2SetString");
        } else if (sscanf(line, "connect %d %u %d %u", &i, &vr, &j, &vr2) == 4 && valid(i)
                   && valid(j) && n_links < MAX_LINKS) {
            links[n_links++] = (struct link){i, j, vr, vr2, 0.0};
        } else if (sscanf(line, "output %d %u", &i, &vr) == 2 && valid(i)
                   && n_outputs < MAX_LINKS) {
            outputs[n_outputs++] = (struct link){i, -1, vr, 0, 0.0};
        } else if (sscanf(line, "run %lf %lf %ld %lf", &x, &y, &steps, &z) == 4) {
            run(x, y, steps, z);
        } else if (sscanf(line, "null-calls %d", &i) == 1 && valid(i)) {
            null_calls(&fmus[i]);
        } else if (sscanf(line, "instantiate %d %255s", &i, b) == 2 && valid(i)) {
            instantiate_again(&fmus[i], b);
        } else if (sscanf(line, "init %d", &i) == 1 && valid(i)) {
            initialise(&fmus[i]);
        } else if (sscanf(line, "step %d %lf %lf", &i, &x, &y) == 3 && valid(i)) {
            char what[128];
            snprintf(what, sizeof what, "step %.17g %.17g", x, y);
            say(what, fmus[i].do_step(fmus[i].c, x, y, 1));
        } else if (sscanf(line, "race %d %255s %ld %u", &i, b, &steps, &vr) == 4 && valid(i)) {
            race_on(&fmus[i], b, steps, vr);
        } else if (sscanf(line, "reentrant %d %u", &i, &vr) == 2 && valid(i)) {
            reenter_vr = vr;
            reenter = &fmus[i];
        } else if (sscanf(line, "reentrant-free %d", &i) == 1 && valid(i)) {
            reenter_free = 1;
            reenter = &fmus[i];
        } else if (sscanf(line, "null-arrays %d", &i) == 1 && valid(i)) {
            null_arrays(&fmus[i]);
        } else if (sscanf(line, "states %d %255s", &i, b) == 2 && valid(i)) {
            snprintf(text, sizeof text, "states %s", b);
            say(text, states(&fmus[i], b));
        } else if (sscanf(line, "free-twice %d", &i) == 1 && valid(i)) {
            free_twice(&fmus[i]);
        } else if (sscanf(line, "bad-string %d %u", &i, &vr) == 2 && valid(i)) {
            bad_string(&fmus[i], vr);
        } else if (strcmp(line, "leave") == 0) {
            leave = 1;
        } else {
            fprintf(stderr, "bad plan line: %s\n", line);
            return 2;
        }
    }
    fclose(plan);
    instantiate_pending();
    if (reenter_status >= 0)
        say("reentrant", (fmi2Status)reenter_status);
    sigaction(SIGINT, NULL, &sigint_after);
    printf("SIGINT: %s\n",
           sigint_after.sa_handler == sigint_before.sa_handler ? "unchanged" : "changed");
    for (i = 0; i < n_fmus && !leave; i++)
        if (fmus[i].c != NULL)
            fmus[i].free_instance(fmus[i].c);
    return 0;
}
