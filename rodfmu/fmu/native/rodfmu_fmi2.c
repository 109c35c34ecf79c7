/* RodFMU's FMI 2.0 co-simulation face (binaries/linux64/RodFMU.so). Links libc only.
 *
 * Each fmi2Instantiate starts the model process: the frozen runtime shipped in
 * resources/runtime/ (its own CPython, numpy, numba and kernels; rodfmu/fmu/runtime.py),
 * connected by a socket pair on its fd 3. Every FMI call becomes one request and one
 * reply (rodfmu/fmu/protocol.py). So the host's own Python, if it has one, never matters,
 * and a crash of the model cannot take the host down:
 *   - the child's death (a signal, out of memory, an exit) during any call gives fmi2Error
 *     with what happened; the instance is then in state "error", fmi2Reset starts a new
 *     model process and fmi2FreeInstance reaps it;
 *   - a call that gets no reply within RODFMU_CALL_TIMEOUT seconds (default 600) kills the
 *     child: fmi2Error, as above;
 *   - a host that exits or is killed without fmi2FreeInstance closes the socket: the
 *     child's watchdog ends it.
 * The FMI state machine lives here (calls out of order are refused with fmi2Error and a
 * message), and so do FMU states' headers; warnings and errors always reach the logger
 * (with a category), debug messages follow loggingOn and fmi2SetDebugLogging. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "fmi2_types.h"
#include "rodfmu_build.h"   /* generated at build: GUID, build id, the kernels' manifest hash */

extern char **environ;

enum fsm {
    S_INSTANTIATED, S_INITIALIZATION, S_STEP_COMPLETE, S_STEP_FAILED, S_TERMINATED, S_ERROR,
    S_FATAL, S_COUNT
};
static const char *const FSM_NAME[S_COUNT] = {
    "instantiated", "initialization mode", "step complete", "step failed (after a Discard)",
    "terminated", "error", "fatal"};

/* rodfmu/fmu/protocol.py: the requests and value types */
enum op { OP_NEW = 1, OP_CALL, OP_SETUP, OP_GET, OP_SET, OP_STEP, OP_GET_STATE, OP_SET_STATE,
          OP_FREE_STATE, OP_STATE_BYTES, OP_STATE_FROM_BYTES, OP_QUIT };
typedef enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING } value_type;
#define STATUS_NOTE (-1)                /* a note frame: log messages now, the reply follows */
#define NOTICE_CATEGORY "logNotice"     /* notices of waits: sent with debug logging off too */

#define ANY_BUT_FATAL ((1u << S_FATAL) - 1u)
#define BIT(s) (1u << (s))
#define MAX_CATEGORIES 32
#define MAX_FRAME (1u << 30)
#define STATE_MAGIC 0x52464d55u             /* a live FMU state of this face ("RFMU") */
#define BLOB_HEADER "RodFMU-face-state-3"   /* the header is checksummed (CRC-32) */
#define RUNTIME "runtime/rodfmu-runtime/rodfmu-runtime"
#define KERNELS "kernels"
#define DEFAULT_TIMEOUT 600.0               /* s: a call without reply ends the child */
#define DEFAULT_SPIN_US 200.0               /* us: RODFMU_SPIN_US, see await_reply */

typedef struct state_box {
    uint32_t magic;
    struct state_box *next, *prev;
    struct component *owner;
    uint64_t handle;        /* the child's name for the state */
    unsigned generation;    /* the model process it lives in */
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
    char *resources;                    /* the resource folder (decoded fmuResourceLocation) */
    int visible;
    double start_time, last_time;
    int terminated;                     /* fmi2Terminated status: the slave cannot go on */
    char **strings;                     /* the last fmi2GetString's values */
    size_t n_strings;
    state_box *states;                  /* FMU states taken from this instance */
    fmi2ValueReference *out_vr;         /* the Real outputs, and their values after the last */
    double *out_value;                  /* fmi2DoStep (sent with its reply) */
    size_t n_out;
    int out_valid;                      /* the values are current */
    pid_t pid;                          /* the model process, 0 = none */
    int sock;                           /* our end of its socket, -1 = none */
    unsigned generation;                /* incremented with every model process */
    double took[OP_QUIT + 1];           /* s: how long the last request of each kind took */
    double step_rate;                   /* s of wait per s of communication step (doStep) */
    double spin, spin_checked;          /* s of watching for a reply, and when it was decided */
} component;

static component *live;                 /* instances of this face, for a harmless double free */
static pthread_mutex_t live_lock = PTHREAD_MUTEX_INITIALIZER;

/* --- logging ---------------------------------------------------------------------------------- */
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

/* Warnings and worse always reach the logger. So do notices of a wait ("computing the base
 * state ...": information a host should show while it waits, not debug output) while debug
 * logging is off; with it on they follow its categories, as debug messages do. */
