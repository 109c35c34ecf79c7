/* Minimal FMI 2.0 co-simulation host: dlopen, instantiate, set, step, print; no Python.
 * argv: library resources-uri guid mode t_end h outputs(vr,vr,..) [r|i|b|s:vr=value]...
 *   [bad:r|i:vr=value] [f:vr]
 * mode run:    an instance with the bad values (if any) first: its status, then free it;
 *              then one with the good values, stepped to t_end, never terminated or freed
 * mode fsm:    the state machine's refusals, a double free, a Discard and its status
 * mode cycles: instantiate/initialize/step/free N times, resident memory along the way
 * mode kill | stop: one doStep of t_end, during which a thread sends SIGKILL | SIGSTOP to the
 *              model process after 1 s; its status; then a new instance runs (ROW lines)
 * mode many:N: N instances initialized, stepped round-robin to t_end; their model processes
 * mode orphan: an instance initialized, its model process's pid printed; then sleep */
#include <dirent.h>
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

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

static int n_logged;
/* a logger that reads its category (a NULL category would crash it) */
static void logger(void *env, const char *name, fmi2Status status, const char *category,
                   const char *message, ...) {
    n_logged++;
    fprintf(stderr, "LOG %d [%s] (%zu) %s: %s\n", (int)status, category, strlen(category),
            name, message);
}

static void *lib;
static void *sym(const char *name) {
    void *f = dlsym(lib, name);
    if (!f) { fprintf(stderr, "missing %s\n", name); exit(2); }
    return f;
}

typedef fmi2Status (*status_fn)();
static fmi2Component (*instantiate)(const char *, int, const char *, const char *,
                                    const fmi2CallbackFunctions *, int, int);
static fmi2Status (*setup)(fmi2Component, int, double, double, int, double);
static fmi2Status (*enter)(fmi2Component), (*exit_init)(fmi2Component);
static fmi2Status (*set_real)(fmi2Component, const fmi2ValueReference *, size_t, const double *);
static fmi2Status (*set_int)(fmi2Component, const fmi2ValueReference *, size_t, const int *);
static fmi2Status (*set_bool)(fmi2Component, const fmi2ValueReference *, size_t, const int *);
static fmi2Status (*set_str)(fmi2Component, const fmi2ValueReference *, size_t,
                             const char *const *);
static fmi2Status (*get_real)(fmi2Component, const fmi2ValueReference *, size_t, double *);
static fmi2Status (*do_step)(fmi2Component, double, double, int);
static fmi2Status (*terminate)(fmi2Component);
static fmi2Status (*real_status)(fmi2Component, int, double *);
static fmi2Status (*bool_status)(fmi2Component, int, int *);
static fmi2Status (*get_state)(fmi2Component, void **);
static fmi2Status (*set_state)(fmi2Component, void *);
static fmi2Status (*free_state)(fmi2Component, void **);
static void (*free_instance)(fmi2Component);

static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
static const char *uri, *guid;

static int set_values(fmi2Component c, int argc, char **argv, int first, const char *prefix) {
    size_t np = strlen(prefix);
    for (int i = first; i < argc; i++) {
        if (strncmp(argv[i], prefix, np) != 0) continue;
        const char *item = argv[i] + np;
        if (item[1] != ':') continue;
        fmi2ValueReference vr = (fmi2ValueReference)atoi(item + 2);
        const char *value = strchr(item, '=') + 1;
        fmi2Status s;
        if (item[0] == 'r') { double v = atof(value); s = set_real(c, &vr, 1, &v); }
        else if (item[0] == 'i') { int v = atoi(value); s = set_int(c, &vr, 1, &v); }
        else if (item[0] == 'b') { int v = atoi(value); s = set_bool(c, &vr, 1, &v); }
        else if (item[0] == 's') s = set_str(c, &vr, 1, &value);
        else continue;
        if (s != fmi2OK) return s;
    }
    return fmi2OK;
}

static fmi2Component initialized(const char *name, int argc, char **argv, int bad,
                                 fmi2Status *status) {
    fmi2Component c = instantiate(name, 1, guid, uri, &cb, 0, 0);   /* logging off */
    if (!c) { *status = fmi2Fatal; return NULL; }
    *status = setup(c, 0, 0.0, 0.0, 0, 0.0);
    if (*status == fmi2OK) *status = set_values(c, argc, argv, 8, "");
    if (*status == fmi2OK && bad) *status = set_values(c, argc, argv, 8, "bad:");
    if (*status == fmi2OK) *status = enter(c);
    if (*status == fmi2OK) *status = exit_init(c);
    return c;
}

