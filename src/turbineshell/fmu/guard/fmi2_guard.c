/*
 * fmi2_guard.c - FMI 2.0 co-simulation state machine and time checks in front of
 * pythonfmu's binary.
 *
 * Why: pythonfmu 0.7.0's C++ wrapper forwards every call to Python and can only
 * answer fmi2OK, fmi2Discard (doStep returned False) or fmi2Fatal (an exception).
 * It does not know the FMI state machine, does not check the communication time,
 * frees an instance twice if asked to, ignores the GUID and crashes (SIGSEGV) in
 * fmi2Instantiate when the resource folder is missing, empty or named by a URI it
 * does not understand (it only strips "file://" and turns "%20" into a space). This
 * library is what the host loads (binaries/linux64/<modelIdentifier>.so); it keeps
 * one small record per instance, answers misuse with fmi2Error (NULL from
 * fmi2Instantiate) and a logged message, and forwards every valid call to
 * pythonfmu's binary, shipped beside it as <modelIdentifier>.pythonfmu.so.
 *
 * Instantiation (before pythonfmu is called):
 *  - fmuResourceLocation must be a local file URI: file:///abs, file:/abs or
 *    file://localhost/abs (scheme and host case-insensitive). Percent-escapes are
 *    decoded (an invalid one, or %00, is refused: a literal '%' is written %25);
 *    other characters are taken as they are (hosts that do not encode spaces,
 *    '#' or non-ASCII characters work too). The decoded path must be absolute,
 *    valid UTF-8 and shorter than 4096 bytes, and must not contain "%20", which
 *    pythonfmu would read as a space. Any other scheme (http:, a relative path,
 *    another host) is refused.
 *  - the folder must exist and hold resources/guard.txt, written by the build
 *    (turbineshell.fmu.build.install_guard): "key=value" lines, '#' comments,
 *      guid=<the modelDescription.xml guid>
 *      max_step_s=<the longest communicationStepSize accepted [s]>
 *      require=<a top-level entry of resources/; "name/" for a folder>  (repeated)
 *    fmuGUID must equal the recorded guid (the message names both); every
 *    required entry must be there, and so must slavemodule.txt and the slave
 *    script it names (<module>.py), which pythonfmu reads;
 *  - pythonfmu then gets "file://" followed by the decoded path, which is what
 *    it handles correctly.
 *
 * Rules (FMI 2.0.4, section 4.2.4, the co-simulation state machine):
 *  - each function is accepted only in the states the standard allows it in;
 *    a refused call returns fmi2Error, logs why and changes nothing (the
 *    instance stays in its state, so the master can go on correctly);
 *  - fmi2DoStep needs a finite communicationStepSize > 0 and no longer than
 *    max_step_s from guard.txt, and a currentCommunicationPoint equal to the end
 *    of the previous step (the start time before the first), within
 *    TIME_TOLERANCE; fmi2SetFMUstate moves that time back with the state, which
 *    is how a master rolls back;
 *  - an inner fmi2Error or fmi2Fatal moves the instance to the error or fatal
 *    state, fmi2Discard from doStep to stepFailed;
 *  - one extension: in stepFailed the set functions and fmi2DoStep (at the same
 *    communication point) stay allowed, so a step the FMU refused for a bad input
 *    or parameter (refused before anything changed) can be retried once the value
 *    is corrected. The standard's table allows only terminate, get, reset and the
 *    FMU-state functions there; a master that keeps to it never notices.
 *  - a handle that is not a live instance (freed already, or never created) is
 *    answered with fmi2Error; fmi2FreeInstance of it does nothing.
 *  Error messages are always sent to the host's logger (category
 *  "logStatusError"), whatever loggingOn, as the Reference FMUs do.
 *
 * Exit: pythonfmu 0.7.0 frees its global std::shared_ptr<PyState> from an atexit
 * handler and then, from its library destructor, calls finalizePythonInterpreter(),
 * which resets that same (already destroyed) shared_ptr: a write into freed heap
 * that later aborts the process ("corrupted double-linked list", pythonfmu #228).
 * The guard registers its own atexit handler after loading pythonfmu's binary, so
 * it runs first and calls finalizePythonInterpreter() while the shared_ptr is still
 * alive; the two later calls then find it empty. The guard is linked with
 * -z nodelete, so a host's dlclose does not run the handler early.
 *
 * FMU states are wrapped with the guard's own state (phase, time and a hash of
 * the GUID, so that no FMU takes another's state), and serialised with a 40-byte
 * header in front of pythonfmu's bytes (native byte order):
 *    0  "TSGS"            magic
 *    4  u32 version       STATE_VERSION (2); format 1 (GUARD_MAGIC, "TSG1", as a
 *                         native u32, a 32-byte header, no version) and any other
 *                         version are refused, the message naming the version
 *    8  u32 phase         exactly one of Instantiated, Initialization Mode,
 *                         stepComplete, stepFailed, Terminated, Error (the phases
 *                         fmi2GetFMUstate is allowed in); never Fatal, never a
 *                         combination of bits
 *   12  u32 reserved      0
 *   16  f64 time          finite
 *   24  u64 inner size    size - 40
 *   32  u64 model         FNV-1a hash of the GUID
 * fmi2DeSerializeFMUstate refuses with fmi2Error, a logged message and *FMUstate
 * unchanged anything else. A state taken in Error is accepted (fmi2GetFMUstate is
 * allowed there, and restoring it in memory is too): restoring it puts the
 * instance back in Error, where only getters, fmi2SetDebugLogging, the FMU-state
 * functions, reset and free are allowed, so it unlocks nothing.
 * The Python side checks pythonfmu's bytes itself: when it refuses them, the state
 * it returns serialises to bytes starting with "TSREFUSED\n" and the UTF-8 reason
 * (a valid state never does). After the inner fmi2DeSerializeFMUstate, the guard
 * asks pythonfmu for the serialised size of the state it got and for its first
 * bytes (at most the prefix and MAX_REASON bytes); if they hold the prefix, it
 * frees that state, logs "fmi2DeSerializeFMUstate: the state was refused: <reason>"
 * (control characters blanked, cut to MAX_REASON bytes on a UTF-8 boundary) and
 * returns fmi2Error with *FMUstate unchanged.
 */