static int wanted(const component *c, fmi2Status s, const char *category) {
    if (s >= fmi2Warning) return 1;
    if (!c->debug) return strcmp(category, NOTICE_CATEGORY) == 0;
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

/* --- request and reply buffers ----------------------------------------------------------------- */
typedef struct { unsigned char *p; size_t n, cap; int failed; } buf;

static void put(buf *b, const void *data, size_t n) {
    if (b->failed) return;
    if (b->n + n > b->cap) {
        size_t cap = b->cap ? b->cap : 256;
        while (cap < b->n + n) cap *= 2;
        unsigned char *p = realloc(b->p, cap);
        if (p == NULL) { b->failed = 1; return; }
        b->p = p;
        b->cap = cap;
    }
    memcpy(b->p + b->n, data, n);
    b->n += n;
}
static void put_u8(buf *b, unsigned v) { unsigned char x = (unsigned char)v; put(b, &x, 1); }
/* A request: 4 bytes for its length (rpc fills them in, to send the frame at once), its op. */
static void request(buf *b, enum op op) { put(b, "\0\0\0\0", 4); put_u8(b, op); }
static void put_u32(buf *b, uint32_t v) {
    unsigned char x[4] = {(unsigned char)v, (unsigned char)(v >> 8), (unsigned char)(v >> 16),
                          (unsigned char)(v >> 24)};
    put(b, x, 4);
}
static void put_u64(buf *b, uint64_t v) { put_u32(b, (uint32_t)v); put_u32(b, (uint32_t)(v >> 32)); }
static void put_f64(buf *b, double v) { uint64_t u; memcpy(&u, &v, 8); put_u64(b, u); }
static void put_str(buf *b, const char *s) {
    size_t n = s ? strlen(s) : 0;
    put_u32(b, (uint32_t)n);
    put(b, s, n);
}

typedef struct { const unsigned char *p; size_t n, at; int bad; } reader;

static const unsigned char *take(reader *r, size_t n) {
    if (r->bad || r->at + n > r->n) { r->bad = 1; return NULL; }
    const unsigned char *q = r->p + r->at;
    r->at += n;
    return q;
}
static uint32_t get_u32(reader *r) {
    const unsigned char *q = take(r, 4);
    return q ? (uint32_t)q[0] | (uint32_t)q[1] << 8 | (uint32_t)q[2] << 16 | (uint32_t)q[3] << 24
             : 0;
}
static uint64_t get_u64(reader *r) { uint64_t lo = get_u32(r); return lo | (uint64_t)get_u32(r) << 32; }
static double get_f64(reader *r) { uint64_t u = get_u64(r); double v; memcpy(&v, &u, 8); return v; }
static const char *get_raw(reader *r, size_t *n) {     /* not NUL-terminated */
    *n = get_u32(r);
    return (const char *)take(r, *n);
}
static char *get_str(reader *r) {                       /* malloc'ed, NUL-terminated */
    size_t n;
    const char *s = get_raw(r, &n);
    if (s == NULL) return NULL;
    char *out = malloc(n + 1);
    if (out) { memcpy(out, s, n); out[n] = '\0'; }
    return out;
}

/* --- the model process --------------------------------------------------------------------------- */
static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static double call_timeout(void) {
    const char *text = getenv("RODFMU_CALL_TIMEOUT");
    double t = text ? strtod(text, NULL) : 0.0;
    return t > 0 && isfinite(t) ? t : DEFAULT_TIMEOUT;
}

/* The CPUs this process may use: its affinity mask, capped by its cgroup's CPU quota
 * (cgroup v2 cpu.max "quota period", rounded up; "max" or unreadable: no cap). A container
 * given one CPU's worth of time on a large machine would otherwise spin on a quota. */
static int usable_cpus(void) {
    cpu_set_t set;
    if (sched_getaffinity(0, sizeof set, &set) != 0) return 0;
    int cpus = CPU_COUNT(&set);
    char path[600] = "/sys/fs/cgroup/cpu.max", line[512];
    FILE *f = fopen("/proc/self/cgroup", "r");
    if (f != NULL) {
        while (fgets(line, sizeof line, f) != NULL)
            if (strncmp(line, "0::", 3) == 0) {
                line[strcspn(line, "\n")] = 0;
                snprintf(path, sizeof path, "/sys/fs/cgroup%s/cpu.max", line + 3);
            }
        fclose(f);
    }
    f = fopen(path, "r");
    if (f == NULL) f = fopen("/sys/fs/cgroup/cpu.max", "r");
    if (f != NULL) {
        long quota = 0, period = 0;
        if (fscanf(f, "%ld %ld", &quota, &period) == 2 && quota > 0 && period > 0) {
            long cap = (quota + period - 1) / period;
            if (cap < cpus) cpus = (int)cap;
        }
        fclose(f);
    }
    return cpus;
}

/* Whether a core is idle for watching a socket: at least two usable CPUs, and no more
 * runnable tasks than those, counting the caller and the model process it has just woken
 * (the fourth field of /proc/loadavg counts the machine's runnable tasks now; read as
 * integers only, whatever the host's locale; the least of three reads a few microseconds
 * apart, which leaves out a task runnable for an instant and leans the rule toward
 * watching). The 1-minute load average would count this pair's own work too: on 2 CPUs a
 * co-simulation alone pushed it to 1 and switched the watching off after a minute. In a
 * container the count is the whole machine's (a busy host stops the watching). The model
 * process applies the same rule (runtime.py). Unreadable: no. */
static int spare_core(void) {
    int cpus = usable_cpus(), least = -1;
    if (cpus < 2) return 0;
    for (int i = 0; i < 3; i++) {
        FILE *f = fopen("/proc/loadavg", "r");
        if (f == NULL) return 0;
        int running = 0;
        int n = fscanf(f, "%*s %*s %*s %d", &running);
        fclose(f);
        if (n != 1) return 0;
        if (least < 0 || running < least) least = running;
    }
    return least <= cpus;
}

/* How long to watch the socket for a reply without blocking [s]. RODFMU_SPIN_US set: that
 * many microseconds (0: always block at once). Unset: DEFAULT_SPIN_US while a core is spare,
 * else 0, looked at once a second: on a busy machine the watching takes a core from the
 * model process or the host and costs more than the wake-up it saves (measured at load 5 on
 * 2 cores: 1.55x the Python API per doStep with it, 1.24x without). With the pair alone on 2
 * cores watching pays (bench_fmu.py --steady, four runs: 1.09-1.15x against 1.13-1.18x for a
 * face that blocked), which an earlier measurement at load 0.6 (1.39x against 1.23x) did not
 * show; its conditions are not known any more. */
static double spin_seconds(component *c) {
    const char *text = getenv("RODFMU_SPIN_US");
    if (text != NULL) {
        double us = strtod(text, NULL);
        return us >= 0 && isfinite(us) ? (us < 1e6 ? us : 1e6) * 1e-6 : 0.0;
    }
    double t = now();
    if (t - c->spin_checked > 1.0) {
        c->spin_checked = t;
        c->spin = spare_core() ? DEFAULT_SPIN_US * 1e-6 : 0.0;
    }
    return c->spin;
}

/* The child's environment: the host's, less what would make its Python someone else's. */
static char **child_environment(void) {
    size_t n = 0;
    for (char **e = environ; e && *e; e++) n++;
    char **out = calloc(n + 1, sizeof *out);
    if (out == NULL) return NULL;
    size_t k = 0;
    for (char **e = environ; e && *e; e++)
        if (strncmp(*e, "PYTHON", 6) && strncmp(*e, "LD_PRELOAD=", 11) &&
            strncmp(*e, "LD_LIBRARY_PATH=", 16) && strncmp(*e, "NUMBA_", 6))
            out[k++] = *e;
    return out;
}

/* Why the child is gone (it has exited, or is killed now), reaped. */
static void reap(component *c, char *why, size_t size) {
    if (c->sock >= 0) close(c->sock);
    c->sock = -1;
    if (c->pid <= 0) { snprintf(why, size, "no model process"); return; }
    int status = 0;
    pid_t r = 0;
    for (int i = 0; i < 50 && (r = waitpid(c->pid, &status, WNOHANG)) == 0; i++)
        usleep(20000);                       /* up to 1 s for an exit already under way */
    if (r == 0) {
        kill(c->pid, SIGKILL);
        r = waitpid(c->pid, &status, 0);
    }
    if (r == c->pid && WIFSIGNALED(status))
        snprintf(why, size, "was killed by signal %d (%s)%s", WTERMSIG(status),
                 strsignal(WTERMSIG(status)),
                 WTERMSIG(status) == SIGKILL ? "; out of memory, or killed by a user" : "");
    else if (r == c->pid && WIFEXITED(status))
        snprintf(why, size, "exited with code %d", WEXITSTATUS(status));
    else
        snprintf(why, size, "ended (%s)", r < 0 ? strerror(errno) : "unknown status");
    c->pid = 0;
}

/* Start the model process for c; 0 = started, else the message in why. */
static int spawn_child(component *c, char *why, size_t size) {
    char exe[4096], kernels[4096];
    snprintf(exe, sizeof exe, "%s/%s", c->resources, RUNTIME);
    snprintf(kernels, sizeof kernels, "%s/%s", c->resources, KERNELS);
    if (access(exe, X_OK) != 0) {           /* unzipping may drop the executable bit */
        struct stat st;
        if (stat(exe, &st) != 0) {
            snprintf(why, size, "its runtime %s is missing (%s): is the FMU extracted "
                     "completely?", exe, strerror(errno));
            return -1;
        }
        if (chmod(exe, st.st_mode | S_IXUSR) != 0 || access(exe, X_OK) != 0) {
            snprintf(why, size, "its runtime %s is not executable and cannot be made so (%s); "
                     "extract the FMU where you may write, or chmod +x it", exe,
                     strerror(errno));
            return -1;
        }
    }
    int fds[2];
    if (socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, fds) != 0) {
        snprintf(why, size, "socketpair failed (%s)", strerror(errno));
        return -1;
    }
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_adddup2(&fa, 2, 1);        /* its prints go to the host's stderr */
    posix_spawn_file_actions_adddup2(&fa, fds[1], 3);   /* dup2 clears close-on-exec */
    posix_spawn_file_actions_addclosefrom_np(&fa, 4);   /* none of the host's other files */
    char *argv[] = {exe, "serve", "--fd", "3", "--kernels", kernels, "--manifest",
                    RODFMU_KERNELS_MANIFEST, "--build", RODFMU_BUILD_ID, NULL};
    char **envp = child_environment();
    pid_t pid;
    int err = envp ? posix_spawn(&pid, exe, &fa, NULL, argv, envp) : ENOMEM;
    free(envp);
    posix_spawn_file_actions_destroy(&fa);
    close(fds[1]);
    if (err != 0) {
        close(fds[0]);
        snprintf(why, size, "its runtime %s could not be started (%s)", exe, strerror(err));
        return -1;
    }
    c->pid = pid;
    c->sock = fds[0];
    c->generation++;
    return 0;
}

