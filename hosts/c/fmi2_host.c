/*
 * fmi2_host: a minimal FMI 2.0 co-simulation host in C99 (no Python involved).
 *
 * Loads an unzipped FMU directory: reads modelDescription.xml (fmiVersion,
 * guid, CoSimulation modelIdentifier, DefaultExperiment, every ScalarVariable's
 * name / valueReference / type / causality / variability), dlopen()s
 * binaries/linux64/<modelIdentifier>.so, dlsym()s the fmi2 functions, then
 *
 *   fmi2Instantiate (co-simulation, logger on stderr) -> fmi2SetupExperiment
 *   -> fmi2EnterInitializationMode -> fmi2Set* (--set NAME=VALUE)
 *   -> fmi2ExitInitializationMode -> N x fmi2DoStep -> fmi2Terminate
 *   -> fmi2FreeInstance
 *
 * and prints the chosen variables as CSV (time first, [s]) on stdout after
 * initialisation and after every --every-th step.  Every status is checked: a
 * status other than fmi2OK, or an fmi2OK call during which the FMU logged a
 * message at fmi2Error or worse (pythonfmu cannot return an error status from
 * set or initialisation calls, so the project's FMUs log the refusal instead),
 * ends the run with a message on stderr that names the call.
 *
 * Build:  gcc -std=c99 -Wall -Wextra -Wpedantic -O2 -Iinclude -o fmi2_host fmi2_host.c -ldl
 * Usage:  fmi2_host --help;  see README.md for the libpython preload recipe.
 *
 * Exit status: 0 success; 1 an FMI call failed (message names the call);
 * 2 bad command line; 3 the FMU could not be loaded (files, XML, dlopen, dlsym).
 * The process ends with _exit() after fmi2FreeInstance, without dlclose() and
 * without running atexit handlers: see README.md ("Process exit") for why.
 */
#define _XOPEN_SOURCE 700 /* POSIX.1-2008 with XSI: realpath, strtok_r, dlopen */

#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

enum { EXIT_FMI = 1, EXIT_USAGE = 2, EXIT_LOAD = 3 };

/* ------------------------------------------------------------------ utilities */

static const char *g_prog = "fmi2_host";

static void die(int code, const char *fmt, ...)
{
    va_list ap;
    fflush(stdout);
    fprintf(stderr, "%s: ", g_prog);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
    fflush(stderr);
    _exit(code);
}

static void *xmalloc(size_t n)
{
    void *p = malloc(n ? n : 1);
    if (!p)
        die(EXIT_LOAD, "out of memory");
    return p;
}

static void *xrealloc(void *p, size_t n)
{
    p = realloc(p, n ? n : 1);
    if (!p)
        die(EXIT_LOAD, "out of memory");
    return p;
}

static char *xstrndup(const char *s, size_t n)
{
    char *d = xmalloc(n + 1);
    memcpy(d, s, n);
    d[n] = '\0';
    return d;
}

static char *xstrdup(const char *s) { return xstrndup(s, strlen(s)); }

static char *read_file(const char *path)
{
    FILE *f = fopen(path, "rb");
    size_t cap = 1 << 16, len = 0, got;
    char *buf;
    if (!f)
        die(EXIT_LOAD, "cannot open %s: %s", path, strerror(errno));
    buf = xmalloc(cap);
    while ((got = fread(buf + len, 1, cap - len - 1, f)) > 0) {
        len += got;
        if (cap - len - 1 == 0)
            buf = xrealloc(buf, cap *= 2);
    }
    if (ferror(f))
        die(EXIT_LOAD, "cannot read %s", path);
    fclose(f);
    buf[len] = '\0';
    return buf;
}

/* ------------------------------------------------------------------ model description */

typedef enum { VT_UNKNOWN, VT_REAL, VT_INTEGER, VT_BOOLEAN, VT_STRING, VT_ENUMERATION } vtype_t;

static const char *const VT_NAMES[] = {"?", "Real", "Integer", "Boolean", "String", "Enumeration"};

typedef struct {
    char *name;
    fmi2ValueReference vr;
    vtype_t type;
    char *causality;   /* default "local" */
    char *variability; /* default "continuous" */
} var_t;

typedef struct {
    char *fmi_version, *guid, *model_identifier;
    int has_cosim, has_experiment;
    double start, stop, step; /* DefaultExperiment, NAN when absent [s] */
    var_t *vars;
    size_t nvars, cap;
} model_t;

typedef struct {
    char *name, *value;
} attr_t;

#define MAX_ATTRS 64

