/*
 * fmi2_guard.c - FMI 2.0 co-simulation state machine and time checks in front of
 * pythonfmu's binary.
 *
 * Why: pythonfmu 0.7.0's C++ wrapper forwards every call to Python and can only
 * answer fmi2OK, fmi2Discard (doStep returned False) or fmi2Fatal (an exception).
 * It does not know the FMI state machine, does not check the communication time
 * and frees an instance twice if asked to. This library is what the host loads
 * (binaries/linux64/<modelIdentifier>.so); it keeps one small record per instance,
 * answers misuse with fmi2Error and a logged message, and forwards every valid
 * call to pythonfmu's binary, shipped beside it as <modelIdentifier>.pythonfmu.so.
 *
 * Rules (FMI 2.0.4, section 4.2.4, the co-simulation state machine):
 *  - each function is accepted only in the states the standard allows it in;
 *    a refused call returns fmi2Error, logs why and changes nothing (the
 *    instance stays in its state, so the master can go on correctly);
 *  - fmi2DoStep needs a finite communicationStepSize > 0 and a
 *    currentCommunicationPoint equal to the end of the previous step (the start
 *    time before the first), within TIME_TOLERANCE; fmi2SetFMUstate moves that
 *    time back with the state, which is how a master rolls back;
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
 * the GUID, so that no FMU takes another's state), and serialised with a 32-byte
 * header in front of pythonfmu's bytes.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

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
    char msg[1024];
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
    fmi2Component c = inner.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation,
                                        functions, visible, loggingOn);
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
#define HEADER_SIZE 32 /* magic u32, phase u32, time f64, inner size u64, model u64 */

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
    uint32_t head[2] = {GUARD_MAGIC, (uint32_t)gs->phase};
    uint64_t inner_size = n;
    memcpy(serializedState, head, 8);
    memcpy(serializedState + 8, &gs->time, 8);
    memcpy(serializedState + 16, &inner_size, 8);
    memcpy(serializedState + 24, &g->model, 8);
    return after(g, inner.SerializeFMUstate(g->c, gs->inner, serializedState + HEADER_SIZE, n), 0);
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                               size_t size, fmi2FMUstate *FMUstate)
{
    Guard *g = enter(c, "fmi2DeSerializeFMUstate", ANY_BUT_FATAL);
    if (!g)
        return fmi2Error;
    uint32_t head[2] = {0, 0};
    uint64_t inner_size = 0, model = 0;
    double time = 0.0;
    if (serializedState && size >= HEADER_SIZE) {
        memcpy(head, serializedState, 8);
        memcpy(&time, serializedState + 8, 8);
        memcpy(&inner_size, serializedState + 16, 8);
        memcpy(&model, serializedState + 24, 8);
    }
    if (!FMUstate || head[0] != GUARD_MAGIC || inner_size != size - HEADER_SIZE ||
        !(head[1] & ANY_BUT_FATAL) || !isfinite(time)) {
        log_error(g, "fmi2DeSerializeFMUstate: %zu bytes are not a state serialised by "
                     "this FMU", size);
        return fmi2Error;
    }
    if (model != g->model) {
        log_error(g, "fmi2DeSerializeFMUstate: the state was serialised by another FMU "
                     "(another GUID)");
        return fmi2Error;
    }
    fmi2FMUstate taken = NULL;
    fmi2Status s = inner.DeSerializeFMUstate(g->c, serializedState + HEADER_SIZE,
                                             (size_t)inner_size, &taken);
    if (s > fmi2Warning)
        return after(g, s, 0);
    GuardState *gs = calloc(1, sizeof *gs);
    if (!gs) {
        inner.FreeFMUstate(g->c, &taken);
        log_error(g, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    gs->magic = GUARD_MAGIC;
    gs->model = g->model;
    gs->inner = taken;
    gs->phase = (Phase)head[1];
    gs->time = time;
    *FMUstate = gs;
    return s;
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
