/* A co-simulation master that adds up time, as the FMU Compliance Checker does:
 *
 *     t = 0; while (t < t_end) { h' = min(h, t_end - t); doStep(t, h'); t += h'; }
 *
 * so its communication points drift a few ulps off k * h and its last step is t_end - t (such as
 * 0.0010000000028735911 s), or a tiny remainder. Inputs are held at the values given; at the end
 * it prints the number of doStep calls, the FMU's time and the requested outputs (%.17g), then
 * "freed" once the instance is freed.
 *
 *   master BINARY.so GUID RESOURCE_URI H T_END "vr=value,..." "vr,..."
 *
 * Built with -DFMI_VERSION=2 or 3 against the standard's headers. Exit status 1 on any non-OK
 * status (the FMU's log messages go to stderr), 2 on bad arguments or a missing symbol.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if FMI_VERSION == 2
#include "fmi2Functions.h"
typedef fmi2ValueReference vr_t;
#else
#include "fmi3Functions.h"
typedef fmi3ValueReference vr_t;
#endif

static void *lib;
static void *sym(const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "master: %s missing\n", name);
        exit(2);
    }
    return f;
}

static size_t parse_vrs(const char *s, vr_t vr[], double val[], size_t cap) {
    size_t n = 0;
    char *buf = strdup(s), *save = NULL;
    for (char *tok = strtok_r(buf, ",", &save); tok && n < cap; tok = strtok_r(NULL, ",", &save)) {
        vr[n] = (vr_t)strtoul(tok, NULL, 10);
        const char *eq = strchr(tok, '=');
        if (val) val[n] = eq ? strtod(eq + 1, NULL) : 0.0;
        n++;
    }
    free(buf);
    return n;
}

#if FMI_VERSION == 2
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status st, fmi2String cat, fmi2String msg,
                   ...) {
    va_list ap;
    (void)env;
    va_start(ap, msg);
    fprintf(stderr, "[%s %d %s] ", name, (int)st, cat);
    vfprintf(stderr, msg, ap);
    fputc('\n', stderr);
    va_end(ap);
}
#else
static void logger(fmi3InstanceEnvironment env, fmi3Status st, fmi3String cat, fmi3String msg) {
    (void)env;
    fprintf(stderr, "[%d %s] %s\n", (int)st, cat, msg);
}
#endif

/* printed (and flushed) before the instance is freed: a crash at exit cannot hide the results */
static void report(long steps, double fmu_time, double t, const vr_t vr[], const double val[], size_t n) {
    printf("steps %ld\ntime %.17g\nmaster_time %.17g\n", steps, fmu_time, t);
    for (size_t i = 0; i < n; i++) printf("out %u %.17g\n", (unsigned)vr[i], val[i]);
    fflush(stdout);
}

int main(int argc, char **argv) {
    if (argc != 8) {
        fprintf(stderr, "usage: master BINARY GUID RESOURCE_URI H T_END IN OUT\n");
        return 2;
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "master: %s\n", dlerror());
        return 2;
    }
    const double h = strtod(argv[4], NULL), t_end = strtod(argv[5], NULL);
    vr_t in_vr[64], out_vr[64];
    double in_val[64], out_val[64];
    const size_t n_in = parse_vrs(argv[6], in_vr, in_val, 64), n_out = parse_vrs(argv[7], out_vr, NULL, 64);
    long steps = 0;
    double t = 0.0, fmu_time = -1.0;
    vr_t time_vr = 0;
#if FMI_VERSION == 2
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = ((fmi2InstantiateTYPE *)sym("fmi2Instantiate"))("m", fmi2CoSimulation, argv[2], argv[3], &cb,
                                                                      fmi2False, fmi2False);
    if (!c) return 1;
    fmi2DoStepTYPE *do_step = (fmi2DoStepTYPE *)sym("fmi2DoStep");
    fmi2GetRealTYPE *get = (fmi2GetRealTYPE *)sym("fmi2GetReal");
    if (((fmi2SetupExperimentTYPE *)sym("fmi2SetupExperiment"))(c, fmi2False, 0.0, 0.0, fmi2True, t_end) ||
        ((fmi2EnterInitializationModeTYPE *)sym("fmi2EnterInitializationMode"))(c) ||
        ((fmi2ExitInitializationModeTYPE *)sym("fmi2ExitInitializationMode"))(c) ||
        ((fmi2SetRealTYPE *)sym("fmi2SetReal"))(c, in_vr, n_in, in_val))
        return 1;
    while (t < t_end) {
        const double step = t + h > t_end ? t_end - t : h;
        if (do_step(c, t, step, fmi2True) != fmi2OK) {
            fprintf(stderr, "master: doStep(%.17g, %.17g) failed after %ld steps\n", t, step, steps);
            return 1;
        }
        t += step;
        steps++;
    }
    if (get(c, out_vr, n_out, out_val) || get(c, &time_vr, 1, &fmu_time)) return 1;
    report(steps, fmu_time, t, out_vr, out_val, n_out);
    ((fmi2TerminateTYPE *)sym("fmi2Terminate"))(c);
    ((fmi2FreeInstanceTYPE *)sym("fmi2FreeInstance"))(c);
#else
    fmi3Instance c = ((fmi3InstantiateCoSimulationTYPE *)sym("fmi3InstantiateCoSimulation"))(
        "m", argv[2], argv[3], fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL, logger, NULL);
    if (!c) return 1;
    fmi3DoStepTYPE *do_step = (fmi3DoStepTYPE *)sym("fmi3DoStep");
    fmi3GetFloat64TYPE *get = (fmi3GetFloat64TYPE *)sym("fmi3GetFloat64");
    if (((fmi3EnterInitializationModeTYPE *)sym("fmi3EnterInitializationMode"))(c, fmi3False, 0.0, 0.0, fmi3True,
                                                                                t_end) ||
        ((fmi3ExitInitializationModeTYPE *)sym("fmi3ExitInitializationMode"))(c) ||
        ((fmi3SetFloat64TYPE *)sym("fmi3SetFloat64"))(c, in_vr, n_in, in_val, n_in))
        return 1;
    while (t < t_end) {
        const double step = t + h > t_end ? t_end - t : h;
        fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
        fmi3Float64 last = 0.0;
        if (do_step(c, t, step, fmi3True, &event, &terminate, &early, &last) != fmi3OK) {
            fprintf(stderr, "master: doStep(%.17g, %.17g) failed after %ld steps\n", t, step, steps);
            return 1;
        }
        t += step;
        steps++;
    }
    if (get(c, out_vr, n_out, out_val, n_out) || get(c, &time_vr, 1, &fmu_time, 1)) return 1;
    report(steps, fmu_time, t, out_vr, out_val, n_out);
    ((fmi3TerminateTYPE *)sym("fmi3Terminate"))(c);
    ((fmi3FreeInstanceTYPE *)sym("fmi3FreeInstance"))(c);
#endif
    puts("freed");
    return 0;
}