/* Append the UTF-8 encoding of code point cp to out; returns bytes written. */
static size_t put_utf8(char *out, unsigned long cp)
{
    if (cp < 0x80) {
        out[0] = (char)cp;
        return 1;
    }
    if (cp < 0x800) {
        out[0] = (char)(0xC0 | (cp >> 6));
        out[1] = (char)(0x80 | (cp & 0x3F));
        return 2;
    }
    if (cp < 0x10000) {
        out[0] = (char)(0xE0 | (cp >> 12));
        out[1] = (char)(0x80 | ((cp >> 6) & 0x3F));
        out[2] = (char)(0x80 | (cp & 0x3F));
        return 3;
    }
    out[0] = (char)(0xF0 | (cp >> 18));
    out[1] = (char)(0x80 | ((cp >> 12) & 0x3F));
    out[2] = (char)(0x80 | ((cp >> 6) & 0x3F));
    out[3] = (char)(0x80 | (cp & 0x3F));
    return 4;
}

/* Copy an attribute value of length n, replacing the XML entities. */
static char *xml_unescape(const char *s, size_t n)
{
    char *out = xmalloc(n + 1), *o = out;
    const char *end = s + n;
    static const struct { const char *ent; char c; } named[] = {
        {"&amp;", '&'}, {"&lt;", '<'}, {"&gt;", '>'}, {"&quot;", '"'}, {"&apos;", '\''}};
    while (s < end) {
        size_t i, k;
        if (*s != '&') {
            *o++ = *s++;
            continue;
        }
        for (i = 0; i < sizeof named / sizeof named[0]; i++) {
            k = strlen(named[i].ent);
            if ((size_t)(end - s) >= k && strncmp(s, named[i].ent, k) == 0) {
                *o++ = named[i].c;
                s += k;
                break;
            }
        }
        if (i < sizeof named / sizeof named[0])
            continue;
        if (end - s > 3 && s[1] == '#') {
            char *stop;
            unsigned long cp = (s[2] == 'x' || s[2] == 'X') ? strtoul(s + 3, &stop, 16)
                                                            : strtoul(s + 2, &stop, 10);
            if (stop < end && *stop == ';' && cp > 0 && cp <= 0x10FFFF) {
                o += put_utf8(o, cp); /* never longer than the "&#...;" it replaces */
                s = stop + 1;
                continue;
            }
        }
        *o++ = *s++; /* a bare '&': keep it */
    }
    *o = '\0';
    return out;
}

static const char *attr_get(const attr_t *a, int n, const char *name)
{
    int i;
    for (i = 0; i < n; i++)
        if (strcmp(a[i].name, name) == 0)
            return a[i].value;
    return NULL;
}

static double parse_double_attr(const char *v, const char *what)
{
    char *end;
    double x;
    if (!v)
        return NAN;
    errno = 0;
    x = strtod(v, &end);
    if (end == v || *end != '\0' || errno)
        die(EXIT_LOAD, "modelDescription.xml: bad number %s=\"%s\"", what, v);
    return x;
}

static void start_element(model_t *m, const char *tag, attr_t *a, int na, int self_closing,
                          long *current)
{
    const char *v;
    if (strcmp(tag, "fmiModelDescription") == 0) {
        if ((v = attr_get(a, na, "fmiVersion")))
            m->fmi_version = xstrdup(v);
        if ((v = attr_get(a, na, "guid")))
            m->guid = xstrdup(v);
    } else if (strcmp(tag, "CoSimulation") == 0) {
        m->has_cosim = 1;
        if ((v = attr_get(a, na, "modelIdentifier")))
            m->model_identifier = xstrdup(v);
    } else if (strcmp(tag, "DefaultExperiment") == 0) {
        m->has_experiment = 1;
        m->start = parse_double_attr(attr_get(a, na, "startTime"), "startTime");
        m->stop = parse_double_attr(attr_get(a, na, "stopTime"), "stopTime");
        m->step = parse_double_attr(attr_get(a, na, "stepSize"), "stepSize");
    } else if (strcmp(tag, "ScalarVariable") == 0) {
        var_t *var;
        const char *name = attr_get(a, na, "name"), *vr = attr_get(a, na, "valueReference");
        char *end;
        unsigned long r;
        if (!name || !vr)
            die(EXIT_LOAD, "modelDescription.xml: ScalarVariable without name or valueReference");
        errno = 0;
        r = strtoul(vr, &end, 10);
        if (end == vr || *end || errno || r > 0xFFFFFFFFUL)
            die(EXIT_LOAD, "modelDescription.xml: %s: bad valueReference \"%s\"", name, vr);
        if (m->nvars == m->cap)
            m->vars = xrealloc(m->vars, (m->cap = m->cap ? 2 * m->cap : 256) * sizeof *m->vars);
        var = &m->vars[m->nvars];
        var->name = xstrdup(name);
        var->vr = (fmi2ValueReference)r;
        var->type = VT_UNKNOWN;
        v = attr_get(a, na, "causality");
        var->causality = xstrdup(v ? v : "local");
        v = attr_get(a, na, "variability");
        var->variability = xstrdup(v ? v : "continuous");
        *current = self_closing ? -1 : (long)m->nvars;
        m->nvars++;
    } else if (*current >= 0 && m->vars[*current].type == VT_UNKNOWN) {
        vtype_t t = strcmp(tag, "Real") == 0           ? VT_REAL
                    : strcmp(tag, "Integer") == 0      ? VT_INTEGER
                    : strcmp(tag, "Boolean") == 0      ? VT_BOOLEAN
                    : strcmp(tag, "String") == 0       ? VT_STRING
                    : strcmp(tag, "Enumeration") == 0  ? VT_ENUMERATION
                                                       : VT_UNKNOWN;
        m->vars[*current].type = t;
    }
}

