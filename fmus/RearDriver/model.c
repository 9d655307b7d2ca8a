/* Rear vehicle: Intelligent Driver Model (Treiber, Hennecke & Helbing, Phys. Rev. E 62, 2000):
 *
 *   a  = a_accel [1 - (v / v_desired)^delta - (s* / s)^2],  clipped to >= -b_max
 *   s* = min_gap + max(0, v T + v (v - v_lead) / (2 sqrt(a_accel b_comf)))
 *   s  = x_lead - length_lead - x   (gap, bumper to bumper)
 *
 * The inputs are held over a communication step; each internal sub-step recomputes a from
 * the lead position extrapolated at constant speed (x_lead + v_lead tau, tau = time since
 * the step began) and applies it as a constant acceleration, solved exactly, stopping at
 * v = 0 inside the sub-step instead of reversing. A gap <= 0 (collision) is treated as
 * 1 mm so the model stays finite; a then sits at -b_max. Output `a` is the acceleration of
 * the last sub-step, 0 once stopped (at initialisation: what the first sub-step applies). */
#include "fw.h"

#include <math.h>

#define MIN_GAP_NUMERIC 1e-3 /* [m] stand-in for a gap <= 0 */

static double idm_accel(const ModelData *m, double x_lead, double v_lead) {
    double s = fmax(x_lead - m->length_lead - m->x, MIN_GAP_NUMERIC);
    double dv = m->v - v_lead;
    double s_star = m->min_gap + fmax(0.0, m->v * m->time_headway + m->v * dv / (2.0 * sqrt(m->a_accel * m->b_comf)));
    double ratio = s_star / s;
    double a = m->a_accel * (1.0 - pow(m->v / m->v_desired, m->delta) - ratio * ratio);
    a = fmax(a, -m->b_max);
    return (m->v <= 0.0 && a < 0.0) ? 0.0 : a; /* standing still: braking holds, no reversing */
}

static void substep(ModelData *m, double a, double h) {
    if (a < 0.0 && m->v + a * h < 0.0) { /* stops inside the sub-step at t = v / |a| */
        m->x += -0.5 * m->v * m->v / a;
        m->v = 0.0;
    } else {
        m->x += m->v * h + 0.5 * a * h * h;
        m->v += a * h;
    }
}

FwStatus model_initialize(FwInstance *inst, ModelData *m) {
    int ok = fw_param_ok(inst, m->v0 >= 0.0, "v0", m->v0, ">= 0") &
             fw_param_ok(inst, m->length > 0.0, "length", m->length, "> 0") &
             fw_param_ok(inst, m->length_lead > 0.0, "length_lead", m->length_lead, "> 0") &
             fw_param_ok(inst, m->v_desired > 0.0, "v_desired", m->v_desired, "> 0") &
             fw_param_ok(inst, m->time_headway >= 0.0, "time_headway", m->time_headway, ">= 0") &
             fw_param_ok(inst, m->min_gap >= 0.0, "min_gap", m->min_gap, ">= 0") &
             fw_param_ok(inst, m->a_accel > 0.0, "a_accel", m->a_accel, "> 0") &
             fw_param_ok(inst, m->b_comf > 0.0, "b_comf", m->b_comf, "> 0") &
             fw_param_ok(inst, m->b_max > 0.0, "b_max", m->b_max, "> 0") &
             fw_param_ok(inst, m->delta > 0.0, "delta", m->delta, "> 0") &
             fw_param_ok(inst, m->max_substep > 0.0, "max_substep", m->max_substep, "> 0");
    if (!ok) return FW_ERROR;
    m->x = m->x0;
    m->v = m->v0;
    m->a = idm_accel(m, m->x_lead, m->v_lead);
    return FW_OK;
}

FwStatus model_do_step(FwInstance *inst, ModelData *m, double t, double h) {
    size_t i, n = fw_substeps(h, m->max_substep);
    double hs = h / (double)n;
    (void)inst;
    (void)t;
    for (i = 0; i < n; i++) {
        m->a = idm_accel(m, m->x_lead + m->v_lead * hs * (double)i, m->v_lead);
        substep(m, m->a, hs);
    }
    if (m->v <= 0.0 && m->a < 0.0) m->a = 0.0; /* stopped inside the last sub-step */
    return FW_OK;
}