#define _GNU_SOURCE
#include <dirent.h>
#include <dlfcn.h>
#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

#include "fmi2Functions.h"

/* A communication point may differ from the expected one by this much: 1e-6 of
 * the step plus a few ulps of the time (hosts that add up float steps drift). */
#define TIME_TOLERANCE(h, t) (1e-6 * (h) + 1e-12 * fabs(t))

typedef enum {
    INSTANTIATED = 1 << 0,
    INITIALIZATION = 1 << 1,
    STEP_COMPLETE = 1 << 2,
    STEP_FAILED = 1 << 3,
    TERMINATED = 1 << 4,
    ERROR = 1 << 5,
    FATAL = 1 << 6
} Phase;

static const char *phase_name(Phase p)
{
    switch (p) {
    case INSTANTIATED: return "Instantiated";
    case INITIALIZATION: return "Initialization Mode";
    case STEP_COMPLETE: return "stepComplete";
    case STEP_FAILED: return "stepFailed";
    case TERMINATED: return "Terminated";
    case ERROR: return "Error";
    case FATAL: return "Fatal";
    }
    return "unknown";
}

/* The states each function is allowed in (FMI 2.0.4, table in section 4.2.4). */
#define ANY_BUT_FATAL (INSTANTIATED | INITIALIZATION | STEP_COMPLETE | STEP_FAILED | TERMINATED | ERROR)
#define GET_STATES (INITIALIZATION | STEP_COMPLETE | STEP_FAILED | TERMINATED | ERROR)
#define SET_STATES (INSTANTIATED | INITIALIZATION | STEP_COMPLETE | STEP_FAILED)

/* ------------------------------------------------------------------ inner binary */
typedef struct {
    void *handle;
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetDebugLoggingTYPE *SetDebugLogging;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2ResetTYPE *Reset;
    fmi2GetRealTYPE *GetReal;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2GetBooleanTYPE *GetBoolean;
    fmi2GetStringTYPE *GetString;
    fmi2SetRealTYPE *SetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2SetBooleanTYPE *SetBoolean;
    fmi2SetStringTYPE *SetString;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *DeSerializeFMUstate;
    fmi2GetDirectionalDerivativeTYPE *GetDirectionalDerivative;
    fmi2SetRealInputDerivativesTYPE *SetRealInputDerivatives;
    fmi2GetRealOutputDerivativesTYPE *GetRealOutputDerivatives;
    fmi2DoStepTYPE *DoStep;
    fmi2CancelStepTYPE *CancelStep;
    fmi2GetStatusTYPE *GetStatus;
    fmi2GetRealStatusTYPE *GetRealStatus;
    fmi2GetIntegerStatusTYPE *GetIntegerStatus;
    fmi2GetBooleanStatusTYPE *GetBooleanStatus;
    fmi2GetStringStatusTYPE *GetStringStatus;
    void (*finalize)(void); /* pythonfmu's finalizePythonInterpreter */
} Inner;

static Inner inner;

static void finalize_inner(void)
{
    inner.finalize();
}
static char inner_error[1200];
static pthread_once_t inner_once = PTHREAD_ONCE_INIT;

static void load_inner(void)
{
    Dl_info info;
    char path[1024];
    if (!dladdr((void *)&load_inner, &info) || !info.dli_fname) {
        snprintf(inner_error, sizeof inner_error, "cannot find the guard library's own path");
        return;
    }
    /* <dir>/<id>.so -> <dir>/<id>.pythonfmu.so */
    size_t n = strlen(info.dli_fname);
    if (n < 3 || n + 10 >= sizeof path || strcmp(info.dli_fname + n - 3, ".so") != 0) {
        snprintf(inner_error, sizeof inner_error, "unexpected library path %s", info.dli_fname);
        return;
    }
    memcpy(path, info.dli_fname, n - 3);
    strcpy(path + n - 3, ".pythonfmu.so");
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!h) {
        snprintf(inner_error, sizeof inner_error, "cannot load pythonfmu's binary: %s", dlerror());
        return;
    }