static int send_all(int fd, const unsigned char *p, size_t n) {
    while (n > 0) {
        ssize_t k = send(fd, p, n, MSG_NOSIGNAL);       /* a dead child must not SIGPIPE us */
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) return -1;
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

/* Wait until a reply expected after about `expected` seconds can be read. A thread blocked in
 * poll() wakes some tens of microseconds after its data arrives (an idle core has to be
 * woken, more slowly on a virtual machine): a small call's round trip was 40 us blocking on
 * both sides and 23 us watching, on an otherwise quiet machine. So, when spin_seconds()
 * allows, the face sleeps through most of what the same call took last time (a reply that
 * comes sooner ends the sleep), then watches the socket without blocking for at most
 * `spin` seconds; a later reply is waited for by recv_all as before. The model process
 * watches for the next request the same way (rodfmu/fmu/runtime.py). */
static void await_reply(int fd, double expected, double spin) {
    if (spin <= 0) return;
    struct pollfd pf = {fd, POLLIN, 0};
    double nap = 0.85 * expected - 60e-6;       /* the kernel's timer slack is 50 us */
    if (nap > 0) {
        struct timespec ts = {(time_t)nap, (long)((nap - (double)(time_t)nap) * 1e9)};
        if (ppoll(&pf, 1, &ts, NULL) != 0) return;      /* readable, or a signal: go on */
    }
    double until = now() + spin;
    do {
        pf.revents = 0;
        if (poll(&pf, 1, 0) != 0) return;
    } while (now() < until);
}

/* 0 = n bytes read; -1 = the peer closed or failed; -2 = no data before the deadline */
static int recv_all(int fd, unsigned char *p, size_t n, double deadline) {
    while (n > 0) {
        double left = deadline - now();
        if (left <= 0) return -2;
        struct pollfd pf = {fd, POLLIN, 0};
        int r = poll(&pf, 1, left > 3.6e6 ? 3600000 : (int)(left * 1000) + 1);
        if (r < 0 && errno == EINTR) continue;
        if (r == 0) continue;
        if (r < 0) return -1;
        ssize_t k = recv(fd, p, n, 0);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) return -1;
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

/* The model process is gone: say why (fmi2Error), and put the instance in state error. */
static fmi2Status child_lost(component *c, const char *where, const char *what) {
    char why[512];
    if (strcmp(what, "timeout") == 0) {
        kill(c->pid, SIGKILL);
        reap(c, why, sizeof why);
        logf_(c, fmi2Error, "RodFMU: %s: the model process gave no answer within %g s "
              "(RODFMU_CALL_TIMEOUT) and was ended; this instance cannot go on: fmi2Reset "
              "starts a new model process, fmi2FreeInstance ends the instance", where,
              call_timeout());
    } else if (strcmp(what, "garbled") == 0) {
        /* the rest of the call's frames may still be on their way: no later frame can be
         * matched to its request, so the process is ended, not asked again */
        kill(c->pid, SIGKILL);
        reap(c, why, sizeof why);
        logf_(c, fmi2Error, "RodFMU: %s: the model process sent a note this face cannot "
              "read and was ended; this instance cannot go on: fmi2Reset starts a new model "
              "process, fmi2FreeInstance ends the instance", where);
    } else {
        int pid = c->pid;
        reap(c, why, sizeof why);
        logf_(c, fmi2Error, "RodFMU: %s: the model process (pid %d) %s; this instance "
              "cannot go on: fmi2Reset starts a new model process, fmi2FreeInstance ends the "
              "instance", where, pid, why);
    }
    c->fsm = S_ERROR;
    return fmi2Error;
}

/* One frame from the model process: 0 with *body (free it) and *len; else recv_all's code. */
static int recv_frame(int fd, unsigned char **body, uint32_t *len, double deadline) {
    unsigned char head[4];
    int r = recv_all(fd, head, 4, deadline);
    if (r != 0) return r;
    *len = (uint32_t)head[0] | (uint32_t)head[1] << 8 | (uint32_t)head[2] << 16 |
           (uint32_t)head[3] << 24;
    if (*len < 8 || *len > MAX_FRAME) return -1;
    *body = malloc(*len);
    if (*body == NULL) return -1;
    r = recv_all(fd, *body, *len, deadline);
    if (r != 0) free(*body);
    return r;
}

/* The log messages of a reply or note, each to the host's logger if wanted. */
static void forward_logs(component *c, reader *rd) {
    uint32_t n_logs = get_u32(rd);
    for (uint32_t i = 0; i < n_logs && !rd->bad; i++) {
        int st = (int)get_u32(rd);
        char *category = get_str(rd), *text = get_str(rd);
        if (st < fmi2OK || st > fmi2Fatal) st = fmi2Error;
        if (category && text && wanted(c, (fmi2Status)st, category))
            emit(&c->cb, c->name, (fmi2Status)st, category, text);
        free(category);
        free(text);
    }
}

/* Send a request, wait for its reply; forward the log messages of the reply and of the notes
 * before it (as each arrives: a notice of a long wait must come during it). On success *body
 * holds the reply's payload (free it with free(*mem)) and the return value is the reply's
 * status; a lost child gives fmi2Error with its message logged. */
static fmi2Status rpc(component *c, const char *where, buf *req, reader *payload,
                      unsigned char **mem) {
    *mem = NULL;
    if (c->sock < 0) {
        logf_(c, fmi2Error, "RodFMU: %s: this instance has no model process (it ended "
              "earlier); fmi2Reset starts a new one, or fmi2FreeInstance", where);
        free(req->p);
        return fmi2Error;
    }
    if (req->failed) {
        free(req->p);
        logf_(c, fmi2Error, "RodFMU: %s: out of memory", where);
        return fmi2Error;
    }
    /* one frame, one send: its length goes into the 4 bytes request() reserved */
    uint32_t len = (uint32_t)req->n - 4;
    for (int i = 0; i < 4; i++) req->p[i] = (unsigned char)(len >> (8 * i));
    int op = req->n > 4 && req->p[4] <= OP_QUIT ? req->p[4] : 0;
    double sent_at = now(), expected = c->took[op], req_h = 0;
    if (op == OP_STEP && req->n >= 4 + 1 + 16) {      /* a doStep's wait scales with its h */
        memcpy(&req_h, req->p + 4 + 1 + 8, 8);        /* (little-endian, as the x86-64 host) */
        expected = c->step_rate * req_h;
    }
    int sent = send_all(c->sock, req->p, req->n) == 0;
    free(req->p);
    if (!sent) return child_lost(c, where, "closed");
    double deadline = sent_at + call_timeout();
    await_reply(c->sock, expected, spin_seconds(c));
    unsigned char *body;
    reader rd;
    int status;
    do {                                /* notes first, each logged as it comes; then the reply */
        uint32_t n;
        int r = recv_frame(c->sock, &body, &n, deadline);
        if (r != 0) return child_lost(c, where, r == -2 ? "timeout" : "closed");
        rd = (reader){body, n, 0, 0};
        status = (int)get_u32(&rd);
        forward_logs(c, &rd);
        if (status == STATUS_NOTE) {
            free(body);
            if (rd.bad) return child_lost(c, where, "garbled");
        }
    } while (status == STATUS_NOTE);
    double took = now() - sent_at;
    c->took[op] = took;
    if (op == OP_STEP && req_h > 0) c->step_rate = took / req_h;
    if (rd.bad || status < fmi2OK || status > fmi2Fatal) {
        free(body);
        logf_(c, fmi2Error, "RodFMU: %s: the model process sent a reply this face cannot read",
              where);
        return fmi2Error;
    }
    *payload = (reader){body + rd.at, rd.n - rd.at, 0, 0};
    *mem = body;
    return (fmi2Status)status;
}

/* A request with no payload in its reply. */
static fmi2Status rpc0(component *c, const char *where, buf *req) {
    reader r;
    unsigned char *mem;
    fmi2Status s = rpc(c, where, req, &r, &mem);
    free(mem);
    return s;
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

static state_box *find_state(fmi2FMUstate p) {
    state_box *found = NULL;
    pthread_mutex_lock(&live_lock);
    for (component *c = live; c && !found; c = c->next)
        for (state_box *b = c->states; b; b = b->next)
            if ((void *)b == p) { found = b; break; }
    pthread_mutex_unlock(&live_lock);
    return found;
}

/* --- instances ------------------------------------------------------------------------------------ */
static void free_strings(component *c) {
    for (size_t i = 0; i < c->n_strings; i++) free(c->strings[i]);
    free(c->strings);
    c->strings = NULL;
    c->n_strings = 0;
}

/* fmuResourceLocation is a URI (RFC 3986): file:///p, file:/p or file://localhost/p with
 * %XX escapes; a plain path is taken as it is. NULL (message in why) if not a local folder. */
static char *resource_folder(const char *uri, char *why, size_t size) {
    const char *path = uri;
    if (strncmp(uri, "file:", 5) == 0) {
        path = uri + 5;
        if (strncmp(path, "//", 2) == 0) {
            path += 2;
            if (strncmp(path, "localhost/", 10) == 0) path += 9;
            else if (*path != '/') {
                snprintf(why, size, "fmuResourceLocation %s is not on this machine", uri);
                return NULL;
            }
        }
    }
    char *out = malloc(strlen(path) + 1), *q = out;
    if (out == NULL) return NULL;
    for (const char *s = path; *s; s++) {
        unsigned v;
        if (*s == '%' && sscanf(s + 1, "%2x", &v) == 1 && s[1] && s[2]) {
            *q++ = (char)v;
            s += 2;
        } else {
            *q++ = *s;
        }
    }
    *q = '\0';
    while (q > out + 1 && q[-1] == '/') *--q = '\0';
    struct stat st;
    if (stat(out, &st) != 0 || !S_ISDIR(st.st_mode)) {
        snprintf(why, size, "the resource folder %s (from fmuResourceLocation %s) does not "
                 "exist: is the FMU extracted completely?", out, uri);
        free(out);
        return NULL;
    }
    return out;
}

/* A model process and a slave in it for c; fmi2OK, or the status (logged). */
static fmi2Status make_slave(component *c, const char *where) {
    char why[1024];
    if (spawn_child(c, why, sizeof why) != 0) {
        logf_(c, fmi2Error, "RodFMU: %s: the model process could not start: %s", where, why);
        return fmi2Error;
    }
    buf req = {0};
    request(&req, OP_NEW);
    put_str(&req, c->resources);
    put_str(&req, c->name);
    put_u8(&req, (unsigned)c->visible);
    reader r;
    unsigned char *mem;
    fmi2Status s = rpc(c, where, &req, &r, &mem);
    if (s <= fmi2Warning) {
        for (int i = 0; i < c->n_categories; i++) free(c->categories[i]);
        c->n_categories = 0;
        uint32_t n = get_u32(&r);
        for (uint32_t i = 0; i < n && c->n_categories < MAX_CATEGORIES && !r.bad; i++) {
            char *name = get_str(&r);
            if (name) c->categories[c->n_categories++] = name;
        }
        free(c->out_vr);
        free(c->out_value);
        c->n_out = get_u32(&r);
        c->out_vr = calloc(c->n_out + 1, sizeof *c->out_vr);
        c->out_value = calloc(c->n_out + 1, sizeof *c->out_value);
        for (size_t i = 0; i < c->n_out && c->out_vr; i++) c->out_vr[i] = get_u32(&r);
        if (r.bad || !c->out_vr || !c->out_value) c->n_out = 0;
        c->out_valid = 0;
    }
    free(mem);
    return s;
}

/* End the model process: ask it, then make sure (a stuck child is killed), and reap it. */
static void drop_slave(component *c) {
    if (c->pid <= 0) return;
    if (c->sock >= 0) {
        unsigned char quit[5] = {1, 0, 0, 0, OP_QUIT};
        if (send_all(c->sock, quit, sizeof quit) == 0) {
            unsigned char head[4];
            recv_all(c->sock, head, 4, now() + 2.0);
        }
    }
    char why[256];
    reap(c, why, sizeof why);
}

static void forget_states(component *c) {
    for (state_box *b = c->states, *next; b; b = next) {
        next = b->next;
        b->magic = 0;
        free(b);
    }
    c->states = NULL;
}

static void free_component(component *c) {
    free_strings(c);
    free(c->out_vr);
    free(c->out_value);
    for (int i = 0; i < c->n_categories; i++) free(c->categories[i]);
    free(c->name);
    free(c->resources);
    free(c);
}

RODFMU_EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
RODFMU_EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

RODFMU_EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                            fmi2String resources,
                                            const fmi2CallbackFunctions *cb,
                                            fmi2Boolean visible, fmi2Boolean loggingOn) {
    const char *instance = name ? name : "RodFMU";
    char text[1400], why[1024];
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
             "resources folder (its runtime)");
        return NULL;
    }
    char *folder = resource_folder(resources, why, sizeof why);
    if (folder == NULL) {
        snprintf(text, sizeof text, "RodFMU: fmi2Instantiate: %s", why);
        emit(cb, instance, fmi2Error, "logStatusError", text);
        return NULL;
    }
    component *c = calloc(1, sizeof *c);
    if (c == NULL) { free(folder); return NULL; }
    c->name = strdup(instance);
    c->resources = folder;
    if (cb) c->cb = *cb;
    c->debug = loggingOn != fmi2False;
    c->enabled = 0xffffffffu;
    c->visible = visible != fmi2False;
    c->fsm = S_INSTANTIATED;
    c->sock = -1;
    if (make_slave(c, "fmi2Instantiate") > fmi2Warning) {
        drop_slave(c);
        free_component(c);
        return NULL;
    }
    pthread_mutex_lock(&live_lock);
    c->next = live;
    live = c;
    pthread_mutex_unlock(&live_lock);
    return c;
}

