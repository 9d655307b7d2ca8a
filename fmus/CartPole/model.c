/* Cart-pole, the equations of gymnasium's CartPole-v1 (gymnasium/envs/classic_control/
 * cartpole.py; Florian 2005, "Correct equations for the dynamics of the cart-pole system"):
 *
 *   temp      = (force + m_p l theta_dot^2 sin(theta)) / (m_c + m_p)
 *   theta_acc = (g sin(theta) - cos(theta) temp) / (l (4/3 - m_p cos(theta)^2 / (m_c + m_p)))
 *   x_acc     = temp - m_p l theta_acc cos(theta) / (m_c + m_p)
 *
 * with l half the pole's length. Model Exchange integrates x' = x_dot, x_dot' = x_acc,
 * theta' = theta_dot, theta_dot' = theta_acc. Co-Simulation does one explicit Euler step of
 * tau per tau of communication step, every derivative from the state at the start of the step
 * (gymnasium's "euler" integrator), with the operations in gymnasium's order so that the
 * results agree float for float; a step that is no multiple of tau is refused. */
#include "fw.h"

#include <math.h>

FwStatus model_initialize(FwInstance *inst, ModelData *m) {
    int ok = fw_param_ok(inst, m->masscart > 0.0, "masscart", m->masscart, "> 0") &
             fw_param_ok(inst, m->masspole > 0.0, "masspole", m->masspole, "> 0") &
             fw_param_ok(inst, m->length > 0.0, "length", m->length, "> 0 (half the pole's length)") &
             fw_param_ok(inst, m->tau > 0.0, "tau", m->tau, "> 0 (the Euler step)");
    if (!ok) return FW_ERROR;
    m->x = m->x0;
    m->x_dot = m->x_dot0;
    m->theta = m->theta0;
    m->theta_dot = m->theta_dot0;
    return FW_OK;
}

FwStatus model_derivatives(FwInstance *inst, ModelData *m) {
    double total_mass = m->masspole + m->masscart;
    double polemass_length = m->masspole * m->length;
    double costheta = cos(m->theta), sintheta = sin(m->theta);
    double temp = (m->force + polemass_length * (m->theta_dot * m->theta_dot) * sintheta) / total_mass;
    double thetaacc = (m->gravity * sintheta - costheta * temp) /
                      (m->length * (4.0 / 3.0 - m->masspole * (costheta * costheta) / total_mass));
    (void)inst;
    m->der_x = m->x_dot;
    m->der_x_dot = temp - polemass_length * thetaacc * costheta / total_mass;
    m->der_theta = m->theta_dot;
    m->der_theta_dot = thetaacc;
    return FW_OK;
}

FwStatus model_do_step(FwInstance *inst, ModelData *m, double t, double h) {
    double steps = round(h / m->tau);
    size_t i;
    (void)t;
    if (steps < 1.0 || fabs(steps * m->tau - h) > 1e-9 * h) {
        fw_log(inst, FW_ERROR,
               "%s: communication step %.17g s is not a multiple of tau = %g s; the cart-pole takes one "
               "Euler step of tau per tau of communication step: use a multiple of tau (or set tau)",
               MODEL_IDENTIFIER, h, m->tau);
        return FW_ERROR;
    }
    for (i = 0; i < (size_t)steps; i++) {
        model_derivatives(inst, m);
        m->x = m->x + m->tau * m->der_x;
        m->x_dot = m->x_dot + m->tau * m->der_x_dot;
        m->theta = m->theta + m->tau * m->der_theta;
        m->theta_dot = m->theta_dot + m->tau * m->der_theta_dot;
    }
    return FW_OK;
}
