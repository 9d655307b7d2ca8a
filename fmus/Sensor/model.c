/* Sensor: measured = true + e, e uniform in [-eps, eps] (eps_d for distances, eps_v for
 * speeds), one fresh draw per output per doStep and one at initialisation, from a
 * splitmix64 stream seeded with `seed` (draw order: d_f, d_b, v, v_f, v_b).
 *
 * Timing: there is no direct feedthrough. The master sets the true values at t_k, then calls
 * doStep(t_k, dt); the outputs read at t_k+1 are those inputs plus the new draw. So the
 * measurement read at t_k+1 describes the world at t_k (one communication step of latency);
 * at initialisation the outputs are the initial inputs plus the first draw.
 * With eps = 0 the outputs equal the inputs exactly (e = 0). */
#include "fw.h"

static double noise(ModelData *m, double eps) { return eps * (2.0 * fw_rng_uniform(&m->rng) - 1.0); }

static void measure(ModelData *m) {
    m->d_f = m->d_f_true + noise(m, m->eps_d);
    m->d_b = m->d_b_true + noise(m, m->eps_d);
    m->v = m->v_true + noise(m, m->eps_v);
    m->v_f = m->v_f_true + noise(m, m->eps_v);
    m->v_b = m->v_b_true + noise(m, m->eps_v);
}

FwStatus model_initialize(FwInstance *inst, ModelData *m) {
    int ok = fw_param_ok(inst, m->eps_d >= 0.0, "eps_d", m->eps_d, ">= 0 (a bound)") &
             fw_param_ok(inst, m->eps_v >= 0.0, "eps_v", m->eps_v, ">= 0 (a bound)");
    if (!ok) return FW_ERROR;
    m->rng = (uint64_t)(uint32_t)m->seed;
    measure(m);
    return FW_OK;
}

FwStatus model_do_step(FwInstance *inst, ModelData *m, double t, double h) {
    (void)inst;
    (void)t;
    (void)h;
    measure(m);
    return FW_OK;
}