RODFMU_EXPORT void fmi2FreeInstance(fmi2Component p) {
    pthread_mutex_lock(&live_lock);
    component **link = &live;
    while (*link && (void *)*link != p) link = &(*link)->next;
    component *c = *link;
    if (c != NULL) *link = c->next;
    pthread_mutex_unlock(&live_lock);
    if (c == NULL) return;          /* not ours, or freed already: harmless */
    forget_states(c);
    drop_slave(c);
    free_component(c);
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
    return c;
}

/* After a call: which status; an error in a state-changing call leaves the instance in state
 * error, a fatal one in fatal. */
static fmi2Status settle(component *c, fmi2Status s, int changes_state) {
    if (s == fmi2Fatal) c->fsm = S_FATAL;
    else if (s == fmi2Error && changes_state) c->fsm = S_ERROR;
    return s;
}

static fmi2Status call0(component *c, const char *method, const char *where, int changes) {
    c->out_valid = 0;
    buf req = {0};
    request(&req, OP_CALL);
    put_str(&req, method);
    return settle(c, rpc0(c, where, &req), changes);
}

#define BEGIN(fn, allowed)                                              \
    fmi2Status refusal_;                                                \
    component *c = enter(p, fn, allowed, &refusal_);                    \
    if (c == NULL) return refusal_