/* The pids of this process's children (the model processes). */
static int children(int *pids, int max) {
    int n = 0;
    DIR *d = opendir("/proc");
    struct dirent *e;
    while (d && (e = readdir(d)) && n < max) {
        char path[300], buf[512];
        snprintf(path, sizeof path, "/proc/%s/stat", e->d_name);
        FILE *f = fopen(path, "r");
        if (!f) continue;
        size_t k = fread(buf, 1, sizeof buf - 1, f);
        fclose(f);
        buf[k] = 0;
        char *close_paren = strrchr(buf, ')');
        int ppid = 0;
        char state;
        if (close_paren && sscanf(close_paren + 2, "%c %d", &state, &ppid) == 2 &&
            ppid == getpid())
            pids[n++] = atoi(e->d_name);
    }
    if (d) closedir(d);
    return n;
}

static int signal_to_send;
static void *send_signal_later(void *unused) {
    (void)unused;
    sleep(1);
    int pids[64], n = children(pids, 64);
    for (int i = 0; i < n; i++) kill(pids[i], signal_to_send);
    printf("SIGNALLED %d\n", n);
    fflush(stdout);
    return NULL;
}

static void print_rows(fmi2Component c, int n_steps, double h, const fmi2ValueReference *out,
                       size_t n_out) {
    double y[64], t = 0.0;
    for (int k = 0; k < n_steps; k++) {    /* communication points as fmpy makes them */
        double next = (k + 1) * h;
        fmi2Status s = do_step(c, t, next - t, 1);
        if (s != fmi2OK) { printf("STEP %d\n", (int)s); return; }
        t = next;
        get_real(c, out, n_out, y);
        printf("ROW %.17g", t);
        for (size_t j = 0; j < n_out; j++) printf(",%.17g", y[j]);
        printf("\n");
    }
}

static long resident_kb(void) {
    long pages = 0, rss = 0;
    FILE *f = fopen("/proc/self/statm", "r");
    if (f) { if (fscanf(f, "%ld %ld", &pages, &rss) != 2) rss = 0; fclose(f); }
    return rss * 4;
}

