/* The raw C yardstick for benchmarks/monitor_fmu.py: one exported monitor FMU stepped from C,
 * beside the monitor's kernel stepping the same lowered program without the FMI layer.
 *
 * usage: monitor_fmu_loop STEPS DT SO GUID PROGRAM
 * PROGRAM is a text file: n_code n_pre n_slots n_inputs n_dstate n_istate root, the code rows,
 * the consts count and consts, dstate_init, istate_init, then the number of FMU inputs, their
 * value references and the value reference of rho. Row column j feeds kernel input j and FMU
 * input j (the FMU computes derived signals itself; the kernel reads them as inputs).
 * Inputs cycle through 4096 precomputed rows (slowly varying, so verdicts change and windows
 * hold several candidates). Prints three numbers, ns per step, best of 5 runs each:
 * FMU setReal+doStep+getReal, FMU doStep alone, kernel pstl_step.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"
#include "kernel.c"

#define ROWS 4096
#define REPEATS 5

static void logger(fmi2ComponentEnvironment e, fmi2String name, fmi2Status s, fmi2String cat, fmi2String msg, ...) {
    (void)e; (void)cat;
    if (s > fmi2Warning) fprintf(stderr, "[%s] %s\n", name, msg);
}

static void *symbol(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) { fprintf(stderr, "missing symbol %s\n", name); exit(2); }
    return f;
}

static double now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e9 + t.tv_nsec;
}

static int64_t read_int(FILE *f) { long long v; if (fscanf(f, "%lld", &v) != 1) exit(3); return (int64_t)v; }
static double read_double(FILE *f) { double v; if (fscanf(f, "%lf", &v) != 1) exit(3); return v; }

int main(int argc, char **argv) {
    if (argc != 6) { fprintf(stderr, "usage: %s STEPS DT SO GUID PROGRAM\n", argv[0]); return 2; }
    long steps = atol(argv[1]);
    double dt = atof(argv[2]);
    FILE *f = fopen(argv[5], "r");
    if (!f) { perror(argv[5]); return 2; }
    pstl_ctx c;
    memset(&c, 0, sizeof c);
    c.n_code = read_int(f); c.n_pre = read_int(f); c.n_mon = 1; c.n_slots = read_int(f);
    c.n_inputs = read_int(f); c.n_dstate = read_int(f); c.n_istate = read_int(f); c.root = read_int(f);
    int64_t *code = malloc(sizeof(int64_t) * 7 * c.n_code);
    for (int64_t i = 0; i < 7 * c.n_code; i++) code[i] = read_int(f);
    int64_t n_consts = read_int(f);
    double *consts = malloc(sizeof(double) * (n_consts + 1));
    for (int64_t i = 0; i < n_consts; i++) consts[i] = read_double(f);
    double *dstate = malloc(sizeof(double) * c.n_dstate), *slots = calloc(c.n_slots, sizeof(double));
    int64_t *istate = malloc(sizeof(int64_t) * c.n_istate), err[3];
    for (int64_t i = 0; i < c.n_dstate; i++) dstate[i] = read_double(f);
    for (int64_t i = 0; i < c.n_istate; i++) istate[i] = read_int(f);
    int64_t n_fmu = read_int(f), width = n_fmu > c.n_inputs ? n_fmu : c.n_inputs;
    fmi2ValueReference *in_vr = malloc(sizeof *in_vr * (n_fmu + 1)), rho_vr;
    for (int64_t i = 0; i < n_fmu; i++) in_vr[i] = (fmi2ValueReference)read_int(f);
    rho_vr = (fmi2ValueReference)read_int(f);
    fclose(f);
    c.code = code; c.consts = consts; c.slots = slots; c.dstate = dstate; c.istate = istate; c.err = err;

    double *rows = malloc(sizeof(double) * ROWS * (width + 1));
    for (int r = 0; r < ROWS; r++)
        for (int64_t j = 0; j < width; j++) rows[r * width + j] = 10.0 * sin(r / (40.0 + 7.0 * j)) + j;

    void *lib = dlopen(argv[3], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 2; }
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component fmu = ((fmi2InstantiateTYPE *)symbol(lib, "fmi2Instantiate"))(
        "bench", fmi2CoSimulation, argv[4], "", &callbacks, fmi2False, fmi2False);
    if (!fmu) { fprintf(stderr, "instantiate failed\n"); return 2; }
    fmi2SetRealTYPE *set_real = symbol(lib, "fmi2SetReal");
    fmi2GetRealTYPE *get_real = symbol(lib, "fmi2GetReal");
    fmi2DoStepTYPE *do_step = symbol(lib, "fmi2DoStep");
    ((fmi2SetupExperimentTYPE *)symbol(lib, "fmi2SetupExperiment"))(fmu, fmi2False, 0, 0, fmi2False, 0);
    ((fmi2EnterInitializationModeTYPE *)symbol(lib, "fmi2EnterInitializationMode"))(fmu);
    ((fmi2ExitInitializationModeTYPE *)symbol(lib, "fmi2ExitInitializationMode"))(fmu);

    double best[3] = {INFINITY, INFINITY, INFINITY}, rho = 0.0, sink = 0.0;
    long k = 0;
    for (int repeat = 0; repeat < REPEATS; repeat++) {
        double t0 = now_ns();
        for (long i = 0; i < steps; i++, k++) {
            set_real(fmu, in_vr, (size_t)n_fmu, rows + (k % ROWS) * width);
            if (do_step(fmu, k * dt, dt, fmi2True) > fmi2Warning) { fprintf(stderr, "doStep failed\n"); return 4; }
            get_real(fmu, &rho_vr, 1, &rho);
            sink += rho;
        }
        double t1 = now_ns();
        for (long i = 0; i < steps; i++, k++)
            if (do_step(fmu, k * dt, dt, fmi2True) > fmi2Warning) { fprintf(stderr, "doStep failed\n"); return 4; }
        double t2 = now_ns();
        for (long i = 0; i < steps; i++) {
            c.inputs = rows + (i % ROWS) * width;
            sink += pstl_step(&c);
        }
        double t3 = now_ns();
        best[0] = fmin(best[0], (t1 - t0) / steps);
        best[1] = fmin(best[1], (t2 - t1) / steps);
        best[2] = fmin(best[2], (t3 - t2) / steps);
    }
    printf("%.3f %.3f %.3f\n", best[0], best[1], best[2]);
    return sink == 12345.678 ? 5 : 0; /* keep the results alive */
}