RODFMU_EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component p, fmi2Boolean on, size_t n,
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

RODFMU_EXPORT fmi2Status fmi2SetupExperiment(fmi2Component p, fmi2Boolean tolDefined,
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
    buf req = {0};
    request(&req, OP_SETUP);
    put_f64(&req, start);
    put_u8(&req, stopDefined != fmi2False);
    put_f64(&req, stop);
    put_u8(&req, tolDefined != fmi2False);
    put_f64(&req, tol);
    fmi2Status s = rpc0(c, "fmi2SetupExperiment", &req);
    if (s <= fmi2Warning) c->start_time = c->last_time = start;
    return settle(c, s, 0);
}

RODFMU_EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component p) {
    BEGIN("fmi2EnterInitializationMode", BIT(S_INSTANTIATED));
    fmi2Status s = call0(c, "enter_initialization_mode", "fmi2EnterInitializationMode", 1);
    if (s <= fmi2Warning) c->fsm = S_INITIALIZATION;
    return s;
}

RODFMU_EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component p) {
    BEGIN("fmi2ExitInitializationMode", BIT(S_INITIALIZATION));
    fmi2Status s = call0(c, "exit_initialization_mode", "fmi2ExitInitializationMode", 1);
    if (s <= fmi2Warning) {
        c->fsm = S_STEP_COMPLETE;
        c->last_time = c->start_time;
        c->terminated = 0;
    }
    return s;
}