/*
 * A minimal XML scanner: enough for modelDescription.xml (elements, quoted
 * attributes with entities, comments, processing instructions, CDATA,
 * DOCTYPE); character data is ignored.
 */
static void parse_model_description(const char *path, model_t *m)
{
    char *buf = read_file(path);
    const char *p = buf;
    long current = -1; /* index of the open ScalarVariable, or -1 */
    memset(m, 0, sizeof *m);
    m->start = m->stop = m->step = NAN;
    while ((p = strchr(p, '<')) != NULL) {
        const char *q, *name_start;
        char *tag;
        attr_t a[MAX_ATTRS];
        int na = 0, self_closing = 0, i;
        if (strncmp(p, "<!--", 4) == 0) {
            if (!(q = strstr(p + 4, "-->")))
                die(EXIT_LOAD, "%s: unterminated comment", path);
            p = q + 3;
            continue;
        }
        if (strncmp(p, "<![CDATA[", 9) == 0) {
            if (!(q = strstr(p + 9, "]]>")))
                die(EXIT_LOAD, "%s: unterminated CDATA section", path);
            p = q + 3;
            continue;
        }
        if (p[1] == '?' || p[1] == '!') {
            if (!(q = strchr(p, '>')))
                die(EXIT_LOAD, "%s: unterminated markup", path);
            p = q + 1;
            continue;
        }
        if (p[1] == '/') { /* end tag */
            if (strncmp(p + 2, "ScalarVariable", 14) == 0)
                current = -1;
            if (!(q = strchr(p, '>')))
                die(EXIT_LOAD, "%s: unterminated end tag", path);
            p = q + 1;
            continue;
        }
        name_start = ++p;
        while (*p && !strchr(" \t\r\n/>", *p))
            p++;
        tag = xstrndup(name_start, (size_t)(p - name_start));
        for (;;) {
            const char *an, *av;
            size_t anl;
            char quote;
            while (*p && strchr(" \t\r\n", *p))
                p++;
            if (*p == '>') {
                p++;
                break;
            }
            if (p[0] == '/' && p[1] == '>') {
                self_closing = 1;
                p += 2;
                break;
            }
            if (!*p)
                die(EXIT_LOAD, "%s: unterminated tag <%s", path, tag);
            an = p;
            while (*p && !strchr(" \t\r\n=/>", *p))
                p++;
            anl = (size_t)(p - an);
            while (*p && strchr(" \t\r\n", *p))
                p++;
            if (*p != '=' || anl == 0)
                die(EXIT_LOAD, "%s: malformed attribute in <%s>", path, tag);
            p++;
            while (*p && strchr(" \t\r\n", *p))
                p++;
            if (*p != '"' && *p != '\'')
                die(EXIT_LOAD, "%s: unquoted attribute value in <%s>", path, tag);
            quote = *p++;
            av = p;
            while (*p && *p != quote)
                p++;
            if (!*p)
                die(EXIT_LOAD, "%s: unterminated attribute value in <%s>", path, tag);
            if (na == MAX_ATTRS)
                die(EXIT_LOAD, "%s: more than %d attributes in <%s>", path, MAX_ATTRS, tag);
            a[na].name = xstrndup(an, anl);
            a[na].value = xml_unescape(av, (size_t)(p - av));
            na++;
            p++;
        }
        start_element(m, tag, a, na, self_closing, &current);
        for (i = 0; i < na; i++) {
            free(a[i].name);
            free(a[i].value);
        }
        free(tag);
    }
    free(buf);
    if (!m->fmi_version || strcmp(m->fmi_version, "2.0") != 0)
        die(EXIT_LOAD, "%s: fmiVersion is \"%s\", this host supports FMI 2.0 only", path,
            m->fmi_version ? m->fmi_version : "(missing)");
    if (!m->guid)
        die(EXIT_LOAD, "%s: no guid", path);
    if (!m->has_cosim || !m->model_identifier)
        die(EXIT_LOAD, "%s: no <CoSimulation modelIdentifier=...>: not a co-simulation FMU",
            path);
}

static const var_t *find_var(const model_t *m, const char *name)
{
    size_t i;
    for (i = 0; i < m->nvars; i++)
        if (strcmp(m->vars[i].name, name) == 0)
            return &m->vars[i];
    return NULL;
}

/* ------------------------------------------------------------------ FMI binding */

