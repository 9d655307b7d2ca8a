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
 * the last sub-step, 0 once stopped (at initialisation: what the first sub-step applies).
 *
 * Reaction time t_reaction > 0 (IDM with a reaction time, Treiber & Kesting, Traffic Flow
 * Dynamics, 2013, ch. 12): the driver applies at t what IDM asks for the situation at
 * t - t_reaction, a(t) = a_IDM(s, v, v_lead at t - t_reaction). Each sub-step start t_j
 * computes a_IDM as above and remembers (t_j, a_IDM) in a ring of HISTORY entries; the
 * sub-step from t applies the remembered value of the newest t_j <= t - t_reaction (1e-9 s of
 * slack for rounding of the times), or before t_0 + t_reaction the value computed at t_0 (at
 * initialisation), and stops at v = 0 as above (standing, a braking value applies as 0). A
 * step whose sub-steps are too short for the ring to reach back t_reaction fails with a
 * message (HISTORY sub-steps must span t_reaction). t_reaction = 0 (the default) is the
 * model above, computed by the same expressions. */
#include "fw.h"

#include <math.h>

#define MIN_GAP_NUMERIC 1e-3 /* [m] stand-in for a gap <= 0 */
#define HISTORY 256          /* entries of the reaction-time ring: the length of hist_t, hist_a in model.toml */
#define TIME_ROUNDING 1e-9   /* [s] slack when comparing a remembered time with t - t_reaction */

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

/* Remember the IDM acceleration a computed for the situation at time t (replacing one at t). */
static void remember(ModelData *m, double t, double a) {
    if (m->hist_n == 0 || m->hist_t[m->hist_head] != t) {
        m->hist_head = (m->hist_head + 1) % HISTORY;
        if (m->hist_n < HISTORY) m->hist_n++;
    }
    m->hist_t[m->hist_head] = t;
    m->hist_a[m->hist_head] = a;
}

/* The acceleration the driver applies at t: the one remembered for t - t_reaction. Returns 0
 * (and leaves *a alone) when that entry has been overwritten: the ring is too short. */
static int delayed_accel(const ModelData *m, double t, double *a) {
    double seen = t - m->t_reaction + TIME_ROUNDING;
    int32_t k, i = m->hist_head;
    for (k = 1; k < m->hist_n && m->hist_t[i] > seen; k++) i = (i + HISTORY - 1) % HISTORY;
    if (m->hist_t[i] > seen && m->hist_n == HISTORY) return 0;
    *a = (m->v <= 0.0 && m->hist_a[i] < 0.0) ? 0.0 : m->hist_a[i]; /* standing: no reversing */
    return 1;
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
             fw_param_ok(inst, m->max_substep > 0.0, "max_substep", m->max_substep, "> 0") &
             fw_param_ok(inst, m->t_reaction >= 0.0, "t_reaction", m->t_reaction, ">= 0");
    if (!ok) return FW_ERROR;
    m->x = m->x0;
    m->v = m->v0;
    m->a = idm_accel(m, m->x_lead, m->v_lead);
    m->hist_n = 0;
    m->hist_head = 0;
    remember(m, inst->time, m->a); /* with a reaction time, what applies until t_0 + t_reaction */
    return FW_OK;
}

FwStatus model_do_step(FwInstance *inst, ModelData *m, double t, double h) {
    size_t i, n = fw_substeps(h, m->max_substep);
    double hs = h / (double)n;
    for (i = 0; i < n; i++) {
        m->a = idm_accel(m, m->x_lead + m->v_lead * hs * (double)i, m->v_lead);
        if (m->t_reaction > 0.0) {
            double t_sub = t + hs * (double)i;
            remember(m, t_sub, m->a);
            if (!delayed_accel(m, t_sub, &m->a)) {
                fw_log(inst, FW_ERROR,
                       "RearDriver remembers %d sub-steps, too few to look back t_reaction = %g s with sub-steps of "
                       "%g s; lower t_reaction or raise max_substep to at least %g s",
                       HISTORY, m->t_reaction, hs, m->t_reaction / (HISTORY - 1));
                return FW_ERROR;
            }
        }
        substep(m, m->a, hs);
    }
    if (m->v <= 0.0 && m->a < 0.0) m->a = 0.0; /* stopped inside the last sub-step */
    return FW_OK;
}