RODFMU_EXPORT fmi2Status fmi2Terminate(fmi2Component p) {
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

RODFMU_EXPORT fmi2Status fmi2Reset(fmi2Component p) {
    BEGIN("fmi2Reset", ANY_BUT_FATAL);
    /* a new model process: parameters back to their start values, nothing of the old one
     * left (its states are gone with it) */
    drop_slave(c);
    forget_states(c);
    fmi2Status s = make_slave(c, "fmi2Reset");
    if (s > fmi2Warning) {
        drop_slave(c);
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

static const char *const GET_FN[] = {"fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean",
                                     "fmi2GetString"};
static const char *const SET_FN[] = {"fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean",
                                     "fmi2SetString"};

/* fmi2GetReal of outputs only, answered from the values the last fmi2DoStep sent: 1 = done. */
static int cached_outputs(const component *c, const fmi2ValueReference vr[], size_t n,
                          fmi2Real *out) {
    for (size_t i = 0; i < n; i++) {
        size_t j = 0;
        while (j < c->n_out && c->out_vr[j] != vr[i]) j++;
        if (j == c->n_out) return 0;
        out[i] = c->out_value[j];
    }
    return 1;
}

static fmi2Status get_values(fmi2Component p, value_type t, const fmi2ValueReference vr[],
                             size_t n, void *out) {
    BEGIN(GET_FN[t], GETTABLE);
    if (n == 0) return fmi2OK;
    if (vr == NULL || out == NULL) {
        logf_(c, fmi2Error, "RodFMU: %s: %zu values but a NULL array", GET_FN[t], n);
        return fmi2Error;
    }
    if (t == T_REAL && c->out_valid && cached_outputs(c, vr, n, out)) return fmi2OK;
    buf req = {0};
    request(&req, OP_GET);
    put_u8(&req, t);
    put_u32(&req, (uint32_t)n);
    for (size_t i = 0; i < n; i++) put_u32(&req, vr[i]);
    reader r;
    unsigned char *mem;
    fmi2Status s = rpc(c, GET_FN[t], &req, &r, &mem);
    if (s <= fmi2Warning) {
        if (t == T_STRING) {        /* valid until the next fmi2GetString of this instance */
            free_strings(c);
            c->strings = calloc(n, sizeof *c->strings);
            c->n_strings = c->strings ? n : 0;
        }
        for (size_t i = 0; i < n && !r.bad; i++) {
            switch (t) {
            case T_REAL: ((fmi2Real *)out)[i] = get_f64(&r); break;
            case T_INTEGER: ((fmi2Integer *)out)[i] = (fmi2Integer)get_u32(&r); break;
            case T_BOOLEAN: {
                const unsigned char *b = take(&r, 1);
                ((fmi2Boolean *)out)[i] = b && *b ? fmi2True : fmi2False;
                break;
            }
            case T_STRING:
                if (c->strings) c->strings[i] = get_str(&r);
                ((fmi2String *)out)[i] = c->strings ? c->strings[i] : NULL;
                break;
            }
        }
        if (r.bad) {
            logf_(c, fmi2Error, "RodFMU: %s: the model process sent fewer values than asked",
                  GET_FN[t]);
            s = fmi2Error;
        }
    }
    free(mem);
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
    buf req = {0};
    request(&req, OP_SET);
    put_u8(&req, t);
    put_u32(&req, (uint32_t)n);
    for (size_t i = 0; i < n; i++) put_u32(&req, vr[i]);
    for (size_t i = 0; i < n; i++) {
        switch (t) {
        case T_REAL: put_f64(&req, ((const fmi2Real *)in)[i]); break;
        case T_INTEGER: put_u32(&req, (uint32_t)((const fmi2Integer *)in)[i]); break;
        case T_BOOLEAN: put_u8(&req, ((const fmi2Boolean *)in)[i] != fmi2False); break;
        case T_STRING:
            if (((const fmi2String *)in)[i] == NULL) {
                free(req.p);
                logf_(c, fmi2Error, "RodFMU: fmi2SetString: value %zu (value reference %u) is "
                      "a NULL pointer", i, vr[i]);
                return fmi2Error;
            }
            put_str(&req, ((const fmi2String *)in)[i]);
            break;
        }
    }
    c->out_valid = 0;
    /* a refused value changes nothing: the instance goes on */
    return settle(c, rpc0(c, SET_FN[t], &req), 0);
}

RODFMU_EXPORT fmi2Status fmi2GetReal(fmi2Component p, const fmi2ValueReference vr[], size_t n,
                                     fmi2Real v[]) {
    return get_values(p, T_REAL, vr, n, v);
}
RODFMU_EXPORT fmi2Status fmi2GetInteger(fmi2Component p, const fmi2ValueReference vr[],
                                        size_t n, fmi2Integer v[]) {
    return get_values(p, T_INTEGER, vr, n, v);
}
RODFMU_EXPORT fmi2Status fmi2GetBoolean(fmi2Component p, const fmi2ValueReference vr[],
                                        size_t n, fmi2Boolean v[]) {
    return get_values(p, T_BOOLEAN, vr, n, v);
}
RODFMU_EXPORT fmi2Status fmi2GetString(fmi2Component p, const fmi2ValueReference vr[],
                                       size_t n, fmi2String v[]) {
    return get_values(p, T_STRING, vr, n, (void *)v);
}
RODFMU_EXPORT fmi2Status fmi2SetReal(fmi2Component p, const fmi2ValueReference vr[], size_t n,
                                     const fmi2Real v[]) {
    return set_values(p, T_REAL, vr, n, v);
}
RODFMU_EXPORT fmi2Status fmi2SetInteger(fmi2Component p, const fmi2ValueReference vr[],
                                        size_t n, const fmi2Integer v[]) {
    return set_values(p, T_INTEGER, vr, n, v);
}
RODFMU_EXPORT fmi2Status fmi2SetBoolean(fmi2Component p, const fmi2ValueReference vr[],
                                        size_t n, const fmi2Boolean v[]) {
    return set_values(p, T_BOOLEAN, vr, n, v);
}
RODFMU_EXPORT fmi2Status fmi2SetString(fmi2Component p, const fmi2ValueReference vr[],
                                       size_t n, const fmi2String v[]) {
    return set_values(p, T_STRING, vr, n, (const void *)v);
}

/* --- stepping -------------------------------------------------------------------------------------- */
RODFMU_EXPORT fmi2Status fmi2DoStep(fmi2Component p, fmi2Real t, fmi2Real h,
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
    buf req = {0};
    request(&req, OP_STEP);
    put_f64(&req, t);
    put_f64(&req, h);
    reader r;
    unsigned char *mem;
    fmi2Status s = rpc(c, "fmi2DoStep", &req, &r, &mem);
    if (c->fsm == S_ERROR) { free(mem); return s; }       /* the model process is gone */
    c->out_valid = 0;
    if (s <= fmi2Warning) {
        int done = take(&r, 1) ? r.p[r.at - 1] : 0;
        double reached = get_f64(&r);
        uint32_t n_out = get_u32(&r);
        for (uint32_t i = 0; i < n_out && i < c->n_out; i++) c->out_value[i] = get_f64(&r);
        c->out_valid = !r.bad && n_out == c->n_out;
        if (done) {
            c->last_time = t + h;
        } else {            /* the slave refused to go on: a discarded step */
            s = fmi2Discard;
            c->last_time = isfinite(reached) ? reached : t;
        }
    }
    free(mem);
    if (s <= fmi2Warning) {
        c->fsm = S_STEP_COMPLETE;
    } else if (s == fmi2Discard) {
        c->fsm = S_STEP_FAILED;
        c->terminated = 1;
    }
    return settle(c, s, 1);
}

RODFMU_EXPORT fmi2Status fmi2CancelStep(fmi2Component p) {
    BEGIN("fmi2CancelStep", ANY_BUT_FATAL);
    logf_(c, fmi2Error, "RodFMU: fmi2CancelStep: fmi2DoStep never returns fmi2Pending, "
          "there is no step to cancel");
    return fmi2Error;
}

#define STATUS_STATES (BIT(S_STEP_COMPLETE) | BIT(S_STEP_FAILED) | BIT(S_TERMINATED) | \
                       BIT(S_ERROR))

RODFMU_EXPORT fmi2Status fmi2GetStatus(fmi2Component p, const fmi2StatusKind k,
                                       fmi2Status *v) {
    BEGIN("fmi2GetStatus", STATUS_STATES);
    (void)v;
    logf_(c, fmi2Discard, "RodFMU: fmi2GetStatus(%d): not provided (fmi2DoStep is never "
          "asynchronous)", (int)k);
    return fmi2Discard;
}

RODFMU_EXPORT fmi2Status fmi2GetRealStatus(fmi2Component p, const fmi2StatusKind k,
                                           fmi2Real *v) {
    BEGIN("fmi2GetRealStatus", STATUS_STATES);
    if (k == fmi2LastSuccessfulTime && v != NULL) {
        *v = c->last_time;
        return fmi2OK;
    }
    logf_(c, fmi2Discard, "RodFMU: fmi2GetRealStatus(%d): only fmi2LastSuccessfulTime", (int)k);
    return fmi2Discard;
}

RODFMU_EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component p, const fmi2StatusKind k,
                                              fmi2Integer *v) {
    BEGIN("fmi2GetIntegerStatus", STATUS_STATES);
    (void)v;
    logf_(c, fmi2Discard, "RodFMU: fmi2GetIntegerStatus(%d): no integer status", (int)k);
    return fmi2Discard;
}

RODFMU_EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component p, const fmi2StatusKind k,
                                              fmi2Boolean *v) {
    BEGIN("fmi2GetBooleanStatus", STATUS_STATES);
    if (k == fmi2Terminated && v != NULL) {
        *v = c->terminated ? fmi2True : fmi2False;
        return fmi2OK;
    }
    logf_(c, fmi2Discard, "RodFMU: fmi2GetBooleanStatus(%d): only fmi2Terminated", (int)k);
    return fmi2Discard;
}