typedef struct {
    fmi2GetTypesPlatformTYPE *GetTypesPlatform;
    fmi2GetVersionTYPE *GetVersion;
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2DoStepTYPE *DoStep;
    fmi2GetRealTYPE *GetReal;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2GetBooleanTYPE *GetBoolean;
    fmi2SetRealTYPE *SetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2SetBooleanTYPE *SetBoolean;
} api_t;

/* dlsym() returns void *; copying the bits avoids the ISO C object/function
 * pointer conversion (POSIX guarantees they have the same representation). */
#define BIND(lib, api, field)                                                                  \
    do {                                                                                       \
        void *sym_ = dlsym(lib, "fmi2" #field);                                                \
        if (!sym_)                                                                             \
            die(EXIT_LOAD, "dlsym(\"fmi2" #field "\") failed: %s", dlerror());                 \
        memcpy(&(api)->field, &sym_, sizeof sym_);                                             \
    } while (0)

static void bind_api(void *lib, api_t *api)
{
    BIND(lib, api, GetTypesPlatform);
    BIND(lib, api, GetVersion);
    BIND(lib, api, Instantiate);
    BIND(lib, api, FreeInstance);
    BIND(lib, api, SetupExperiment);
    BIND(lib, api, EnterInitializationMode);
    BIND(lib, api, ExitInitializationMode);
    BIND(lib, api, Terminate);
    BIND(lib, api, DoStep);
    BIND(lib, api, GetReal);
    BIND(lib, api, GetInteger);
    BIND(lib, api, GetBoolean);
    BIND(lib, api, SetReal);
    BIND(lib, api, SetInteger);
    BIND(lib, api, SetBoolean);
}

static const char *status_name(fmi2Status s)
{
    switch (s) {
    case fmi2OK: return "fmi2OK";
    case fmi2Warning: return "fmi2Warning";
    case fmi2Discard: return "fmi2Discard";
    case fmi2Error: return "fmi2Error";
    case fmi2Fatal: return "fmi2Fatal";
    case fmi2Pending: return "fmi2Pending";
    }
    return "(invalid status)";
}

/* What the FMU logged during the current call. */
static fmi2Status g_logged_worst = fmi2OK;
static char g_last_error[2048];
static int g_quiet_log = 0;

/*
 * The logger prints the message verbatim.  FMI 2.0 makes `message` a printf
 * format, but pythonfmu passes the Python text as the format with no
 * arguments, so formatting it would be undefined behaviour for any '%' in a
 * traceback; the variadic arguments are therefore not used.
 */
/* Why a pythonfmu binary may not load, for a dlopen error naming a Python symbol. */
static const char *python_hint(const char *err)
{
    return strstr(err, "undefined symbol: _Py") || strstr(err, "undefined symbol: Py")
               ? "\n  (a pythonfmu binary that does not link libpython: preload it with "
                 "LD_PRELOAD=<LIBDIR>/<LDLIBRARY> of a Python with numpy and set PYTHONPATH "
                 "to its site-packages; hosts/c/run_host.sh does both, see hosts/c/README.md)"
               : "";
}

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    if (status > g_logged_worst && status != fmi2Pending)
        g_logged_worst = status;
    if (status >= fmi2Error && message) {
        strncpy(g_last_error, message, sizeof g_last_error - 1);
        g_last_error[sizeof g_last_error - 1] = '\0';
    }
    if (!g_quiet_log)
        fprintf(stderr, "[%s] %s %s: %s\n", instance ? instance : "?", status_name(status),
                category ? category : "", message ? message : "");
}

/* ------------------------------------------------------------------ command line */

/* One --set NAME=VALUE, parsed and checked against the model description. */
typedef struct {
    const var_t *var;
    fmi2Real real;
    fmi2Integer integer;
    fmi2Boolean boolean;
} setting_t;

typedef struct {
    const char *fmu_dir, *instance;
    long steps;
    double step, start;
    long every;
    int logging, list, ignore_logged_errors, normal_exit;
    int have_steps, have_step, have_start;
    char **set_args;
    size_t nset;
    char **out_args;
    size_t nout;
} options_t;

static void usage(FILE *f)
{
    fprintf(f,
        "usage: %s [options] FMU_DIR\n"
        "\n"
        "Run an unzipped FMI 2.0 co-simulation FMU and print variables as CSV on stdout.\n"
        "\n"
        "  --steps N            number of communication steps (default: DefaultExperiment\n"
        "                       (stopTime - startTime) / stepSize, else 1)\n"
        "  --step H             communication step size [s] (default: DefaultExperiment\n"
        "                       stepSize, else 1)\n"
        "  --start T0           start time [s] (default: DefaultExperiment startTime, else 0)\n"
        "  --set NAME=VALUE     set a parameter or input (Real, Integer or Boolean: true,\n"
        "                       false, 1, 0) in initialization mode; repeatable\n"
        "  --output NAME[,...]  variables to print, in order (repeatable; default: every\n"
        "                       variable with causality output)\n"
        "  --every K            print a row after every K-th step (default 1; the row at\n"
        "                       the start time and the row after the last step always)\n"
        "  --instance NAME      instance name (default: host)\n"
        "  --no-logging         instantiate with loggingOn = false\n"
        "  --ignore-logged-errors\n"
        "                       fail only on non-OK statuses, not on fmi2OK calls during\n"
        "                       which the FMU logged an error\n"
        "  --normal-exit        after fmi2FreeInstance, dlclose() the FMU and return from\n"
        "                       main (default: _exit(), see README.md \"Process exit\")\n"
        "  --list               print the variables (name, valueReference, type,\n"
        "                       causality, variability) as CSV and exit\n"
        "  --help               this text\n"
        "\n"
        "Exit status: 0 success, 1 an FMI call failed, 2 bad arguments, 3 FMU not loadable.\n",
        g_prog);
}

/* "--name value" or "--name=value"; returns the value or NULL if argv[*i] is not --name. */
static const char *opt_value(int argc, char **argv, int *i, const char *name)
{
    size_t n = strlen(name);
    if (strncmp(argv[*i], name, n) != 0)
        return NULL;
    if (argv[*i][n] == '=')
        return argv[*i] + n + 1;
    if (argv[*i][n] != '\0')
        return NULL;
    if (*i + 1 >= argc)
        die(EXIT_USAGE, "%s needs a value (see --help)", name);
    return argv[++*i];
}

static double parse_real_arg(const char *s, const char *what)
{
    char *end;
    double x;
    errno = 0;
    x = strtod(s, &end);
    if (end == s || *end || errno)
        die(EXIT_USAGE, "%s: \"%s\" is not a number", what, s);
    return x;
}

static long parse_long_arg(const char *s, const char *what, long lo)
{
    char *end;
    long x;
    errno = 0;
    x = strtol(s, &end, 10);
    if (end == s || *end || errno || x < lo)
        die(EXIT_USAGE, "%s: \"%s\" is not an integer >= %ld", what, s, lo);
    return x;
}

static void parse_args(int argc, char **argv, options_t *o)
{
    int i;
    const char *v;
    memset(o, 0, sizeof *o);
    o->instance = "host";
    o->every = 1;
    o->logging = 1;
    o->set_args = xmalloc((size_t)argc * sizeof *o->set_args);
    o->out_args = xmalloc((size_t)argc * sizeof *o->out_args);
    for (i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--help") == 0) {
            usage(stdout);
            exit(0);
        } else if ((v = opt_value(argc, argv, &i, "--steps"))) {
            o->steps = parse_long_arg(v, "--steps", 0);
            o->have_steps = 1;
        } else if ((v = opt_value(argc, argv, &i, "--step"))) {
            o->step = parse_real_arg(v, "--step");
            if (!(o->step > 0) || !isfinite(o->step))
                die(EXIT_USAGE, "--step must be a positive number of seconds, got %s", v);
            o->have_step = 1;
        } else if ((v = opt_value(argc, argv, &i, "--start"))) {
            o->start = parse_real_arg(v, "--start");
            o->have_start = 1;
        } else if ((v = opt_value(argc, argv, &i, "--set"))) {
            o->set_args[o->nset++] = (char *)v;
        } else if ((v = opt_value(argc, argv, &i, "--output"))) {
            o->out_args[o->nout++] = (char *)v;
        } else if ((v = opt_value(argc, argv, &i, "--every"))) {
            o->every = parse_long_arg(v, "--every", 1);
        } else if ((v = opt_value(argc, argv, &i, "--instance"))) {
            o->instance = v;
        } else if (strcmp(argv[i], "--no-logging") == 0) {
            o->logging = 0;
        } else if (strcmp(argv[i], "--ignore-logged-errors") == 0) {
            o->ignore_logged_errors = 1;
        } else if (strcmp(argv[i], "--normal-exit") == 0) {
            o->normal_exit = 1;
        } else if (strcmp(argv[i], "--list") == 0) {
            o->list = 1;
        } else if (argv[i][0] == '-' && argv[i][1] != '\0') {
            die(EXIT_USAGE, "unknown option %s (see --help)", argv[i]);
        } else if (!o->fmu_dir) {
            o->fmu_dir = argv[i];
        } else {
            die(EXIT_USAGE, "more than one FMU_DIR given: %s and %s", o->fmu_dir, argv[i]);
        }
    }
    if (!o->fmu_dir) {
        usage(stderr);
        die(EXIT_USAGE, "no FMU_DIR given");
    }
}