#define LOAD(name)                                                                     \
    inner.name = (fmi2##name##TYPE *)dlsym(h, "fmi2" #name);                            \
    if (!inner.name) {                                                                 \
        snprintf(inner_error, sizeof inner_error, "%s has no fmi2" #name, path);        \
        return;                                                                        \
    }
    LOAD(Instantiate) LOAD(FreeInstance) LOAD(SetDebugLogging) LOAD(SetupExperiment)
    LOAD(EnterInitializationMode) LOAD(ExitInitializationMode) LOAD(Terminate) LOAD(Reset)
    LOAD(GetReal) LOAD(GetInteger) LOAD(GetBoolean) LOAD(GetString)
    LOAD(SetReal) LOAD(SetInteger) LOAD(SetBoolean) LOAD(SetString)
    LOAD(GetFMUstate) LOAD(SetFMUstate) LOAD(FreeFMUstate) LOAD(SerializedFMUstateSize)
    LOAD(SerializeFMUstate) LOAD(DeSerializeFMUstate) LOAD(GetDirectionalDerivative)
    LOAD(SetRealInputDerivatives) LOAD(GetRealOutputDerivatives) LOAD(DoStep) LOAD(CancelStep)
    LOAD(GetStatus) LOAD(GetRealStatus) LOAD(GetIntegerStatus) LOAD(GetBooleanStatus)
    LOAD(GetStringStatus)
#undef LOAD
    inner.finalize = (void (*)(void))dlsym(h, "finalizePythonInterpreter");
    if (inner.finalize)
        atexit(finalize_inner); /* after pythonfmu's own: runs before it (see top) */
    /* Never dlclose: pythonfmu's teardown belongs to the interpreter's exit. */
    inner.handle = h;
}

/* ------------------------------------------------------------------ instances */
#define GUARD_MAGIC 0x54534731u /* "TSG1" */

typedef struct Guard {
    uint32_t magic;
    uint64_t model; /* hash of the GUID: states carry it, so no FMU takes another's */
    struct Guard *next;
    fmi2Component c; /* pythonfmu's instance */
    Phase phase;
    double time; /* where the next doStep must start [s] */
    double max_step; /* the longest communicationStepSize accepted [s] (guard.txt) */
    char *name;
    fmi2CallbackFunctions callbacks;
} Guard;

typedef struct {
    uint32_t magic;
    uint64_t model;
    fmi2FMUstate inner;
    Phase phase;
    double time;
} GuardState;

static uint64_t fnv1a(const char *text)
{
    uint64_t h = 1469598103934665603ull;
    for (; text && *text; text++)
        h = (h ^ (unsigned char)*text) * 1099511628211ull;
    return h;
}

static Guard *live = NULL;
static pthread_mutex_t live_lock = PTHREAD_MUTEX_INITIALIZER;

static Guard *find_live(fmi2Component c)
{
    Guard *g;
    pthread_mutex_lock(&live_lock);
    for (g = live; g && (void *)g != c; g = g->next) {
    }
    pthread_mutex_unlock(&live_lock);
    return g;
}

static void log_error(Guard *g, const char *fmt, ...)
{
    char msg[6144];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    /* The message is a format string to the logger; pythonfmu passes its text with
     * no arguments and some hosts print it unformatted, so do the same with any '%'
     * doubled: a formatting host prints it once, a plain one twice, neither reads
     * arguments that are not there. */
    char escaped[2 * sizeof msg];
    size_t j = 0;
    for (size_t i = 0; msg[i] && j + 2 < sizeof escaped; i++) {
        if (msg[i] == '%')
            escaped[j++] = '%';
        escaped[j++] = msg[i];
    }
    escaped[j] = '\0';
    if (g && g->callbacks.logger)
        g->callbacks.logger(g->callbacks.componentEnvironment, g->name, fmi2Error,
                            "logStatusError", escaped);
}

/* Check the handle and the state for `function`; NULL means refused (fmi2Error). */
static Guard *enter(fmi2Component c, const char *function, unsigned allowed)
{
    Guard *g = find_live(c);
    if (!g)
        return NULL; /* not an instance of this FMU (or freed): nobody to log to */
    if (!(g->phase & allowed)) {
        log_error(g, "%s is not allowed in state %s (FMI 2.0 co-simulation state machine); "
                     "call refused, the instance is unchanged", function, phase_name(g->phase));
        return NULL;
    }
    return g;
}

/* The phase after an inner call that returned `s`. */
static fmi2Status after(Guard *g, fmi2Status s, Phase on_ok)
{
    if (s == fmi2Error)
        g->phase = ERROR;
    else if (s == fmi2Fatal)
        g->phase = FATAL;
    else if (on_ok)
        g->phase = on_ok;
    return s;
}

/* ------------------------------------------------------------------ resources */
#define GUARD_FILE "guard.txt"
#define MAX_PATH_BYTES 4096 /* PATH_MAX on Linux, the terminating NUL included */
#define MAX_LINE 4200       /* a guard.txt line: a key and a path */

/* What install_guard recorded in resources/guard.txt. */
typedef struct {
    char guid[256];
    double max_step;
} Settings;

/* vsnprintf into `why`: a message naming paths may be cut at its end, never overrun. */
__attribute__((format(printf, 3, 4))) static void say(char *why, size_t n, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(why, n, fmt, ap);
    va_end(ap);
}

static int hex_value(int ch)
{
    if (ch >= '0' && ch <= '9')
        return ch - '0';
    if (ch >= 'a' && ch <= 'f')
        return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F')
        return ch - 'A' + 10;
    return -1;
}

/* Well-formed UTF-8 (RFC 3629: no overlong forms, no surrogates, <= U+10FFFF). */
static int is_utf8(const char *text)
{
    const unsigned char *s = (const unsigned char *)text;
    while (*s) {
        unsigned c = *s, n;
        uint32_t cp, min;
        if (c < 0x80) {
            s++;
            continue;
        }
        if ((c & 0xE0) == 0xC0) {
            n = 1, cp = c & 0x1F, min = 0x80;
        } else if ((c & 0xF0) == 0xE0) {
            n = 2, cp = c & 0x0F, min = 0x800;
        } else if ((c & 0xF8) == 0xF0) {
            n = 3, cp = c & 0x07, min = 0x10000;
        } else {
            return 0;
        }
        for (unsigned i = 1; i <= n; i++) {
            if ((s[i] & 0xC0) != 0x80) /* also stops at the terminating NUL */
                return 0;
            cp = (cp << 6) | (s[i] & 0x3F);
        }
        if (cp < min || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF))
            return 0;
        s += n + 1;
    }
    return 1;
}

/* Decode the file URI `uri` into the absolute path `path` (MAX_PATH_BYTES). 0 and a
 * reason in `why` if it is not a local file URI pythonfmu can be given. */