RODFMU_EXPORT fmi2Status fmi2GetStringStatus(fmi2Component p, const fmi2StatusKind k,
                                             fmi2String *v) {
    BEGIN("fmi2GetStringStatus", STATUS_STATES);
    (void)v;
    logf_(c, fmi2Discard, "RodFMU: fmi2GetStringStatus(%d): no string status", (int)k);
    return fmi2Discard;
}

RODFMU_EXPORT fmi2Status fmi2GetDirectionalDerivative(
    fmi2Component p, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[],
    size_t nz, const fmi2Real dz[], fmi2Real du[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dz; (void)du;
    BEGIN("fmi2GetDirectionalDerivative", ANY_BUT_FATAL);
    logf_(c, fmi2Error, "RodFMU: fmi2GetDirectionalDerivative is not provided "
          "(providesDirectionalDerivative is false)");
    return fmi2Error;
}

RODFMU_EXPORT fmi2Status fmi2SetRealInputDerivatives(
    fmi2Component p, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
    const fmi2Real v[]) {
    (void)vr; (void)n; (void)order; (void)v;
    BEGIN("fmi2SetRealInputDerivatives", ANY_BUT_FATAL);
    logf_(c, fmi2Error, "RodFMU: fmi2SetRealInputDerivatives: inputs are held constant over a "
          "step (canInterpolateInputs is false)");
    return fmi2Error;
}

RODFMU_EXPORT fmi2Status fmi2GetRealOutputDerivatives(
    fmi2Component p, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
    fmi2Real v[]) {
    (void)vr; (void)n; (void)order; (void)v;
    BEGIN("fmi2GetRealOutputDerivatives", ANY_BUT_FATAL);
    logf_(c, fmi2Error, "RodFMU: fmi2GetRealOutputDerivatives: no output derivatives "
          "(maxOutputDerivativeOrder is 0)");
    return fmi2Error;
}

/* --- FMU states ------------------------------------------------------------------------------------ */
static state_box *new_box(component *c, uint64_t handle, int fsm, double t, int terminated) {
    state_box *b = calloc(1, sizeof *b);
    if (b == NULL) return NULL;
    b->magic = STATE_MAGIC;
    b->owner = c;
    b->handle = handle;
    b->generation = c->generation;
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

/* A state this instance's current model process holds, or NULL (logged). */
static state_box *usable_state(component *c, fmi2FMUstate state, const char *where) {
    state_box *b = state ? find_state(state) : NULL;
    if (b == NULL || b->owner != c) {
        logf_(c, fmi2Error, "RodFMU: %s: this is no live FMU state of this RodFMU instance "
              "(freed already, from another instance or another FMU)", where);
        return NULL;
    }
    if (b->generation != c->generation) {
        logf_(c, fmi2Error, "RodFMU: %s: this FMU state was held by a model process that has "
              "ended (before an fmi2Reset or a crash); a serialized copy "
              "(fmi2SerializeFMUstate) outlives the process", where);
        return NULL;
    }
    return b;
}

RODFMU_EXPORT fmi2Status fmi2GetFMUstate(fmi2Component p, fmi2FMUstate *out) {
    BEGIN("fmi2GetFMUstate", ANY_BUT_FATAL);
    if (out == NULL) {
        logf_(c, fmi2Error, "RodFMU: fmi2GetFMUstate: FMUstate pointer is NULL");
        return fmi2Error;
    }
    state_box *old = *out ? find_state(*out) : NULL;
    if (old != NULL && (old->owner != c || old->generation != c->generation)) old = NULL;
    buf req = {0};
    request(&req, OP_GET_STATE);
    put_u64(&req, old ? old->handle : 0);       /* overwrite the given state */
    reader r;
    unsigned char *mem;
    fmi2Status s = rpc(c, "fmi2GetFMUstate", &req, &r, &mem);
    if (s <= fmi2Warning) {
        uint64_t handle = get_u64(&r);
        if (old != NULL) {
            old->fsm = c->fsm;
            old->last_time = c->last_time;
            old->terminated = c->terminated;
        } else {
            state_box *b = new_box(c, handle, c->fsm, c->last_time, c->terminated);
            if (b == NULL) {
                logf_(c, fmi2Error, "RodFMU: fmi2GetFMUstate: out of memory");
                s = fmi2Error;
            } else {
                *out = b;
            }
        }
    }
    free(mem);
    return settle(c, s, 0);
}

RODFMU_EXPORT fmi2Status fmi2SetFMUstate(fmi2Component p, fmi2FMUstate state) {
    BEGIN("fmi2SetFMUstate", ANY_BUT_FATAL);
    state_box *b = usable_state(c, state, "fmi2SetFMUstate");
    if (b == NULL) return fmi2Error;
    c->out_valid = 0;
    buf req = {0};
    request(&req, OP_SET_STATE);
    put_u64(&req, b->handle);
    fmi2Status s = rpc0(c, "fmi2SetFMUstate", &req);
    if (s <= fmi2Warning) {
        c->fsm = b->fsm == S_ERROR || b->fsm == S_FATAL ? S_STEP_COMPLETE : b->fsm;
        c->last_time = b->last_time;
        c->terminated = b->terminated;
        return s;
    }
    return settle(c, s, 0);     /* refused: the instance is as it was */
}

RODFMU_EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component p, fmi2FMUstate *state) {
    BEGIN("fmi2FreeFMUstate", ~0u);
    if (state == NULL || *state == NULL) return fmi2OK;
    state_box *b = find_state(*state);
    if (b == NULL || b->owner != c) {
        logf_(c, fmi2Error, "RodFMU: fmi2FreeFMUstate: this is no live FMU state of this "
              "RodFMU instance");
        return fmi2Error;
    }
    unlink_box(b);
    if (b->generation == c->generation && c->sock >= 0) {
        buf req = {0};
        request(&req, OP_FREE_STATE);
        put_u64(&req, b->handle);
        rpc0(c, "fmi2FreeFMUstate", &req);
    }
    b->magic = 0;
    free(b);
    *state = NULL;
    return fmi2OK;
}

/* Serialized: BLOB_HEADER '\0', the FMI state byte, the fmi2Terminated byte, the
 * LastSuccessfulTime (8 bytes, IEEE little-endian), the CRC-32 (IEEE 802.3, little-endian)
 * of these first bytes, then the slave's bytes (checksummed by rodfmu.snapshot_io). A CRC-32
 * detects every error burst of up to 32 bits, so every single-bit flip of the header. */
#define FIELDS_SIZE (sizeof BLOB_HEADER + 2 + sizeof(double))
#define HEADER_SIZE (FIELDS_SIZE + 4)

static uint32_t crc32_ieee(const unsigned char *p, size_t n) {
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; i++) {
        crc ^= p[i];
        for (int k = 0; k < 8; k++) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return ~crc;
}

static void put_le(unsigned char *p, uint64_t v, int n) {
    for (int i = 0; i < n; i++) p[i] = (unsigned char)(v >> (8 * i));
}

static uint64_t get_le(const unsigned char *p, int n) {
    uint64_t v = 0;
    for (int i = n - 1; i >= 0; i--) v = v << 8 | p[i];
    return v;
}

/* The slave's bytes of a state (malloc'ed, *n bytes); NULL with the status in *s. */
static unsigned char *state_bytes(component *c, state_box *b, size_t *n, fmi2Status *s,
                                  const char *where) {
    buf req = {0};
    request(&req, OP_STATE_BYTES);
    put_u64(&req, b->handle);
    reader r;
    unsigned char *mem;
    *s = rpc(c, where, &req, &r, &mem);
    if (*s > fmi2Warning) { free(mem); return NULL; }
    const char *data = get_raw(&r, n);
    unsigned char *out = data ? malloc(*n ? *n : 1) : NULL;
    if (out) memcpy(out, data, *n);
    else *s = fmi2Error;
    free(mem);
    return out;
}

RODFMU_EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component p, fmi2FMUstate state,
                                                    size_t *size) {
    BEGIN("fmi2SerializedFMUstateSize", ANY_BUT_FATAL);
    state_box *b = usable_state(c, state, "fmi2SerializedFMUstateSize");
    if (b == NULL || size == NULL) return fmi2Error;
    size_t n;
    fmi2Status s;
    unsigned char *data = state_bytes(c, b, &n, &s, "fmi2SerializedFMUstateSize");
    if (data) *size = HEADER_SIZE + n;
    free(data);
    return settle(c, s, 0);
}