/* ------------------------------------------------------------------ running */

typedef struct {
    api_t api;
    fmi2Component c;
    int initialized;
    int ignore_logged_errors;
    const char *instance;
} run_t;

static run_t g_run;

static void finish(int code)
{
    fflush(stdout);
    fflush(stderr);
    /* See README.md "Process exit": no dlclose(), no exit(). */
    _exit(code);
}

/* Fail the run after call `what` returned `st`, shutting the instance down as far as the
 * standard allows for that status. */
static void fail_call(const char *what, fmi2Status st)
{
    run_t *r = &g_run;
    fflush(stdout);
    if (st == fmi2OK)
        fprintf(stderr, "%s: %s returned fmi2OK but the FMU logged %s (instance '%s')",
                g_prog, what, status_name(g_logged_worst), r->instance);
    else
        fprintf(stderr, "%s: %s returned %s (instance '%s')", g_prog, what, status_name(st),
                r->instance);
    if (g_last_error[0])
        fprintf(stderr, "; last FMU error message: %s", g_last_error);
    fputc('\n', stderr);
    if (r->c && st != fmi2Fatal) {
        if (st != fmi2Error && r->initialized) {
            fmi2Status ts = r->api.Terminate(r->c);
            if (ts != fmi2OK)
                fprintf(stderr, "%s: (cleanup) fmi2Terminate returned %s\n", g_prog,
                        status_name(ts));
        }
        r->api.FreeInstance(r->c);
    }
    finish(EXIT_FMI);
}

