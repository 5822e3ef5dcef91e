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
 *                            no-resources (a folder that is not there), null-name or ok;
 *                            prints "instantiate HOW: NULL|instance" (an instance is freed)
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

static void logger(void *env, const char *instance, fmi2Status status, const char *category,
                   const char *format, ...)
{
    (void)env;
    (void)instance;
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
    fmi2Component c = f->instantiate(name, 1, f->guid, resources, &callbacks, 0, 1);
    printf("instantiate %s: %s\n", how, c == NULL ? "NULL" : "instance");
    if (c != NULL)
        f->free_instance(c);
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
        } else if (strcmp(line, "leave") == 0) {
            leave = 1;
        } else {
            fprintf(stderr, "bad plan line: %s\n", line);
            return 2;
        }
    }
    fclose(plan);
    instantiate_pending();
    sigaction(SIGINT, NULL, &sigint_after);
    printf("SIGINT: %s\n",
           sigint_after.sa_handler == sigint_before.sa_handler ? "unchanged" : "changed");
    for (i = 0; i < n_fmus && !leave; i++)
        fmus[i].free_instance(fmus[i].c);
    return 0;
}