RODFMU_EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component p, fmi2FMUstate state,
                                               fmi2Byte bytes[], size_t size) {
    BEGIN("fmi2SerializeFMUstate", ANY_BUT_FATAL);
    state_box *b = usable_state(c, state, "fmi2SerializeFMUstate");
    if (b == NULL) return fmi2Error;
    if (bytes == NULL) {
        logf_(c, fmi2Error, "RodFMU: fmi2SerializeFMUstate: no buffer");
        return fmi2Error;
    }
    size_t n;
    fmi2Status s;
    unsigned char *data = state_bytes(c, b, &n, &s, "fmi2SerializeFMUstate");
    if (data == NULL) return settle(c, s, 0);
    if (size < HEADER_SIZE + n) {
        logf_(c, fmi2Error, "RodFMU: fmi2SerializeFMUstate: buffer of %zu bytes, the state "
              "needs %zu (ask fmi2SerializedFMUstateSize)", size, HEADER_SIZE + n);
        free(data);
        return fmi2Error;
    }
    unsigned char *u = (unsigned char *)bytes;
    uint64_t t;
    memcpy(&t, &b->last_time, 8);
    memcpy(u, BLOB_HEADER, sizeof BLOB_HEADER);
    u[sizeof BLOB_HEADER] = (unsigned char)b->fsm;
    u[sizeof BLOB_HEADER + 1] = (unsigned char)(b->terminated != 0);
    put_le(u + sizeof BLOB_HEADER + 2, t, 8);
    put_le(u + FIELDS_SIZE, crc32_ieee(u, FIELDS_SIZE), 4);
    memcpy(u + HEADER_SIZE, data, n);
    free(data);
    return settle(c, s, 0);
}

RODFMU_EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component p, const fmi2Byte bytes[],
                                                 size_t size, fmi2FMUstate *state) {
    BEGIN("fmi2DeSerializeFMUstate", ANY_BUT_FATAL);
    const unsigned char *u = (const unsigned char *)bytes;
    if (state == NULL || bytes == NULL) {
        logf_(c, fmi2Error, "RodFMU: fmi2DeSerializeFMUstate: no bytes, or no FMUstate pointer");
        return fmi2Error;
    }
    if (size < HEADER_SIZE || memcmp(u, BLOB_HEADER, sizeof BLOB_HEADER) != 0) {
        logf_(c, fmi2Error, "RodFMU: fmi2DeSerializeFMUstate: these %zu bytes are not a serialized RodFMU state of this build (no \"" BLOB_HEADER "\" header)", size);
        return fmi2Error;
    }
    uint32_t stored = (uint32_t)get_le(u + FIELDS_SIZE, 4), computed = crc32_ieee(u, FIELDS_SIZE);
    if (stored != computed) {
        logf_(c, fmi2Error, "RodFMU: fmi2DeSerializeFMUstate: the header of this state "
              "(\"" BLOB_HEADER "\": FMI state, terminated flag, LastSuccessfulTime) is "
              "damaged: its checksum is %08x, these bytes give %08x; the state is refused",
              (unsigned)stored, (unsigned)computed);
        return fmi2Error;
    }
    int fsm = u[sizeof BLOB_HEADER], terminated = u[sizeof BLOB_HEADER + 1];
    uint64_t bits = get_le(u + sizeof BLOB_HEADER + 2, 8);
    double last_time;
    memcpy(&last_time, &bits, 8);
    if (fsm > S_TERMINATED || terminated > 1 || !isfinite(last_time)) {
        logf_(c, fmi2Error, "RodFMU: fmi2DeSerializeFMUstate: the header of this state is "
              "damaged (FMI state %d, terminated flag %d, LastSuccessfulTime %g); the state "
              "is refused", fsm, terminated, last_time);
        return fmi2Error;
    }
    buf req = {0};
    request(&req, OP_STATE_FROM_BYTES);
    put_u32(&req, (uint32_t)(size - HEADER_SIZE));
    put(&req, bytes + HEADER_SIZE, size - HEADER_SIZE);
    reader r;
    unsigned char *mem;
    fmi2Status s = rpc(c, "fmi2DeSerializeFMUstate", &req, &r, &mem);
    if (s <= fmi2Warning) {
        state_box *b = new_box(c, get_u64(&r), fsm, last_time, terminated);
        if (b == NULL) s = fmi2Error;
        else *state = b;
    }
    free(mem);
    return settle(c, s, 0);
}