static void check(fmi2Status st, const char *what)
{
    if (st != fmi2OK || (!g_run.ignore_logged_errors && g_logged_worst >= fmi2Error))
        fail_call(what, st);
}

/* Call expression `call` with the per-call log state reset, then check its status. */
#define CALL(call, ...)                                                                        \
    do {                                                                                       \
        char what_[512];                                                                       \
        fmi2Status st_;                                                                        \
        g_logged_worst = fmi2OK;                                                               \
        g_last_error[0] = '\0';                                                                \
        st_ = (call);                                                                          \
        snprintf(what_, sizeof what_, __VA_ARGS__);                                            \
        check(st_, what_);                                                                     \
    } while (0)

static setting_t parse_setting(const model_t *m, const char *arg)
{
    const char *eq = strchr(arg, '=');
    char *name, *end;
    const char *text;
    setting_t st;
    memset(&st, 0, sizeof st);
    if (!eq || eq == arg)
        die(EXIT_USAGE, "--set %s: expected NAME=VALUE", arg);
    name = xstrndup(arg, (size_t)(eq - arg));
    text = eq + 1;
    if (!(st.var = find_var(m, name)))
        die(EXIT_USAGE, "--set %s: no variable '%s' in modelDescription.xml", arg, name);
    if (strcmp(st.var->causality, "output") == 0 || strcmp(st.var->variability, "constant") == 0)
        die(EXIT_USAGE, "--set %s: '%s' is a %s %s and cannot be set", arg, name,
            st.var->variability, st.var->causality);
    errno = 0;
    if (st.var->type == VT_REAL) {
        st.real = strtod(text, &end);
        if (end == text || *end || (errno && errno != ERANGE))
            die(EXIT_USAGE, "--set %s: \"%s\" is not a Real", arg, text);
    } else if (st.var->type == VT_INTEGER || st.var->type == VT_ENUMERATION) {
        long x = strtol(text, &end, 10);
        if (end == text || *end || errno || x < INT_MIN || x > INT_MAX)
            die(EXIT_USAGE, "--set %s: \"%s\" is not an Integer", arg, text);
        st.integer = (fmi2Integer)x;
    } else if (st.var->type == VT_BOOLEAN) {
        if (strcmp(text, "true") == 0 || strcmp(text, "1") == 0)
            st.boolean = fmi2True;
        else if (strcmp(text, "false") == 0 || strcmp(text, "0") == 0)
            st.boolean = fmi2False;
        else
            die(EXIT_USAGE, "--set %s: \"%s\" is not a Boolean (true, false, 1, 0)", arg, text);
    } else {
        die(EXIT_USAGE, "--set %s: '%s' is of type %s, not supported", arg, name,
            VT_NAMES[st.var->type]);
    }
    free(name);
    return st;
}

static void apply_setting(const setting_t *st)
{
    const char *name = st->var->name;
    fmi2ValueReference vr = st->var->vr;
    if (st->var->type == VT_REAL)
        CALL(g_run.api.SetReal(g_run.c, &vr, 1, &st->real), "fmi2SetReal(%s = %.17g)", name,
             st->real);
    else if (st->var->type == VT_BOOLEAN)
        CALL(g_run.api.SetBoolean(g_run.c, &vr, 1, &st->boolean), "fmi2SetBoolean(%s = %s)",
             name, st->boolean ? "true" : "false");
    else
        CALL(g_run.api.SetInteger(g_run.c, &vr, 1, &st->integer), "fmi2SetInteger(%s = %d)",
             name, (int)st->integer);
}

typedef struct {
    const var_t **vars;
    size_t n;
    fmi2ValueReference *vr[3]; /* per kind: Real, Integer, Boolean */
    size_t nk[3];
    size_t *slot; /* index of output i inside its kind's array */
    int *kind;
    fmi2Real *real;
    fmi2Integer *integer;
    fmi2Boolean *boolean;
} outputs_t;

