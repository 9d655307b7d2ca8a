/* The raw C yardstick for benchmarks/cosim_step.py: the same FMUs stepped from C.
 *
 * usage: fmu_loop STEPS DT  SO GUID NIN NOUT  [SO GUID NIN NOUT ...]
 * For each FMU, NIN input and then NOUT output value references are read from stdin. Every
 * step sets the inputs (constant values: the cost of the call is what is measured), steps the
 * FMU and reads its outputs. Prints the nanoseconds per co-simulation step over all FMUs.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

#define MAX_FMUS 8
#define MAX_VARS 32

typedef struct {
    fmi2Component c;
    fmi2SetRealTYPE *setReal;
    fmi2GetRealTYPE *getReal;
    fmi2DoStepTYPE *doStep;
    fmi2ValueReference in[MAX_VARS], out[MAX_VARS];
    size_t nin, nout;
    fmi2Real inv[MAX_VARS], outv[MAX_VARS];
} Slave;

static void logger(fmi2ComponentEnvironment e, fmi2String name, fmi2Status s, fmi2String cat, fmi2String msg, ...) {
    (void)e; (void)cat;
    if (s > fmi2Warning) fprintf(stderr, "[%s] %s\n", name, msg);
}

static void *symbol(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) { fprintf(stderr, "missing symbol %s\n", name); exit(2); }
    return f;
}

int main(int argc, char **argv) {
    if (argc < 7 || (argc - 3) % 4 != 0) {
        fprintf(stderr, "usage: %s STEPS DT SO GUID NIN NOUT ...\n", argv[0]);
        return 2;
    }
    long steps = atol(argv[1]);
    double dt = atof(argv[2]);
    int n = (argc - 3) / 4;
    static Slave slaves[MAX_FMUS];
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    for (int i = 0; i < n && i < MAX_FMUS; i++) {
        Slave *s = &slaves[i];
        void *lib = dlopen(argv[3 + 4 * i], RTLD_NOW | RTLD_LOCAL);
        if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 2; }
        fmi2InstantiateTYPE *instantiate = symbol(lib, "fmi2Instantiate");
        s->setReal = symbol(lib, "fmi2SetReal");
        s->getReal = symbol(lib, "fmi2GetReal");
        s->doStep = symbol(lib, "fmi2DoStep");
        s->c = instantiate("bench", fmi2CoSimulation, argv[4 + 4 * i], "", &callbacks, fmi2False, fmi2False);
        if (!s->c) { fprintf(stderr, "instantiate failed for %s\n", argv[3 + 4 * i]); return 2; }
        s->nin = (size_t)atoi(argv[5 + 4 * i]);
        s->nout = (size_t)atoi(argv[6 + 4 * i]);
        for (size_t k = 0; k < s->nin; k++) if (scanf("%u", &s->in[k]) != 1) return 3;
        for (size_t k = 0; k < s->nout; k++) if (scanf("%u", &s->out[k]) != 1) return 3;
        ((fmi2SetupExperimentTYPE *)symbol(lib, "fmi2SetupExperiment"))(s->c, fmi2False, 0, 0, fmi2False, 0);
        ((fmi2EnterInitializationModeTYPE *)symbol(lib, "fmi2EnterInitializationMode"))(s->c);
        ((fmi2ExitInitializationModeTYPE *)symbol(lib, "fmi2ExitInitializationMode"))(s->c);
    }
    struct timespec a, b;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (long k = 0; k < steps; k++) {
        for (int i = 0; i < n; i++) {
            Slave *s = &slaves[i];
            if (s->nin) s->setReal(s->c, s->in, s->nin, s->inv);
            if (s->doStep(s->c, k * dt, dt, fmi2True) > fmi2Warning) { fprintf(stderr, "doStep failed\n"); return 4; }
            s->getReal(s->c, s->out, s->nout, s->outv);
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    double ns = ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / (double)steps;
    printf("%.3f\n", ns);
    return 0;
}