static int decode_location(const char *uri, char *path, char *why, size_t n)
{
    if (!uri) {
        say(why, n, "fmuResourceLocation is NULL");
        return 0;
    }
    if (strncasecmp(uri, "file:", 5) != 0) {
        say(why, n, "fmuResourceLocation '%s' is not a file URI (expected "
                    "file:///absolute/path/to/resources)", uri);
        return 0;
    }
    const char *p = uri + 5;
    if (p[0] == '/' && p[1] == '/') { /* an authority: empty or localhost */
        const char *host = p + 2, *end = strchr(host, '/');
        size_t len = end ? (size_t)(end - host) : strlen(host);
        if (!end || !(len == 0 || (len == 9 && strncasecmp(host, "localhost", 9) == 0))) {
            say(why, n, "fmuResourceLocation '%s' does not name a folder on this "
                        "machine (host '%.*s'; expected file:///absolute/path or "
                        "file://localhost/absolute/path)", uri, (int)(len > 255 ? 255 : len),
                host);
            return 0;
        }
        p = end;
    }
    if (*p != '/') {
        say(why, n, "fmuResourceLocation '%s' is not an absolute file URI (expected "
                    "file:///absolute/path/to/resources)", uri);
        return 0;
    }
    size_t j = 0;
    for (; *p; p++) {
        int ch = (unsigned char)*p;
        if (ch == '%') {
            int hi = hex_value((unsigned char)p[1]);
            int lo = hi < 0 ? -1 : hex_value((unsigned char)p[2]);
            if (hi < 0 || lo < 0) {
                say(why, n, "fmuResourceLocation '%s' has an invalid percent-escape "
                            "'%.3s' (a literal '%%' must be written %%25)", uri, p);
                return 0;
            }
            ch = 16 * hi + lo;
            p += 2;
            if (ch == 0) {
                say(why, n, "fmuResourceLocation '%s' holds %%00 (a NUL byte)", uri);
                return 0;
            }
        }
        if (j + 1 >= MAX_PATH_BYTES) {
            say(why, n, "fmuResourceLocation '%.200s...' is %zu bytes or more long once "
                        "decoded (the limit is %d)", uri, j + 1, MAX_PATH_BYTES - 1);
            return 0;
        }
        path[j++] = (char)ch;
    }
    while (j > 1 && path[j - 1] == '/')
        j--;
    path[j] = '\0';
    if (!is_utf8(path)) {
        say(why, n, "fmuResourceLocation '%s' decodes to a path that is not valid "
                    "UTF-8, which pythonfmu cannot pass to Python", uri);
        return 0;
    }
    if (strstr(path, "%20")) {
        say(why, n, "the resource folder %s holds the characters \"%%20\", which "
                    "pythonfmu 0.7.0 reads as a space: unzip the FMU into a folder "
                    "without them", path);
        return 0;
    }
    return 1;
}

/* One line of `f` without its end of line into `line`: 1, 0 at the end, -1 if too long. */
static int read_line(FILE *f, char *line, size_t size)
{
    if (!fgets(line, (int)size, f))
        return 0;
    size_t len = strlen(line);
    if (len && line[len - 1] == '\n')
        line[--len] = '\0';
    else if (!feof(f))
        return -1;
    if (len && line[len - 1] == '\r')
        line[--len] = '\0';
    return 1;
}

/* Is `dir`/`entry` there (a folder if entry ends with '/', else a regular file)? */
static int has_entry(const char *dir, const char *entry, char *why, size_t n)
{
    char path[MAX_PATH_BYTES + MAX_LINE];
    size_t len = strlen(entry);
    int folder = len && entry[len - 1] == '/';
    struct stat st;
    snprintf(path, sizeof path, "%s/%s", dir, entry);
    int missing = stat(path, &st) != 0, err = errno;
    if (missing || (folder ? !S_ISDIR(st.st_mode) : !S_ISREG(st.st_mode))) {
        say(why, n, "the resource folder %s is incomplete: the %s %s %s; unzip "
                    "the whole FMU again", dir, folder ? "folder" : "file", path,
            missing ? (err == ENOENT ? "is missing" : strerror(err)) : "is of another kind");
        return 0;
    }
    return 1;
}