static void add_output(outputs_t *o, const model_t *m, const char *name)
{
    const var_t *v = find_var(m, name);
    if (!v)
        die(EXIT_USAGE, "--output: no variable '%s' in modelDescription.xml", name);
    if (v->type != VT_REAL && v->type != VT_INTEGER && v->type != VT_BOOLEAN &&
        v->type != VT_ENUMERATION)
        die(EXIT_USAGE, "--output: '%s' is of type %s, not supported", name, VT_NAMES[v->type]);
    o->vars[o->n++] = v;
}

static void setup_outputs(outputs_t *o, const model_t *m, const options_t *opt)
{
    size_t i, k, cap = m->nvars + 1;
    memset(o, 0, sizeof *o);
    o->vars = xmalloc(cap * sizeof *o->vars);
    if (opt->nout) {
        for (i = 0; i < opt->nout; i++) {
            char *list = xstrdup(opt->out_args[i]), *save = NULL, *tok;
            for (tok = strtok_r(list, ",", &save); tok; tok = strtok_r(NULL, ",", &save)) {
                if (o->n == cap)
                    o->vars = xrealloc(o->vars, (cap *= 2) * sizeof *o->vars);
                add_output(o, m, tok);
            }
            free(list);
        }
    } else {
        for (i = 0; i < m->nvars; i++)
            if (strcmp(m->vars[i].causality, "output") == 0 && m->vars[i].type != VT_STRING)
                o->vars[o->n++] = &m->vars[i];
    }
    o->slot = xmalloc(o->n * sizeof *o->slot);
    o->kind = xmalloc(o->n * sizeof *o->kind);
    for (k = 0; k < 3; k++)
        o->vr[k] = xmalloc(o->n * sizeof *o->vr[k]);
    for (i = 0; i < o->n; i++) {
        vtype_t t = o->vars[i]->type;
        k = t == VT_REAL ? 0 : t == VT_BOOLEAN ? 2 : 1;
        o->kind[i] = (int)k;
        o->slot[i] = o->nk[k];
        o->vr[k][o->nk[k]++] = o->vars[i]->vr;
    }
    o->real = xmalloc(o->nk[0] * sizeof *o->real);
    o->integer = xmalloc(o->nk[1] * sizeof *o->integer);
    o->boolean = xmalloc(o->nk[2] * sizeof *o->boolean);
}

static void print_header(const outputs_t *o)
{
    size_t i;
    fputs("time", stdout);
    for (i = 0; i < o->n; i++)
        printf(",%s", o->vars[i]->name);
    fputc('\n', stdout);
}

static void print_row(outputs_t *o, double t)
{
    size_t i;
    if (o->nk[0])
        CALL(g_run.api.GetReal(g_run.c, o->vr[0], o->nk[0], o->real),
             "fmi2GetReal(%zu variables, t=%.17g)", o->nk[0], t);
    if (o->nk[1])
        CALL(g_run.api.GetInteger(g_run.c, o->vr[1], o->nk[1], o->integer),
             "fmi2GetInteger(%zu variables, t=%.17g)", o->nk[1], t);
    if (o->nk[2])
        CALL(g_run.api.GetBoolean(g_run.c, o->vr[2], o->nk[2], o->boolean),
             "fmi2GetBoolean(%zu variables, t=%.17g)", o->nk[2], t);
    printf("%.17g", t);
    for (i = 0; i < o->n; i++) {
        size_t s = o->slot[i];
        switch (o->kind[i]) {
        case 0: printf(",%.17g", o->real[s]); break;
        case 1: printf(",%d", (int)o->integer[s]); break;
        default: printf(",%d", o->boolean[s] ? 1 : 0); break;
        }
    }
    fputc('\n', stdout);
}