int main(int argc, char **argv) {
    if (argc < 8) return 2;
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    uri = argv[2];
    guid = argv[3];
    const char *mode = argv[4];
    double t_end = atof(argv[5]), h = atof(argv[6]);
    fmi2ValueReference out[64], f_vr = 0;
    size_t n_out = 0;
    for (char *tok = strtok(argv[7], ","); tok && n_out < 64; tok = strtok(NULL, ","))
        out[n_out++] = (fmi2ValueReference)atoi(tok);
    int bad = 0;
    for (int i = 8; i < argc; i++) {
        if (strncmp(argv[i], "bad:", 4) == 0) bad = 1;
        if (strncmp(argv[i], "f:", 2) == 0) f_vr = (fmi2ValueReference)atoi(argv[i] + 2);
    }
    *(void **)&instantiate = sym("fmi2Instantiate");
    *(void **)&setup = sym("fmi2SetupExperiment");
    *(void **)&enter = sym("fmi2EnterInitializationMode");
    *(void **)&exit_init = sym("fmi2ExitInitializationMode");
    *(void **)&set_real = sym("fmi2SetReal");
    *(void **)&set_int = sym("fmi2SetInteger");
    *(void **)&set_bool = sym("fmi2SetBoolean");
    *(void **)&set_str = sym("fmi2SetString");
    *(void **)&get_real = sym("fmi2GetReal");
    *(void **)&do_step = sym("fmi2DoStep");
    *(void **)&terminate = sym("fmi2Terminate");
    *(void **)&real_status = sym("fmi2GetRealStatus");
    *(void **)&bool_status = sym("fmi2GetBooleanStatus");
    *(void **)&get_state = sym("fmi2GetFMUstate");
    *(void **)&set_state = sym("fmi2SetFMUstate");
    *(void **)&free_state = sym("fmi2FreeFMUstate");
    *(void **)&free_instance = sym("fmi2FreeInstance");
    fmi2Status s;
    int n_steps = (int)(t_end / h + 0.5);

    if (strcmp(mode, "run") == 0) {
        if (bad) {
            fmi2Component a = initialized("bad", argc, argv, 1, &s);
            printf("BAD %d\n", (int)s);
            free_instance(a);
        }
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        fmi2Component c = initialized("good", argc, argv, 0, &s);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        if (s != fmi2OK) { printf("GOOD init %d\n", (int)s); return 3; }
        printf("INIT_SECONDS %.3f\n", (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec));
        print_rows(c, n_steps, h, out, n_out);
        return 0;       /* neither fmi2Terminate nor fmi2FreeInstance: the exit must be clean */
    }

    if (strcmp(mode, "fsm") == 0) {
        double y, inf = INFINITY;
        fmi2Component c = instantiate("fsm", 1, guid, uri, &cb, 0, 0);
        printf("step_before_init %d\n", (int)do_step(c, 0.0, h, 1));
        printf("exit_before_enter %d\n", (int)exit_init(c));
        setup(c, 0, 0.0, 0.0, 0, 0.0);
        set_values(c, argc, argv, 8, "");
        enter(c);
        printf("setup_in_init_mode %d\n", (int)setup(c, 0, 0.0, 0.0, 0, 0.0));
        printf("init %d\n", (int)exit_init(c));
        printf("step_h_inf %d\n", (int)do_step(c, 0.0, inf, 1));
        printf("step_h_nan %d\n", (int)do_step(c, 0.0, NAN, 1));
        printf("step_h_negative %d\n", (int)do_step(c, 0.0, -h, 1));
        printf("set_output %d\n", (int)set_real(c, out, 1, &h));
        double t = 0.0;
        void *saved = NULL;
        printf("get_state %d\n", (int)get_state(c, &saved));
        double F = 5.0;
        set_real(c, &f_vr, 1, &F);       /* one Newton iteration cannot follow a load */
        printf("starved_step %d\n", (int)do_step(c, t, h, 1));
        int terminated = 0;
        y = -1.0;
        s = real_status(c, 2, &y);
        printf("last_successful_time %d %.17g\n", (int)s, y);
        s = bool_status(c, 3, &terminated);
        printf("terminated_status %d %d\n", (int)s, terminated);
        printf("step_after_discard %d\n", (int)do_step(c, t, h, 1));
        printf("set_state %d\n", (int)set_state(c, saved));
        F = 0.0;
        set_real(c, &f_vr, 1, &F);
        printf("step_after_rollback %d\n", (int)do_step(c, t, h, 1));
        free_state(c, &saved);
        printf("terminate %d\n", (int)terminate(c));
        printf("step_after_terminate %d\n", (int)do_step(c, t + h, h, 1));
        printf("get_after_terminate %d\n", (int)get_real(c, out, 1, &y));
        free_instance(c);
        free_instance(c);                /* a double free is harmless */
        printf("double_free done\n");
        printf("logged %d\n", n_logged);
        return 0;
    }

    if (strcmp(mode, "kill") == 0 || strcmp(mode, "stop") == 0) {
        fmi2Component a = initialized("victim", argc, argv, 0, &s);
        if (s != fmi2OK) { printf("victim init %d\n", (int)s); return 3; }
        signal_to_send = strcmp(mode, "kill") == 0 ? SIGKILL : SIGSTOP;
        pthread_t thread;
        pthread_create(&thread, NULL, send_signal_later, NULL);
        printf("LONG_STEP %d\n", (int)do_step(a, 0.0, 1000.0, 1));
        pthread_join(thread, NULL);
        double y;
        printf("GET_AFTER %d\n", (int)get_real(a, out, 1, &y));
        free_instance(a);
        int pids[64];
        printf("CHILDREN_AFTER_FREE %d\n", children(pids, 64));
        fmi2Component b = initialized("fresh", argc, argv, 0, &s);
        printf("FRESH %d\n", (int)s);
        print_rows(b, (int)(0.1 / h + 0.5), h, out, n_out);
        free_instance(b);
        return 0;
    }

    if (strncmp(mode, "many:", 5) == 0) {
        int n = atoi(mode + 5), pids[256];
        fmi2Component cs[256];
        for (int k = 0; k < n; k++) {
            char name[32];
            snprintf(name, sizeof name, "rod%d", k);
            cs[k] = initialized(name, argc, argv, 0, &s);
            if (s != fmi2OK) { printf("instance %d init %d\n", k, (int)s); return 3; }
        }
        printf("CHILDREN %d\n", children(pids, 256));
        double t = 0.0, y[64];
        for (int j = 0; j < n_steps; j++, t += h)
            for (int k = 0; k < n; k++)
                if ((s = do_step(cs[k], t, h, 1)) != fmi2OK) { printf("STEP %d\n", s); return 3; }
        for (int k = 0; k < n; k++) {
            get_real(cs[k], out, n_out, y);
            printf("LAST %d", k);
            for (size_t j = 0; j < n_out; j++) printf(",%.17g", y[j]);
            printf("\n");
            free_instance(cs[k]);
        }
        printf("CHILDREN_AFTER_FREE %d\n", children(pids, 256));
        return 0;
    }

    if (strcmp(mode, "orphan") == 0) {
        fmi2Component c = initialized("orphan", argc, argv, 0, &s);
        int pids[8];
        printf("INIT %d CHILD %d\n", (int)s, children(pids, 8) == 1 ? pids[0] : -1);
        fflush(stdout);
        (void)c;
        sleep(600);
        return 0;
    }

    if (strncmp(mode, "cycles:", 7) == 0) {
        int n = atoi(mode + 7);
        double t;
        for (int k = 1; k <= n; k++) {
            fmi2Component c = initialized("cycle", argc, argv, 0, &s);
            if (s != fmi2OK) { printf("cycle %d init %d\n", k, (int)s); return 3; }
            t = 0.0;
            for (int j = 0; j < n_steps; j++, t += h) do_step(c, t, h, 1);
            terminate(c);
            free_instance(c);
            int pids[8];
            if (k % 10 == 0 || k == n) printf("RSS %d %ld %d\n", k, resident_kb(),
                                              children(pids, 8));
        }
        return 0;
    }
    return 2;
}