/* Check the resource folder `dir` for fmuGUID `guid`; fill `out` from its guard.txt. */
static int check_resources(const char *dir, const char *uri, const char *guid, Settings *out,
                           char *why, size_t n)
{
    struct stat st;
    int missing = stat(dir, &st) != 0, err = errno;
    if (missing || !S_ISDIR(st.st_mode)) {
        say(why, n, "the resource folder %s (fmuResourceLocation '%s') %s; "
                    "an FMU must be unzipped whole", dir, uri,
            missing ? (err == ENOENT ? "does not exist" : strerror(err)) : "is not a folder");
        return 0;
    }
    char path[MAX_PATH_BYTES + 64], line[MAX_LINE];
    snprintf(path, sizeof path, "%s/" GUARD_FILE, dir);
    FILE *f = fopen(path, "r");
    if (!f) {
        int open_err = errno, empty = 1;
        DIR *d = opendir(dir);
        for (struct dirent *e; d && empty && (e = readdir(d));)
            empty = strcmp(e->d_name, ".") == 0 || strcmp(e->d_name, "..") == 0;
        if (d)
            closedir(d);
        if (d && empty)
            say(why, n, "the resource folder %s (fmuResourceLocation '%s') is empty; an FMU "
                        "must be unzipped whole", dir, uri);
        else
            say(why, n, "cannot read %s (%s): the resource folder is incomplete, or the FMU "
                        "was not built with this guard", path, strerror(open_err));
        return 0;
    }
    int have_guid = 0, have_step = 0, ok = 1, r, number = 0;
    memset(out, 0, sizeof *out);
    while (ok && (r = read_line(f, line, sizeof line)) != 0) {
        number++;
        char *eq = strchr(line, '=');
        if (r < 0) {
            say(why, n, "%s: line %d is too long", path, number);
            ok = 0;
        } else if (line[0] == '\0' || line[0] == '#') {
            continue;
        } else if (!eq) {
            say(why, n, "%s: line %d is not key=value: '%.200s'", path, number, line);
            ok = 0;
        } else if (*eq = '\0', strcmp(line, "guid") == 0) {
            if (strlen(eq + 1) >= sizeof out->guid) {
                say(why, n, "%s: the guid is too long", path);
                ok = 0;
            }
            snprintf(out->guid, sizeof out->guid, "%s", eq + 1);
            have_guid = 1;
        } else if (strcmp(line, "max_step_s") == 0) {
            char *end = NULL;
            out->max_step = strtod(eq + 1, &end);
            if (end == eq + 1 || *end || !isfinite(out->max_step) || !(out->max_step > 0.0)) {
                say(why, n, "%s: max_step_s = '%.200s' is not a finite number > 0",
                    path, eq + 1);
                ok = 0;
            }
            have_step = 1;
        } else if (strcmp(line, "require") == 0) {
            const char *entry = eq + 1;
            size_t len = strcspn(entry, "/");
            if (len == 0 || (entry[len] && entry[len + 1]) || (len == 1 && entry[0] == '.') ||
                (len == 2 && entry[0] == '.' && entry[1] == '.')) {
                say(why, n, "%s: line %d, require=%.200s is not a top-level name of "
                            "the resource folder", path, number, entry);
                ok = 0;
            } else {
                ok = has_entry(dir, entry, why, n);
            }
        } /* other keys: from a newer build, ignored */
    }
    fclose(f);
    if (ok && (!have_guid || !have_step)) {
        say(why, n, "%s has no %s line: the FMU's resources are damaged", path,
            have_guid ? "max_step_s=" : "guid=");
        ok = 0;
    }
    if (ok && (!guid || strcmp(guid, out->guid) != 0)) {
        say(why, n, "fmuGUID '%.255s' is not this FMU's GUID '%s' (modelDescription.xml, "
                    "recorded in %s): the host read another FMU's (or another "
                    "build's) model description", guid ? guid : "(NULL)", out->guid, path);
        ok = 0;
    }
    if (!ok)
        return 0;
    /* pythonfmu reads slavemodule.txt, then <module>.py beside it */
    snprintf(path, sizeof path, "%s/slavemodule.txt", dir);
    f = fopen(path, "r");
    r = f ? read_line(f, line, sizeof line) : 0;
    if (f)
        fclose(f);
    size_t len = r > 0 ? strspn(line, "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                                      "0123456789_") : 0;
    if (r <= 0 || len == 0 || len > 255 || line[len] != '\0') {
        say(why, n, "the resource folder %s is incomplete: %s is missing or does "
                    "not name the slave module", dir, path);
        return 0;
    }
    strcat(line, ".py");
    return has_entry(dir, line, why, n);
}

/* ------------------------------------------------------------------ common functions */
FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                          fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                          const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Guard tmp = {0};
    tmp.name = (char *)(instanceName ? instanceName : "");
    if (functions)
        tmp.callbacks = *functions;
    pthread_once(&inner_once, load_inner);
    if (!inner.handle) {
        log_error(&tmp, "fmi2Instantiate: %s", inner_error);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        log_error(&tmp, "fmi2Instantiate: this FMU supports co-simulation only "
                        "(fmuType = %d, expected fmi2CoSimulation = %d)", (int)fmuType,
                  (int)fmi2CoSimulation);
        return NULL;
    }
    /* pythonfmu crashes on a resource folder it cannot use: check it first */
    char why[6144], path[MAX_PATH_BYTES], resources[MAX_PATH_BYTES + 8];
    Settings settings;
    if (!decode_location(fmuResourceLocation, path, why, sizeof why) ||
        !check_resources(path, fmuResourceLocation, fmuGUID, &settings, why, sizeof why)) {
        log_error(&tmp, "fmi2Instantiate: %s; instantiation refused", why);
        return NULL;
    }
    snprintf(resources, sizeof resources, "file://%s", path); /* what pythonfmu handles */
    fmi2Component c = inner.Instantiate(instanceName, fmuType, fmuGUID, resources, functions,
                                        visible, loggingOn);
    if (!c)
        return NULL;
    Guard *g = calloc(1, sizeof *g);
    if (!g) {
        inner.FreeInstance(c);
        return NULL;
    }
    g->magic = GUARD_MAGIC;
    g->model = fnv1a(fmuGUID);
    g->c = c;
    g->phase = INSTANTIATED;
    g->time = 0.0;
    g->max_step = settings.max_step;
    g->name = strdup(instanceName ? instanceName : "");
    g->callbacks = tmp.callbacks;
    pthread_mutex_lock(&live_lock);
    g->next = live;
    live = g;
    pthread_mutex_unlock(&live_lock);
    return g;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c)
{
    Guard **p, *g = NULL;
    pthread_mutex_lock(&live_lock);
    for (p = &live; *p; p = &(*p)->next) {
        if ((void *)*p == c) {
            g = *p;
            *p = g->next;
            break;
        }
    }
    pthread_mutex_unlock(&live_lock);
    if (!g)
        return; /* freed already or never ours: harmless */
    inner.FreeInstance(g->c);
    g->magic = 0;
    free(g->name);
    free(g);
}

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn,
                                           size_t nCategories, const fmi2String categories[])
{
    Guard *g = enter(c, "fmi2SetDebugLogging", ANY_BUT_FATAL);
    if (!g)
        return fmi2Error;
    return after(g, inner.SetDebugLogging(g->c, loggingOn, nCategories, categories), 0);
}

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                           fmi2Real tolerance, fmi2Real startTime,
                                           fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Guard *g = enter(c, "fmi2SetupExperiment", INSTANTIATED);
    if (!g)
        return fmi2Error;
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        log_error(g, "fmi2SetupExperiment: startTime = %.15g s, stopTime = %.15g s "
                     "(defined: %d) is invalid: startTime must be finite and stopTime >= startTime",
                  startTime, stopTime, (int)stopTimeDefined);
        return fmi2Error;
    }
    fmi2Status s = inner.SetupExperiment(g->c, toleranceDefined, tolerance, startTime,
                                         stopTimeDefined, stopTime);
    if (s <= fmi2Warning)
        g->time = startTime;
    return after(g, s, 0);
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Guard *g = enter(c, "fmi2EnterInitializationMode", INSTANTIATED);
    if (!g)
        return fmi2Error;
    return after(g, inner.EnterInitializationMode(g->c), INITIALIZATION);
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Guard *g = enter(c, "fmi2ExitInitializationMode", INITIALIZATION);
    if (!g)
        return fmi2Error;
    return after(g, inner.ExitInitializationMode(g->c), STEP_COMPLETE);
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component c)
{
    Guard *g = enter(c, "fmi2Terminate", STEP_COMPLETE | STEP_FAILED);
    if (!g)
        return fmi2Error;
    return after(g, inner.Terminate(g->c), TERMINATED);
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component c)
{
    Guard *g = enter(c, "fmi2Reset", ANY_BUT_FATAL);
    if (!g)
        return fmi2Error;
    fmi2Status s = inner.Reset(g->c);
    if (s <= fmi2Warning)
        g->time = 0.0;
    return after(g, s, INSTANTIATED);
}

