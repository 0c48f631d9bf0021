/* A minimal FMI 2.0 co-simulation master in C, to time doStep without any Python.
 *
 * Loads the binary of an unzipped FMU with dlopen, instantiates it with the
 * standard callbacks, initialises it, then runs N communication steps of
 * size dt: set one real input (u_k = amplitude * sin(omega * k * dt)),
 * fmi2DoStep(k * dt, dt), get one real output. Prints the wall time of the
 * loop and the rate; writes the N outputs as raw doubles to OUT so the
 * driver (benchmarks/fmu_doStep.py) can compare them with fmpy's.
 *
 * Build: gcc -O2 -I <fmpy>/c-code fmu_c_master.c -ldl -o fmu_c_master
 * Run:   fmu_c_master UNZIPDIR MODEL_ID GUID DT N VR_IN VR_OUT AMPLITUDE OMEGA OUT
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s] status %d %s: ", instance ? instance : "?", (int)status, category ? category : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static void *load(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "fmu_c_master: the FMU binary has no %s\n", name);
        exit(2);
    }
    return f;
}

#define CHECK(call)                                                                  \
    do {                                                                             \
        fmi2Status st_ = (call);                                                     \
        if (st_ > fmi2Warning) {                                                     \
            fprintf(stderr, "fmu_c_master: %s failed with status %d\n", #call, st_); \
            return 1;                                                                \
        }                                                                            \
    } while (0)

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc != 11) {
        fprintf(stderr, "usage: %s UNZIPDIR MODEL_ID GUID DT N VR_IN VR_OUT AMPLITUDE OMEGA OUT\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1], *id = argv[2], *guid = argv[3], *out_path = argv[10];
    const double dt = atof(argv[4]), amplitude = atof(argv[8]), omega = atof(argv[9]);
    const long n = atol(argv[5]);
    const fmi2ValueReference vr_in = (fmi2ValueReference)atol(argv[6]), vr_out = (fmi2ValueReference)atol(argv[7]);

    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "fmu_c_master: cannot load %s: %s\n", path, dlerror());
        return 2;
    }
    fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)load(lib, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)load(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)load(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *leave = (fmi2ExitInitializationModeTYPE *)load(lib, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE *set_real = (fmi2SetRealTYPE *)load(lib, "fmi2SetReal");
    fmi2GetRealTYPE *get_real = (fmi2GetRealTYPE *)load(lib, "fmi2GetReal");
    fmi2DoStepTYPE *do_step = (fmi2DoStepTYPE *)load(lib, "fmi2DoStep");
    fmi2TerminateTYPE *terminate = (fmi2TerminateTYPE *)load(lib, "fmi2Terminate");
    fmi2FreeInstanceTYPE *free_instance = (fmi2FreeInstanceTYPE *)load(lib, "fmi2FreeInstance");

    const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("c_master", fmi2CoSimulation, guid, resources, &callbacks, fmi2False, fmi2False);
    if (!c) {
        fprintf(stderr, "fmu_c_master: fmi2Instantiate failed\n");
        return 1;
    }
    CHECK(setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(enter(c));
    CHECK(leave(c));

    double *y = malloc((size_t)(n > 0 ? n : 1) * sizeof *y);
    if (!y) return 1;
    const double t0 = now();
    for (long k = 0; k < n; ++k) {
        const double u = amplitude * sin(omega * (double)k * dt);
        CHECK(set_real(c, &vr_in, 1, &u));
        CHECK(do_step(c, (double)k * dt, dt, fmi2True));
        CHECK(get_real(c, &vr_out, 1, &y[k]));
    }
    const double elapsed = now() - t0;
    CHECK(terminate(c));
    free_instance(c);

    FILE *f = fopen(out_path, "wb");
    if (!f || fwrite(y, sizeof *y, (size_t)n, f) != (size_t)n || fclose(f) != 0) {
        fprintf(stderr, "fmu_c_master: cannot write %s\n", out_path);
        return 1;
    }
    free(y);
    printf("steps %ld seconds %.9f steps_per_s %.1f us_per_step %.4f\n", n, elapsed, (double)n / elapsed,
           1e6 * elapsed / (double)n);
    return 0;
}
