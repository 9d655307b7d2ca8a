/* Faulty: y counts doStep calls; the at_step-th call never returns (fault 1) or writes
 * through a null pointer (fault 2). For the watchdog and crash-report tests only. */
#include <unistd.h>

#include "fw.h"

FwStatus model_initialize(FwInstance *inst, ModelData *m) {
    (void)inst;
    m->count = 0;
    m->y = 0.0;
    return FW_OK;
}

FwStatus model_do_step(FwInstance *inst, ModelData *m, double t, double h) {
    (void)inst;
    (void)t;
    (void)h;
    m->count += 1;
    if (m->count == m->at_step && m->fault == 1) {
        for (;;) sleep(1); /* a model that never returns */
    }
    if (m->count == m->at_step && m->fault == 2) {
        *(volatile int *)0 = 1; /* a model that segfaults */
    }
    m->y = (double)m->count;
    return FW_OK;
}