/* ------------------------------------------------------------------ get / set */
#define GETTER(T, Name)                                                                 \
    FMI2_Export fmi2Status fmi2Get##Name(fmi2Component c, const fmi2ValueReference vr[],   \
                                         size_t nvr, T value[])                          \
    {                                                                                   \
        Guard *g = enter(c, "fmi2Get" #Name, GET_STATES);                               \
        if (!g)                                                                         \
            return fmi2Error;                                                           \
        return after(g, inner.Get##Name(g->c, vr, nvr, value), 0);                      \
    }
#define SETTER(T, Name)                                                                 \
    FMI2_Export fmi2Status fmi2Set##Name(fmi2Component c, const fmi2ValueReference vr[],   \
                                         size_t nvr, const T value[])                    \
    {                                                                                   \
        Guard *g = enter(c, "fmi2Set" #Name, SET_STATES);                               \
        if (!g)                                                                         \
            return fmi2Error;                                                           \
        return after(g, inner.Set##Name(g->c, vr, nvr, value), 0);                      \
    }
GETTER(fmi2Real, Real)
GETTER(fmi2Integer, Integer)
GETTER(fmi2Boolean, Boolean)
GETTER(fmi2String, String)
SETTER(fmi2Real, Real)
SETTER(fmi2Integer, Integer)
SETTER(fmi2Boolean, Boolean)
SETTER(fmi2String, String)

/* ------------------------------------------------------------------ FMU state */
/* The serialised header (see the top of this file); format 1 had 32 bytes and began
 * with GUARD_MAGIC as a native u32. */
#define HEADER_SIZE 40
#define STATE_MAGIC "TSGS"
#define STATE_VERSION 2u
#define OLD_STATE_MAGIC GUARD_MAGIC /* format 1 */
/* The phases a state can be taken in (fmi2GetFMUstate is refused in Fatal). */
#define STATE_PHASES ANY_BUT_FATAL
/* What the Python side's refused state serialises to: this prefix, then the reason. */
#define REFUSED_PREFIX "TSREFUSED\n"
#define REFUSED_PREFIX_SIZE (sizeof REFUSED_PREFIX - 1)
#define MAX_REASON 400 /* bytes of the reason that are logged */

/* Is `p` exactly one of the phases a state can be taken in? */
static int is_state_phase(uint32_t p)
{
    return p != 0 && (p & (p - 1)) == 0 && (p & STATE_PHASES) == p;
}

static GuardState *as_state(Guard *g, fmi2FMUstate s, const char *function)
{
    GuardState *gs = (GuardState *)s;
    if (!gs || gs->magic != GUARD_MAGIC) {
        log_error(g, "%s: the FMUstate is not one this FMU created (or it was freed)", function);
        return NULL;
    }
    if (gs->model != g->model) {
        log_error(g, "%s: the FMUstate belongs to another FMU (another GUID)", function);
        return NULL;
    }
    return gs;
}

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Guard *g = enter(c, "fmi2GetFMUstate", ANY_BUT_FATAL);
    if (!g)
        return fmi2Error;
    if (!FMUstate) {
        log_error(g, "fmi2GetFMUstate: FMUstate pointer is NULL");
        return fmi2Error;
    }
    GuardState *gs = *FMUstate ? as_state(g, *FMUstate, "fmi2GetFMUstate") : NULL;
    if (*FMUstate && !gs)
        return fmi2Error;
    fmi2FMUstate taken = NULL;
    fmi2Status s = inner.GetFMUstate(g->c, &taken);
    if (s > fmi2Warning)
        return after(g, s, 0);
    if (gs) { /* overwrite the state the host passed in, as the standard asks */
        inner.FreeFMUstate(g->c, &gs->inner);
    } else {
        gs = calloc(1, sizeof *gs);
        if (!gs) {
            inner.FreeFMUstate(g->c, &taken);
            log_error(g, "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
        gs->magic = GUARD_MAGIC;
        gs->model = g->model;
    }
    gs->inner = taken;
    gs->phase = g->phase;
    gs->time = g->time;
    *FMUstate = gs;
    return s;
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    Guard *g = enter(c, "fmi2SetFMUstate", ANY_BUT_FATAL);
    if (!g)
        return fmi2Error;
    GuardState *gs = as_state(g, FMUstate, "fmi2SetFMUstate");
    if (!gs)
        return fmi2Error;
    fmi2Status s = inner.SetFMUstate(g->c, gs->inner);
    if (s <= fmi2Warning) {
        g->phase = gs->phase;
        g->time = gs->time;
    }
    return after(g, s, 0);
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Guard *g = enter(c, "fmi2FreeFMUstate", ANY_BUT_FATAL);
    if (!g)
        return fmi2Error;
    if (!FMUstate || !*FMUstate)
        return fmi2OK; /* freeing nothing is allowed */
    GuardState *gs = as_state(g, *FMUstate, "fmi2FreeFMUstate");
    if (!gs)
        return fmi2Error;
    fmi2Status s = inner.FreeFMUstate(g->c, &gs->inner);
    gs->magic = 0;
    free(gs);
    *FMUstate = NULL;
    return after(g, s, 0);
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate,
                                                  size_t *size)
{
    Guard *g = enter(c, "fmi2SerializedFMUstateSize", ANY_BUT_FATAL);
    if (!g)
        return fmi2Error;
    GuardState *gs = as_state(g, FMUstate, "fmi2SerializedFMUstateSize");
    if (!gs)
        return fmi2Error;
    size_t n = 0;
    fmi2Status s = inner.SerializedFMUstateSize(g->c, gs->inner, &n);
    if (s <= fmi2Warning)
        *size = HEADER_SIZE + n;
    return after(g, s, 0);
}

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                             fmi2Byte serializedState[], size_t size)
{
    Guard *g = enter(c, "fmi2SerializeFMUstate", ANY_BUT_FATAL);
    if (!g)
        return fmi2Error;
    GuardState *gs = as_state(g, FMUstate, "fmi2SerializeFMUstate");
    if (!gs)
        return fmi2Error;
    size_t n = 0;
    fmi2Status s = inner.SerializedFMUstateSize(g->c, gs->inner, &n);
    if (s > fmi2Warning)
        return after(g, s, 0);
    if (size != HEADER_SIZE + n) {
        log_error(g, "fmi2SerializeFMUstate: size = %zu bytes, expected %zu "
                     "(from fmi2SerializedFMUstateSize)", size, HEADER_SIZE + n);
        return fmi2Error;
    }
    uint32_t words[3] = {STATE_VERSION, (uint32_t)gs->phase, 0u}; /* version, phase, 0 */
    uint64_t inner_size = n;
    memcpy(serializedState, STATE_MAGIC, 4);
    memcpy(serializedState + 4, words, 12);
    memcpy(serializedState + 16, &gs->time, 8);
    memcpy(serializedState + 24, &inner_size, 8);
    memcpy(serializedState + 32, &g->model, 8);
    return after(g, inner.SerializeFMUstate(g->c, gs->inner, serializedState + HEADER_SIZE, n), 0);
}

/* 1 if the Python side refused `taken`, the state pythonfmu's fmi2DeSerializeFMUstate
 * just returned (its bytes begin with REFUSED_PREFIX), with the reason (printable,
 * at most MAX_REASON bytes and "...") in `reason`; 0 if not; -1 if an inner call
 * failed, with its status in *status. */
static int refused_state(Guard *g, fmi2FMUstate taken, char reason[MAX_REASON + 4],
                         fmi2Status *status)
{
    size_t n = 0;
    *status = inner.SerializedFMUstateSize(g->c, taken, &n);
    if (*status > fmi2Warning)
        return -1;
    if (n < REFUSED_PREFIX_SIZE)
        return 0;
    /* pythonfmu copies the first `size` bytes it was asked for: no more is needed */
    fmi2Byte head[REFUSED_PREFIX_SIZE + MAX_REASON];
    size_t m = n < sizeof head ? n : sizeof head;
    *status = inner.SerializeFMUstate(g->c, taken, head, m);
    if (*status > fmi2Warning)
        return -1;
    if (memcmp(head, REFUSED_PREFIX, REFUSED_PREFIX_SIZE) != 0)
        return 0;
    size_t k = 0;
    for (size_t i = REFUSED_PREFIX_SIZE; i < m && head[i]; i++) {
        unsigned char ch = (unsigned char)head[i];
        reason[k++] = ch < 0x20 || ch == 0x7F ? ' ' : (char)ch;
    }
    reason[k] = '\0';
    if (n > m) { /* cut: drop a UTF-8 sequence the cut left incomplete, mark the cut */
        for (int drop = 0; drop < 3 && k && !is_utf8(reason) &&
                           ((unsigned char)reason[k - 1] & 0x80); drop++)
            reason[--k] = '\0';
        memcpy(reason + k, "...", 4);
    }
    return 1;
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                               size_t size, fmi2FMUstate *FMUstate)
{
    Guard *g = enter(c, "fmi2DeSerializeFMUstate", ANY_BUT_FATAL);
    if (!g)
        return fmi2Error;
    if (!FMUstate) {
        log_error(g, "fmi2DeSerializeFMUstate: FMUstate pointer is NULL");
        return fmi2Error;
    }
    uint32_t first = 0, words[3] = {0, 0, 0}; /* version, phase, reserved */
    uint64_t inner_size = 0, model = 0;
    double time = 0.0;
    if (serializedState && size >= 4)
        memcpy(&first, serializedState, 4);
    if (first == OLD_STATE_MAGIC) {
        log_error(g, "fmi2DeSerializeFMUstate: the state was serialised by an older build of "
                     "this FMU (state format version 1); this build reads format version %u "
                     "only: take and serialise the state again with this build", STATE_VERSION);
        return fmi2Error;
    }
    if (!serializedState || size < 8 || memcmp(serializedState, STATE_MAGIC, 4) != 0) {
        log_error(g, "fmi2DeSerializeFMUstate: %zu bytes are not a state serialised by "
                     "this FMU (no state header)", size);
        return fmi2Error;
    }
    memcpy(words, serializedState + 4, 4);
    if (words[0] != STATE_VERSION) {
        log_error(g, "fmi2DeSerializeFMUstate: the state has format version %u, serialised by "
                     "%s build of this FMU; this build reads format version %u only", words[0],
                  words[0] < STATE_VERSION ? "an older" : "a newer", STATE_VERSION);
        return fmi2Error;
    }
    if (size < HEADER_SIZE) {
        log_error(g, "fmi2DeSerializeFMUstate: %zu bytes are not a state serialised by this FMU "
                     "(truncated: the header alone is %d bytes)", size, HEADER_SIZE);
        return fmi2Error;
    }
    memcpy(words, serializedState + 4, 12);
    memcpy(&time, serializedState + 16, 8);
    memcpy(&inner_size, serializedState + 24, 8);
    memcpy(&model, serializedState + 32, 8);
    if (inner_size != size - HEADER_SIZE || words[2] != 0) {
        log_error(g, "fmi2DeSerializeFMUstate: %zu bytes are not a state serialised by this FMU "
                     "(the header announces %llu bytes after it and reserved word %u; %zu bytes "
                     "follow it: truncated, extended or damaged)", size,
                  (unsigned long long)inner_size, words[2], size - HEADER_SIZE);
        return fmi2Error;
    }
    if (model != g->model) {
        log_error(g, "fmi2DeSerializeFMUstate: the state was serialised by another FMU "
                     "(another GUID)");
        return fmi2Error;
    }
    if (!is_state_phase(words[1])) {
        log_error(g, "fmi2DeSerializeFMUstate: the state's phase word 0x%08x is not one of the "
                     "phases a state can be taken in (Instantiated, Initialization Mode, "
                     "stepComplete, stepFailed, Terminated, Error); state refused, nothing "
                     "changed", words[1]);
        return fmi2Error;
    }
    if (!isfinite(time)) {
        log_error(g, "fmi2DeSerializeFMUstate: the state's communication time %.15g s is not "
                     "finite; state refused, nothing changed", time);
        return fmi2Error;
    }
    fmi2FMUstate taken = NULL;
    fmi2Status s = inner.DeSerializeFMUstate(g->c, serializedState + HEADER_SIZE,
                                             (size_t)inner_size, &taken);
    if (s > fmi2Warning)
        return after(g, s, 0);
    char reason[MAX_REASON + 4];
    fmi2Status checked = fmi2OK;
    int refused = refused_state(g, taken, reason, &checked);
    if (refused) {
        inner.FreeFMUstate(g->c, &taken);
        if (refused < 0)
            return after(g, checked, 0);
        log_error(g, "fmi2DeSerializeFMUstate: the state was refused: %s", reason);
        return fmi2Error;
    }
    GuardState *gs = calloc(1, sizeof *gs);
    if (!gs) {
        inner.FreeFMUstate(g->c, &taken);
        log_error(g, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    gs->magic = GUARD_MAGIC;
    gs->model = g->model;
    gs->inner = taken;
    gs->phase = (Phase)words[1];
    gs->time = time;
    *FMUstate = gs;
    return s > checked ? s : checked;
}

/* ------------------------------------------------------------------ derivatives */
FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c,
                                                    const fmi2ValueReference vUnknown_ref[],
                                                    size_t nUnknown,
                                                    const fmi2ValueReference vKnown_ref[],
                                                    size_t nKnown, const fmi2Real dvKnown[],
                                                    fmi2Real dvUnknown[])
{
    Guard *g = enter(c, "fmi2GetDirectionalDerivative", GET_STATES);
    if (!g)
        return fmi2Error;
    return after(g, inner.GetDirectionalDerivative(g->c, vUnknown_ref, nUnknown, vKnown_ref,
                                                   nKnown, dvKnown, dvUnknown), 0);
}

FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                                   size_t nvr, const fmi2Integer order[],
                                                   const fmi2Real value[])
{
    Guard *g = enter(c, "fmi2SetRealInputDerivatives", SET_STATES);
    if (!g)
        return fmi2Error;
    return after(g, inner.SetRealInputDerivatives(g->c, vr, nvr, order, value), 0);
}

FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                                    size_t nvr, const fmi2Integer order[],
                                                    fmi2Real value[])
{
    Guard *g = enter(c, "fmi2GetRealOutputDerivatives",
                     STEP_COMPLETE | STEP_FAILED | TERMINATED | ERROR);
    if (!g)
        return fmi2Error;
    return after(g, inner.GetRealOutputDerivatives(g->c, vr, nvr, order, value), 0);
}

/* ------------------------------------------------------------------ stepping */
FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                                  fmi2Real communicationStepSize,
                                  fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Guard *g = enter(c, "fmi2DoStep", STEP_COMPLETE | STEP_FAILED);
    if (!g)
        return fmi2Error;
    const double t = currentCommunicationPoint, h = communicationStepSize;
    if (!isfinite(h) || !(h > 0.0)) {
        log_error(g, "fmi2DoStep: communicationStepSize = %.15g s is invalid: must be finite "
                     "and > 0; call refused, the instance is unchanged", h);
        return fmi2Error;
    }
    if (h > g->max_step) {
        log_error(g, "fmi2DoStep: communicationStepSize = %.15g s is longer than this FMU's "
                     "limit of %.15g s (max_step_s in resources/" GUARD_FILE "); call refused, "
                     "the instance is unchanged: go on with steps of at most %.15g s",
                  h, g->max_step, g->max_step);
        return fmi2Error;
    }
    if (!isfinite(t) || fabs(t - g->time) > TIME_TOLERANCE(h, g->time)) {
        log_error(g, "fmi2DoStep: currentCommunicationPoint = %.15g s, expected %.15g s (the "
                     "end of the previous step, within %.3g s); call refused, the instance is "
                     "unchanged (to go back, restore a state with fmi2SetFMUstate)",
                  t, g->time, TIME_TOLERANCE(h, g->time));
        return fmi2Error;
    }
    fmi2Status s = inner.DoStep(g->c, t, h, noSetFMUStatePriorToCurrentPoint);
    if (s <= fmi2Warning) {
        g->time = t + h;
        g->phase = STEP_COMPLETE;
    } else if (s == fmi2Discard) {
        g->phase = STEP_FAILED;
    }
    return after(g, s, 0);
}

FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c)
{
    Guard *g = enter(c, "fmi2CancelStep", 0); /* doStep is synchronous: never pending */
    (void)g;
    return fmi2Error;
}

#define STATUS(T, Name)                                                                 \
    FMI2_Export fmi2Status fmi2Get##Name##Status(fmi2Component c, const fmi2StatusKind s, \
                                                 T *value)                              \
    {                                                                                   \
        Guard *g = enter(c, "fmi2Get" #Name "Status",                                   \
                         STEP_COMPLETE | STEP_FAILED | TERMINATED);                      \
        if (!g)                                                                         \
            return fmi2Error;                                                           \
        return after(g, inner.Get##Name##Status(g->c, s, value), 0);                    \
    }
STATUS(fmi2Status, )
STATUS(fmi2Real, Real)
STATUS(fmi2Integer, Integer)
STATUS(fmi2Boolean, Boolean)
STATUS(fmi2String, String)