int main(int argc, char **argv)
{
    options_t opt;
    model_t m;
    outputs_t out;
    setting_t *settings;
    char *md_path, *lib_path, *real_dir, *resources;
    size_t n, i;
    void *lib;
    fmi2CallbackFunctions callbacks;
    double t0, h, t;
    long k, steps;

    parse_args(argc, argv, &opt);
    g_quiet_log = !opt.logging;

    real_dir = realpath(opt.fmu_dir, NULL);
    if (!real_dir)
        die(EXIT_LOAD, "%s: %s (give the directory of an unzipped FMU)", opt.fmu_dir,
            strerror(errno));
    n = strlen(real_dir) + 64;
    md_path = xmalloc(n);
    snprintf(md_path, n, "%s/modelDescription.xml", real_dir);
    parse_model_description(md_path, &m);

    if (opt.list) {
        printf("name,valueReference,type,causality,variability\n");
        for (i = 0; i < m.nvars; i++)
            printf("%s,%lu,%s,%s,%s\n", m.vars[i].name, (unsigned long)m.vars[i].vr,
                   VT_NAMES[m.vars[i].type], m.vars[i].causality, m.vars[i].variability);
        finish(0);
    }

    setup_outputs(&out, &m, &opt); /* validates --output before the FMU is loaded */
    settings = xmalloc(opt.nset * sizeof *settings);
    for (i = 0; i < opt.nset; i++) /* every --set checked before the FMU is loaded */
        settings[i] = parse_setting(&m, opt.set_args[i]);

    t0 = opt.have_start ? opt.start : (m.has_experiment && isfinite(m.start) ? m.start : 0.0);
    h = opt.have_step ? opt.step : (m.has_experiment && m.step > 0 ? m.step : 1.0);
    if (opt.have_steps)
        steps = opt.steps;
    else if (m.has_experiment && isfinite(m.stop) && m.stop > t0)
        steps = lround((m.stop - t0) / h);
    else
        steps = 1;

    n = strlen(real_dir) + strlen(m.model_identifier) + 64;
    lib_path = xmalloc(n);
    snprintf(lib_path, n, "%s/binaries/linux64/%s.so", real_dir, m.model_identifier);
    /* RTLD_NOW: unresolved symbols (e.g. libpython's, see README.md) fail here, loudly. */
    lib = dlopen(lib_path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        const char *err = dlerror();
        die(EXIT_LOAD, "dlopen(\"%s\") failed: %s%s", lib_path, err, python_hint(err));
    }
    bind_api(lib, &g_run.api);
    if (strcmp(g_run.api.GetVersion(), fmi2Version) != 0)
        die(EXIT_LOAD, "fmi2GetVersion() = \"%s\", expected \"%s\"", g_run.api.GetVersion(),
            fmi2Version);
    if (strcmp(g_run.api.GetTypesPlatform(), fmi2TypesPlatform) != 0)
        die(EXIT_LOAD, "fmi2GetTypesPlatform() = \"%s\", expected \"%s\"",
            g_run.api.GetTypesPlatform(), fmi2TypesPlatform);

    n = strlen(real_dir) + 32;
    resources = xmalloc(n);
    /* pythonfmu strips "file://" and does not percent-decode, so the path goes in as is. */
    snprintf(resources, n, "file://%s/resources", real_dir);

    callbacks.logger = logger;
    callbacks.allocateMemory = calloc;
    callbacks.freeMemory = free;
    callbacks.stepFinished = NULL;
    callbacks.componentEnvironment = NULL;
    g_run.instance = opt.instance;
    g_run.ignore_logged_errors = opt.ignore_logged_errors;

    g_logged_worst = fmi2OK;
    g_last_error[0] = '\0';
    g_run.c = g_run.api.Instantiate(opt.instance, fmi2CoSimulation, m.guid, resources,
                                    &callbacks, fmi2False, opt.logging ? fmi2True : fmi2False);
    if (!g_run.c && strstr(g_last_error, "cannot load pythonfmu's binary")) {
        /* The FMI guard loads pythonfmu's binary at instantiation: same failure as above. */
        die(EXIT_LOAD, "fmi2Instantiate(\"%s\") failed: %s%s", opt.instance, g_last_error,
            python_hint(g_last_error));
    }
    if (!g_run.c) {
        fflush(stdout);
        fprintf(stderr, "%s: fmi2Instantiate(\"%s\", fmi2CoSimulation, guid %s, %s) returned "
                "NULL%s%s\n", g_prog, opt.instance, m.guid, resources,
                g_last_error[0] ? "; last FMU error message: " : "", g_last_error);
        finish(EXIT_FMI);
    }
    if (!opt.ignore_logged_errors && g_logged_worst >= fmi2Error)
        fail_call("fmi2Instantiate", fmi2OK);

    CALL(g_run.api.SetupExperiment(g_run.c, fmi2False, 0.0, t0, fmi2True, t0 + steps * h),
         "fmi2SetupExperiment(startTime=%.17g, stopTime=%.17g)", t0, t0 + steps * h);
    CALL(g_run.api.EnterInitializationMode(g_run.c), "fmi2EnterInitializationMode");
    for (i = 0; i < opt.nset; i++)
        apply_setting(&settings[i]);
    CALL(g_run.api.ExitInitializationMode(g_run.c), "fmi2ExitInitializationMode");
    g_run.initialized = 1;

    print_header(&out);
    print_row(&out, t0);
    for (k = 0; k < steps; k++) {
        t = t0 + (double)k * h; /* no accumulated rounding over long runs */
        CALL(g_run.api.DoStep(g_run.c, t, h, fmi2True), "fmi2DoStep(t=%.17g, h=%.17g)", t, h);
        if ((k + 1) % opt.every == 0 || k + 1 == steps)
            print_row(&out, t0 + (double)(k + 1) * h);
    }

    CALL(g_run.api.Terminate(g_run.c), "fmi2Terminate");
    g_run.initialized = 0;
    g_run.api.FreeInstance(g_run.c);
    g_run.c = NULL;
    if (opt.normal_exit) {
        fflush(stdout);
        if (dlclose(lib) != 0)
            die(EXIT_LOAD, "dlclose failed: %s", dlerror());
        return 0;
    }
    finish(0);
    return 0;
}
