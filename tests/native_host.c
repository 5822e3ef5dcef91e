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
 *
 * Prints "python in the process before loading: yes|no", then a line "k v..." per step
 * (%.17g, exact), then "SIGINT: unchanged|changed" (whether the FMUs left Ctrl-C alone).
 * Every message an FMU logs goes to stderr as "log STATUS CATEGORY: TEXT".
 * Exit status: 0 done, 2 bad plan, 3 fmi2Instantiate returned NULL, 4 a call returned
 * fmi2Error or worse, 5 an FMU's library or function is missing.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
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

static void load(const char *dir, const char *id, const char *guid)
{
    char path[4096], resources[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "cannot load %s: %s\n", path, dlerror());
        exit(5);
    }
    struct fmu *f = &fmus[n_fmus];
    instantiate_fn instantiate = (instantiate_fn)symbol(lib, "fmi2Instantiate");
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
    f->c = instantiate(id, 1 /* fmi2CoSimulation */, guid, resources, &callbacks, 0, 1);
    if (f->c == NULL) {
        fprintf(stderr, "fmi2Instantiate of %s returned NULL\n", id);
        exit(3);
    }
    n_fmus++;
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
        if (sscanf(line, "fmu %4095s %255s %4095s", a, b, text) == 3 && n_fmus < MAX_FMUS) {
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
        } else if (strcmp(line, "leave") == 0) {
            leave = 1;
        } else {
            fprintf(stderr, "bad plan line: %s\n", line);
            return 2;
        }
    }
    fclose(plan);
    sigaction(SIGINT, NULL, &sigint_after);
    printf("SIGINT: %s\n",
           sigint_after.sa_handler == sigint_before.sa_handler ? "unchanged" : "changed");
    for (i = 0; i < n_fmus && !leave; i++)
        fmus[i].free_instance(fmus[i].c);
    return 0;
}
