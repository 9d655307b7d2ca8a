/* A second importer, in C, for tests/fmus/test_fmu_memory.py: drives one FMI 2 binary through
 * its whole life cycle (including refused calls and FMU state round trips) so that valgrind
 * can check the framework for leaks and invalid memory accesses.
 *
 * usage: lifecycle SO GUID VR...   (VR: value references of Real outputs to compare)
 * Exit status 0 when every check holds; otherwise prints the failed check and exits 1. */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAX_VR 16
#define CHECK(cond)                                                         \
    do {                                                                    \
        if (!(cond)) {                                                      \
            fprintf(stderr, "check failed (line %d): %s\n", __LINE__, #cond); \
            exit(1);                                                        \
        }                                                                   \
    } while (0)

static int errors_logged;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env, (void)name, (void)category, (void)message;
    if (status >= fmi2Error) errors_logged++;
}

static void *need(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "missing symbol %s\n", name);
        exit(1);
    }
    return f;
}

#define BIND(name) name##TYPE *name = (name##TYPE *)need(lib, #name)

int main(int argc, char **argv) {
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2ValueReference vr[MAX_VR];
    fmi2Real first[MAX_VR], again[MAX_VR], value = 1.0;
    size_t n = 0, i, size = 0;
    int k, round;
    void *lib;
    if (argc < 4) {
        fprintf(stderr, "usage: %s SO GUID VR...\n", argv[0]);
        return 2;
    }
    for (k = 3; k < argc && n < MAX_VR; k++) vr[n++] = (fmi2ValueReference)atoi(argv[k]);
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "%s\n", dlerror());
        return 1;
    }
    {
        BIND(fmi2Instantiate);
        BIND(fmi2FreeInstance);
        BIND(fmi2SetupExperiment);
        BIND(fmi2EnterInitializationMode);
        BIND(fmi2ExitInitializationMode);
        BIND(fmi2DoStep);
        BIND(fmi2GetReal);
        BIND(fmi2SetReal);
        BIND(fmi2Reset);
        BIND(fmi2Terminate);
        BIND(fmi2GetFMUstate);
        BIND(fmi2SetFMUstate);
        BIND(fmi2FreeFMUstate);
        BIND(fmi2SerializedFMUstateSize);
        BIND(fmi2SerializeFMUstate);
        BIND(fmi2DeSerializeFMUstate);
        fmi2Component c;
        fmi2FMUstate state = NULL, restored = NULL;
        fmi2Byte *bytes;
        double t = 0.0;

        CHECK(fmi2Instantiate("bad", fmi2CoSimulation, "{wrong}", "", &callbacks, fmi2False, fmi2False) == NULL);
        CHECK(fmi2Instantiate("me", fmi2ModelExchange, argv[2], "", &callbacks, fmi2False, fmi2False) == NULL);
        CHECK(errors_logged == 2);
        for (round = 0; round < 200; round++) { /* instantiate/free churn: leaks would add up */
            c = fmi2Instantiate("churn", fmi2CoSimulation, argv[2], "", &callbacks, fmi2False, fmi2True);
            CHECK(c != NULL);
            fmi2FreeInstance(c);
        }

        c = fmi2Instantiate("life", fmi2CoSimulation, argv[2], "", &callbacks, fmi2False, fmi2True);
        CHECK(c != NULL);
        CHECK(fmi2DoStep(c, 0.0, 0.1, fmi2True) == fmi2Error); /* before initialisation */
        CHECK(fmi2SetReal(c, vr, 1, &value) == fmi2Error);    /* outputs cannot be set */
        CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK);
        CHECK(fmi2EnterInitializationMode(c) == fmi2OK);
        CHECK(fmi2ExitInitializationMode(c) == fmi2OK);
        for (k = 0; k < 100; k++, t += 0.1) CHECK(fmi2DoStep(c, t, 0.1, fmi2True) == fmi2OK);

        CHECK(fmi2GetFMUstate(c, &state) == fmi2OK && state != NULL);
        CHECK(fmi2GetFMUstate(c, &state) == fmi2OK); /* overwrite an existing state in place */
        for (k = 0; k < 50; k++) CHECK(fmi2DoStep(c, t + 0.1 * k, 0.1, fmi2True) == fmi2OK);
        CHECK(fmi2GetReal(c, vr, n, first) == fmi2OK);
        CHECK(fmi2SetFMUstate(c, state) == fmi2OK);
        for (k = 0; k < 50; k++) CHECK(fmi2DoStep(c, t + 0.1 * k, 0.1, fmi2True) == fmi2OK);
        CHECK(fmi2GetReal(c, vr, n, again) == fmi2OK);
        CHECK(memcmp(first, again, n * sizeof first[0]) == 0);

        CHECK(fmi2SerializedFMUstateSize(c, state, &size) == fmi2OK && size > 0);
        bytes = malloc(size);
        CHECK(fmi2SerializeFMUstate(c, state, bytes, size) == fmi2OK);
        CHECK(fmi2SerializeFMUstate(c, state, bytes, size - 1) == fmi2Error);
        CHECK(fmi2FreeFMUstate(c, &state) == fmi2OK && state == NULL);
        CHECK(fmi2DeSerializeFMUstate(c, bytes, size, &restored) == fmi2OK);
        CHECK(fmi2DeSerializeFMUstate(c, bytes, size + 1, &restored) == fmi2Error);
        free(bytes);
        CHECK(fmi2SetFMUstate(c, restored) == fmi2OK);
        for (k = 0; k < 50; k++) CHECK(fmi2DoStep(c, t + 0.1 * k, 0.1, fmi2True) == fmi2OK);
        CHECK(fmi2GetReal(c, vr, n, again) == fmi2OK);
        CHECK(memcmp(first, again, n * sizeof first[0]) == 0);
        CHECK(fmi2FreeFMUstate(c, &restored) == fmi2OK);

        CHECK(fmi2Reset(c) == fmi2OK);
        CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK);
        CHECK(fmi2EnterInitializationMode(c) == fmi2OK);
        CHECK(fmi2ExitInitializationMode(c) == fmi2OK);
        for (i = 0; i < 10; i++) CHECK(fmi2DoStep(c, 0.1 * (double)i, 0.1, fmi2True) == fmi2OK);
        CHECK(fmi2Terminate(c) == fmi2OK);
        CHECK(fmi2DoStep(c, 1.0, 0.1, fmi2True) == fmi2Error); /* after terminate */
        fmi2FreeInstance(c);
        fmi2FreeInstance(NULL); /* allowed: no-op */
    }
    dlclose(lib);
    printf("ok: %d refused calls logged\n", errors_logged);
    return 0;
}
