/*
 * The exact slipping robot and its tracking error, as rlmpc.model.robot and
 * rlmpc.model.error_model compute them (the same operations in the same order):
 *
 *   v = ((1 - i_l) r w_l + (1 - i_r) r w_r) / 2,  omega = ((1 - i_r) r w_r - (1 - i_l) r w_l) / h
 *   (Eq. 3 with the slip on the total wheel speed); over Ts at constant (v, omega) the pose
 *   moves along an arc: chord v Ts sinc(omega Ts / 2) at heading theta + omega Ts / 2;
 *   e = R(theta) (q_r - q) with e_theta wrapped to [-pi, pi) (Eq. 4).
 */
#ifndef RLMPC_LOOP_ROBOT_H
#define RLMPC_LOOP_ROBOT_H

typedef struct {
    double wheel_radius; /* r, m */
    double track_width;  /* h, m */
    double ts;           /* sampling time, s */
} rlmpc_robot;

/* The pose after ts at wheel speeds w (rad/s) under slip [i_l, i_r]. */
void rlmpc_robot_step(const rlmpc_robot *robot, const double pose[3], const double w[2],
                      const double slip[2], double next[3]);

/* e = R(theta) (q_r - q), e_theta wrapped as NumPy's (a + pi) % 2 pi - pi. */
void rlmpc_tracking_error(const double pose[3], const double reference[3], double e[3]);

#endif
